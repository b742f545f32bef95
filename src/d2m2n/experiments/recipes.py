"""The recipes of the shipped MAGAT checkpoints, and the training of them that the full
reproduction runs (``scripts/train_magat_shipped.sh`` runs the same).

Fixed step counts, not time budgets, so a recipe gives the same weights on any machine; each
model got the steps its validation curve needed on a 2-core CPU (curves in the cards and
docs/baselines.md).
"""

from __future__ import annotations

from pathlib import Path

import torch
from tqdm import tqdm

from d2m2n.agents.magat import observation_window
from d2m2n.checkpoints import shipped_name
from d2m2n.errors import D2M2NError
from d2m2n.train.magat import TrainMAGATConfig, train_magat

# Steps per shipped model (the validation curves behind them: docs/baselines.md). Ego models:
# the E3-E5 default fields 5 and 7 learn slowest; whole-map models: more where the curve was
# still rising.
_FULL_STEPS = {
    ("simple", 12): 10_000,
    ("simple", 16): 3000,
    ("simple", 20): 3000,
    ("simple", 24): 5000,
    ("complex", 12): 3000,
    ("complex", 16): 10_000,
    ("complex", 20): 12_000,
    ("complex", 24): 14_000,
}
_EGO_STEPS = {5: 9000, 7: 9000, 9: 4000, 11: 4000, 13: 4000, 15: 4000}
SHIPPED_RUNS: dict[str, dict] = {
    **{shipped_name("magat-ego", fov=f): {"fov": f, "steps": n} for f, n in _EGO_STEPS.items()},
    **{
        shipped_name("magat-full", ds, size): {
            "setting": "full",
            "dataset": ds,
            "size": size,
            "steps": n,
        }
        for (ds, size), n in _FULL_STEPS.items()
    },
}


def recipe_command(name: str, recipe: dict, root: Path = Path("runs/magat")) -> str:
    """The ``d2m2n train magat`` command line that trains ``recipe`` into ``root/name``."""
    opts = " ".join(f"--{k.replace('_', '-')} {v}" for k, v in recipe.items())
    return f"d2m2n train magat --out {Path(root) / name} {opts}"


def _recipe_cost(recipe: dict) -> int:
    """Rough CPU cost of a recipe: steps x CNN inputs per snapshot x window area."""
    cfg = TrainMAGATConfig(**recipe)
    side = observation_window(cfg.mode, cfg.fov, cfg.size)
    return cfg.steps * (1 if cfg.setting == "full" else cfg.robots) * side * side


def train_recipe(
    name: str, recipe: dict, root: Path, progress: bool = True, device: str = "cpu"
) -> dict:
    """Train ``recipe`` into ``root/name`` on ``device`` (resumed if a training state is there);
    the card records the equivalent ``d2m2n train magat`` command. Returns the card's metrics."""
    d = Path(root) / name
    command = recipe_command(name, recipe, Path(root))
    res = train_magat(
        TrainMAGATConfig(**recipe, device=device),
        out=d,
        progress=progress,
        resume=(d / "state.pt").is_file(),
        command=command if device == "cpu" else f"{command} --device {device}",
    )
    return res.card.get("metrics", {})


def _train_recipe(job: tuple[str, dict, str, str]) -> tuple[str, dict]:
    """One worker process's job: :func:`train_recipe` with one thread."""
    name, recipe, root, device = job
    torch.set_num_threads(1)
    return name, train_recipe(name, recipe, Path(root), progress=False, device=device)


def train_recipes(
    root: Path,
    recipes: dict[str, dict] | None = None,
    workers: int = 2,
    progress: bool = True,
    device: str = "cpu",
) -> list[str]:
    """Train every recipe (default :data:`SHIPPED_RUNS`) not finished under ``root``,
    ``workers`` runs side by side with one thread each (sharing the GPU with ``device="cuda"``),
    longest first; returns the names trained. Interrupted runs resume from their training state.
    """
    import concurrent.futures as cf
    import multiprocessing

    recipes = SHIPPED_RUNS if recipes is None else recipes
    todo = [n for n in recipes if not (Path(root) / n / "magat.json").is_file()]
    todo.sort(key=lambda n: -_recipe_cost(recipes[n]))
    if not todo:
        return []
    jobs = [(n, recipes[n], str(root), device) for n in todo]
    bar = tqdm(
        total=len(jobs),
        desc=f"train {len(jobs)} MAGATs ({workers} at a time)",
        disable=not progress,
    )
    ctx = multiprocessing.get_context("spawn")
    with cf.ProcessPoolExecutor(max(1, workers), mp_context=ctx) as pool:
        for fut in cf.as_completed([pool.submit(_train_recipe, j) for j in jobs]):
            name, m = fut.result()
            bar.update()
            bar.write(f"{name}: validation success {m.get('val_success_rate', float('nan')):.3f}")
    bar.close()
    return todo


def magat_checkpoint(
    name: str, root: Path | None, progress: bool = True, device: str = "cpu"
) -> str:
    """``default`` (the shipped ``name``) without ``root``; else ``root/name``'s checkpoint,
    trained from scratch (on ``device``) with the shipped settings first if it is not there
    (resumed if a training state is)."""
    if root is None:
        return "default"
    if name not in SHIPPED_RUNS:
        raise D2M2NError(f"no training recipe for {name}; known: {', '.join(SHIPPED_RUNS)}")
    d = Path(root) / name
    ck = d / "magat.safetensors"
    if not (d / "magat.json").is_file():
        train_recipe(name, SHIPPED_RUNS[name], Path(root), progress, device)
    return str(ck)
