"""The recipes of the shipped MAGAT checkpoints, and the training of them that the full
reproduction runs (``scripts/train_magat_shipped.sh`` runs the same).

Fixed step counts, not time budgets, so a recipe gives the same weights on any machine; each
model got the steps its validation curve needed on a 2-core CPU (curves in the cards and
docs/baselines.md).
"""

from __future__ import annotations

from pathlib import Path

from d2m2n.agents.magat import observation_window
from d2m2n.checkpoints import shipped_name
from d2m2n.errors import D2M2NError
from d2m2n.sweep import SweepFailed, Task, run_tasks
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
    command = recipe_command(name, recipe, Path(root))
    return train_recipe_into(Path(root) / name, recipe, device, command, progress)


def train_recipe_into(
    out: Path, recipe: dict, device: str, command: str, progress: bool = False
) -> dict:
    """One training task: ``recipe`` into ``out`` (see :func:`train_recipe`)."""
    d = Path(out)
    res = train_magat(
        TrainMAGATConfig(**recipe, device=device),
        out=d,
        progress=progress,
        resume=(d / "state.pt").is_file(),
        command=command if device == "cpu" else f"{command} --device {device}",
    )
    return res.card.get("metrics", {})


def recipe_tasks(
    root: Path, recipes: dict[str, dict] | None = None, device: str = "cpu", command: str = ""
) -> list[Task]:
    """The trainings of every recipe (default :data:`SHIPPED_RUNS`) not finished under ``root``,
    as sweep tasks (``command``: what resumes them; default each recipe's own)."""
    recipes = SHIPPED_RUNS if recipes is None else recipes
    return [
        Task(
            f"magat/{n}",
            train_recipe_into,
            {
                "out": Path(root) / n,
                "recipe": r,
                "device": device,
                "command": recipe_command(n, r, Path(root)),
            },
            command=command or recipe_command(n, r, Path(root)),
            cost=_recipe_cost(r),
            writes=True,
        )
        for n, r in recipes.items()
        if not (Path(root) / n / "magat.json").is_file()
    ]


def train_recipes(
    root: Path,
    recipes: dict[str, dict] | None = None,
    workers: int = 2,
    progress: bool = True,
    device: str = "cpu",
    ray: str | None = None,
) -> list[str]:
    """Train every recipe (default :data:`SHIPPED_RUNS`) not finished under ``root``,
    ``workers`` runs side by side with one thread each (sharing the GPU with ``device="cuda"``)
    or on a Ray cluster, longest first; returns the names trained. Interrupted runs resume from
    their training state."""
    tasks = recipe_tasks(root, recipes, device)
    sweep = run_tasks(
        tasks, max(1, workers), ray, progress=progress, desc=f"train {len(tasks)} MAGATs"
    )
    if sweep.failures:
        raise SweepFailed(sweep.failures)
    return [t.key.split("/", 1)[1] for t in sorted(tasks, key=lambda t: -t.cost)]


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
