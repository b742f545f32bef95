#!/usr/bin/env bash
# Train every shipped MAGAT checkpoint with the recipes of d2m2n.train.magat.SHIPPED_RUNS (fixed
# step counts; see the note there on the unequal counts), two queues side by side (one thread each), then copy them into
# src/d2m2n/checkpoints/. Runs already finished under runs/magat/ are kept; an interrupted one
# resumes from its training state.
set -euo pipefail
cd "$(dirname "$0")/.."
source .venv/bin/activate
export OMP_NUM_THREADS=1
run() {  # name, then d2m2n train magat options
  local name=$1; shift
  local resume=()
  if [ ! -f "runs/magat/$name/magat.json" ]; then
    [ -f "runs/magat/$name/state.pt" ] && resume=(--resume)
    d2m2n train magat --out "runs/magat/$name" "$@" "${resume[@]}"
  fi
  cp "runs/magat/$name/magat.safetensors" "src/d2m2n/checkpoints/$name.safetensors"
  cp "runs/magat/$name/magat.json" "src/d2m2n/checkpoints/$name.json"
}
ego() {
  for f in 7 5; do run "magat-ego-f$f-complex-16" --fov "$f" --steps 9000; done
  run magat-ego-f9-complex-16 --fov 9 --steps 2000
  for f in 11 13 15; do run "magat-ego-f$f-complex-16" --fov "$f" --steps 1000; done
}
full() {
  for ds in simple complex; do
    for n in 12 16 20 24; do
      steps=3000
      [ "$ds-$n" = complex-20 ] && steps=12000
      [ "$ds-$n" = complex-16 ] && steps=10000
      run "magat-full-$ds-$n" --setting full --dataset "$ds" --size "$n" --steps "$steps"
    done
  done
}
ego > runs/magat-ego.log 2>&1 &
full > runs/magat-full.log 2>&1 &
wait
