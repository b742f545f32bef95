"""Evaluation: roll an agent out on a scenario file and report SPEC §7's metrics."""

from __future__ import annotations

import time

import numpy as np

from d2m2n import metrics
from d2m2n.agents import make_agent
from d2m2n.errors import D2M2NError
from d2m2n.maps.scenarios import Scenarios
from d2m2n.rollout import RolloutResult, rollout_full_observability


def check_world_options(fov: int, comm_range: int, noise: float) -> None:
    """Reject impossible observation / communication settings with a clear message."""
    if fov < 1 or fov % 2 == 0:
        raise D2M2NError(f"field of view must be a positive odd number (2Z+1), got {fov}")
    if comm_range < 0:
        raise D2M2NError(f"communication range must be >= 0, got {comm_range}")
    if not (0.0 <= noise <= 1.0) or not np.isfinite(noise):
        raise D2M2NError(f"noise must lie in [0, 1], got {noise}")


def summarize(sc: Scenarios, res: RolloutResult) -> dict:
    """Metrics of a rollout: ASA, SPL, success rate, counts; per-goal SPL for multi-goal files."""
    out = {
        "asa": metrics.asa(res.correct),
        "spl": metrics.spl(res.success, res.shortest, res.steps),
        "success_rate": metrics.success_rate(res.success),
        "episodes": int(sc.episodes),
        "robots": int(sc.robots),
        "goals": int(sc.goals_per_robot),
        "legs": int(res.success.size),
        "decisions": int(res.correct.size),
    }
    if sc.goals_per_robot > 1:
        out["spl_per_goal"] = [
            metrics.spl(res.success[..., k], res.shortest[..., k], res.steps[..., k])
            for k in range(sc.goals_per_robot)
        ]
        out["success_per_goal"] = [
            metrics.success_rate(res.success[..., k]) for k in range(sc.goals_per_robot)
        ]
    return out


def evaluate(
    sc: Scenarios,
    agent: str = "expert",
    full_observability: bool = False,
    fov: int = 7,
    comm_range: int = 8,
    noise: float = 0.0,
    seed: int = 0,
    corner_cutting: bool = True,
    checkpoint: str = "default",
    dataset: str | None = None,
    device: str = "cpu",
) -> dict:
    """Evaluate ``agent`` on ``sc``; returns the JSON-ready metrics dict."""
    from d2m2n import __version__

    check_world_options(fov, comm_range, noise)
    h, w = sc.grids.shape[1:]
    if dataset is None and sc.meta.get("generator") in ("simple", "complex"):
        dataset = sc.meta["generator"]
    policy = make_agent(
        agent,
        corner_cutting=corner_cutting,
        checkpoint=checkpoint,
        dataset=dataset,
        size=h if h == w else None,
        device=device,
    )
    t0 = time.perf_counter()
    if not full_observability and agent != "expert":
        raise D2M2NError(
            f"agent {agent!r} runs with --full-observability here; the partially observed "
            "multi-robot simulator is not built yet"
        )
    # The expert plans on the true map, so what it observes does not matter: its rollout is the
    # full-observability one in every setting (the deadlock rule never fires for it).
    res = rollout_full_observability(sc, policy, corner_cutting, deadlock=full_observability)
    out = summarize(sc, res)
    out.update(
        {
            "wall_seconds": time.perf_counter() - t0,
            "agent": agent,
            "full_observability": full_observability,
            "fov": fov,
            "comm_range": comm_range,
            "noise": noise,
            "seed": seed,
            "corner_cutting": corner_cutting,
            "scenario_meta": sc.meta,
            "checkpoint": str(getattr(policy, "path", "")) or None,
            "version": __version__,
        }
    )
    return out
