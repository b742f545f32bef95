#!/usr/bin/env bash
# Trains the shipped VIN checkpoints (one per dataset x size) with the project's own command and
# copies them into src/d2m2n/checkpoints/. Usage: bash scripts/train-shipped.sh [dataset-size ...]
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$root"
targets=("$@")
if [ ${#targets[@]} -eq 0 ]; then
  targets=(complex-16 complex-24 simple-16 simple-24 complex-12 complex-20 simple-12 simple-20)
fi
for t in "${targets[@]}"; do
  ds="${t%-*}"; size="${t#*-}"
  states=1500000
  if [ "$size" -ge 20 ]; then states=3000000; fi
  extra=()
  # COMPLEX 16 and 24: half as many SIMPLE states again, so the planner also knows scattered
  # obstacles (real-map crops: SPL 0.89 -> 1.00 on random-32-32-20), and half as many again on
  # the authors' floorplans, so it plans their long paths (docs/planner.md)
  if [ "$ds-$size" = "complex-16" ] || [ "$ds-$size" = "complex-24" ]; then
    extra=(--mix-simple 0.5 --mix-authors 0.5)
  fi
  out="${out:-runs/ship/vin-$ds-$size}"
  .venv/bin/d2m2n train vin --dataset "$ds" --size "$size" --states "$states" "${extra[@]}" --out "$out"
  cp "$out/vin.safetensors" "src/d2m2n/checkpoints/vin-$ds-$size.safetensors"
  cp "$out/vin.json" "src/d2m2n/checkpoints/vin-$ds-$size.json"
  unset out
done
