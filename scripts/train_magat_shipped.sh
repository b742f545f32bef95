#!/usr/bin/env bash
# Train every shipped MAGAT checkpoint with the recipes of d2m2n.experiments.recipes.SHIPPED_RUNS (fixed
# step counts), two side by side with one thread each, longest first (the same code path as the
# full `d2m2n reproduce`), then copy them into src/d2m2n/checkpoints/. Runs already finished
# under runs/magat/ are kept; an interrupted one resumes from its training state.
set -euo pipefail
cd "$(dirname "$0")/.."
source .venv/bin/activate
export OMP_NUM_THREADS=1
python - <<'PY'
import shutil
from pathlib import Path

from d2m2n.checkpoints import SHIPPED
from d2m2n.experiments.recipes import SHIPPED_RUNS, train_recipes

root = Path("runs/magat")
train_recipes(root, workers=2)
for name in SHIPPED_RUNS:
    for ext in ("safetensors", "json"):
        shutil.copyfile(root / name / f"magat.{ext}", SHIPPED / f"{name}.{ext}")
PY
