"""``d2m2n bench train``: the project's VIN recipe against the paper's, same budget, same run.

Both recipes train on the same COMPLEX 16×16 labels (same maps, same validation maps) for the
same wall-clock budget; held-out ASA (dense, on validation maps never trained on) is logged
against training time. ``ratio`` = the time the paper recipe takes to reach its best ASA within
the budget, divided by the time the project recipe takes to reach that same ASA. Evaluation
happens at discrete times, so the project's time is rounded *up* to the next evaluation: the
ratio is never flattering.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

from d2m2n.configs.bench import BenchTrainConfig
from d2m2n.maps.labels import make_labels
from d2m2n.train.vin import TrainVINConfig, train_vin

PAPER_ASA = 0.93  # the paper's COMPLEX 16x16 ASA (Table "vin_res")


def _time_to(history: list[dict], target: float) -> float | None:
    for rec in history:
        if rec["val_asa"] >= target:
            return rec["train_seconds"]
    return None


def bench_train(
    cfg: BenchTrainConfig = BenchTrainConfig(), progress: bool = True, **fields
) -> dict:
    """Run both recipes (``cfg`` with ``fields`` replaced); returns the JSON-ready result with
    both learning curves."""
    c = replace(cfg, **fields)
    quick, budget_minutes, seed = c.quick, c.budget_minutes, c.seed
    budget = 60.0 * (budget_minutes if budget_minutes is not None else (3.0 if quick else 30.0))
    data = make_labels("complex", 16, 1_500_000, seed=seed, progress=progress)
    every = max(2.0, budget / 200)
    curves = {}
    finals = {}
    for preset in ("project", "paper"):
        cfg = TrainVINConfig(
            dataset="complex",
            size=16,
            preset=preset,
            seed=seed,
            time_budget=budget,
            eval_every=every,
        )
        res = train_vin(cfg, progress=progress, data=data)
        curves[preset] = res.history
        finals[preset] = res.card["metrics"]
    best_paper = max(r["val_asa"] for r in curves["paper"])
    t_paper = _time_to(curves["paper"], best_paper)
    t_project = _time_to(curves["project"], best_paper)
    # The first evaluation is at time 0; a recipe that is there at once is credited with the
    # first evaluation interval, so the ratio stays finite and never flatters. A project recipe
    # that never gets there is credited with the whole budget.
    reached = t_project is not None
    t_project = max(t_project if reached else budget, every)
    t_paper = max(t_paper, every)
    return {
        "what": "VIN training on COMPLEX 16x16: project recipe vs --preset paper, same budget",
        "ours": t_project,
        "reference": t_paper,
        "ratio": t_paper / t_project,
        "project_reached_it": reached,
        "unit": "training seconds to the paper recipe's best held-out ASA",
        "paper_recipe_best_asa": best_paper,
        "budget_seconds": budget,
        "eval_every_seconds": every,
        "time_to_paper_93": {p: _time_to(curves[p], PAPER_ASA) for p in curves},
        "final": finals,
        "curves": curves,
        "seed": seed,
    }


def summary(res: dict) -> str:
    """The one line ``d2m2n bench train`` prints."""
    t93 = {
        k: (f"{v:.0f}s" if v is not None else "not within budget")
        for k, v in res["time_to_paper_93"].items()
    }
    reached = "reached it at" if res["project_reached_it"] else "did not reach it; credited"
    return (
        f"bench train: paper recipe best held-out ASA {res['paper_recipe_best_asa']:.4f} at "
        f"{res['reference']:.0f}s; project recipe {reached} {res['ours']:.0f}s; "
        f"ratio {res['ratio']:.1f}x; time to 93%: project {t93['project']}, paper {t93['paper']}"
    )


def command(cfg: BenchTrainConfig, json_out: Path | None) -> str:
    """``d2m2n bench train``: the benchmark on ``cfg``; its result written to ``json_out`` (if
    given), its summary returned."""
    from d2m2n.bench import report

    return report(bench_train(cfg), json_out, summary)
