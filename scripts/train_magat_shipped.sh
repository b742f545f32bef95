#!/usr/bin/env bash
# Train every shipped MAGAT checkpoint (skips those already trained under runs/magat/), then copy
# them into src/d2m2n/checkpoints/. The full reproduction retrains them with `d2m2n reproduce`.
set -euo pipefail
cd "$(dirname "$0")/.."
source .venv/bin/activate
run() {  # name, then d2m2n train magat options
  local name=$1; shift
  if [ ! -f "runs/magat/$name/magat.json" ]; then
    d2m2n train magat --out "runs/magat/$name" "$@"
  fi
  cp "runs/magat/$name/magat.safetensors" "src/d2m2n/checkpoints/$name.safetensors"
  cp "runs/magat/$name/magat.json" "src/d2m2n/checkpoints/$name.json"
}
run magat-ego-f7-complex-16 --fov 7 --time-budget "${MAGAT_EGO7_BUDGET:-1800}" --steps 16000
for ds in simple complex; do
  for n in 12 16 20 24; do
    run "magat-full-$ds-$n" --setting full --dataset "$ds" --size "$n" \
      --time-budget "${MAGAT_FULL_BUDGET:-300}" --steps 5000
  done
done
for f in 5 9 11 13 15; do
  run "magat-ego-f$f-complex-16" --fov "$f" --time-budget "${MAGAT_EGO_BUDGET:-300}" --steps 3000
done
