"""Evaluation: roll an agent out on a scenario file and report its metrics (docs/world.md)."""

from __future__ import annotations

import time
from dataclasses import asdict

from d2m2n import metrics
from d2m2n.agents import make_agent
from d2m2n.maps.scenarios import Scenarios, validate
from d2m2n.paths import team_metrics
from d2m2n.rollout import RolloutResult, rollout_full_observability
from d2m2n.sim import SimResult, WorldConfig, simulate


def summarize(sc: Scenarios, res: RolloutResult | SimResult) -> dict:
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
    collisions: str = "ignore",
    memory: str = "default",
    belief: str | None = None,
    sample: bool = False,
    repair: bool = True,
    recent: int | None = None,
    avoid_robots: bool | None = None,
    message_bits: int | None = None,
    messages: str = "full",
    threshold: float | None = None,
    coordination: str = "pibt",
    paths: str | None = None,
) -> dict:
    """Evaluate ``agent`` on ``sc``; returns the JSON-ready metrics dict.

    With ``full_observability`` every robot plans on the true map on its own (the single-robot
    setting of E2, with the deadlock rule); otherwise the episodes run in the multi-robot
    simulator with fields of view, communication and noise. ``paths``: write every robot's
    position at every step there (:mod:`d2m2n.paths`).
    """
    from d2m2n import __version__

    world = WorldConfig(fov, comm_range, noise, collisions, corner_cutting, coordination)
    world.check()
    from d2m2n.errors import D2M2NError

    if paths is not None and full_observability:
        raise D2M2NError("--paths records the multi-robot world, not --full-observability")
    if collisions == "block" and not full_observability:
        from d2m2n.sim import check_bodies

        check_bodies(sc)  # before any work
    if corner_cutting != bool(sc.meta.get("corner_cutting", True)):
        validate(sc, "scenarios", corner_cutting)  # every leg must be reachable under this rule
    h, w = sc.grids.shape[1:]
    if dataset is None and sc.meta.get("generator") in ("simple", "complex"):
        dataset = sc.meta["generator"]
    extra_opts = {} if belief is None else {"belief": belief}
    if recent is not None:  # else the agent's default
        extra_opts["recent"] = recent

    # d2m2n, d2m2n-own only: quantised messages; the planning threshold (else the card's)
    for flag, value in (("message-bits", message_bits), ("threshold", threshold)):
        if value is not None:
            if agent not in ("d2m2n", "d2m2n-own"):
                raise D2M2NError(f"--{flag} is for d2m2n and d2m2n-own, not {agent}")
            extra_opts[flag.replace("-", "_")] = value
    if threshold is not None and not 0.0 < threshold < 1.0:
        raise D2M2NError(f"--threshold is a probability in (0, 1), got {threshold}")
    if messages != "full":  # incremental messages: d2m2n, d2m2n-own and the Oracle
        from d2m2n.messaging import check_messages

        check_messages(messages)
        if agent not in ("d2m2n", "d2m2n-own", "oracle") or full_observability:
            raise D2M2NError(
                f"--messages {messages} is for d2m2n, d2m2n-own and oracle in the multi-robot "
                f"world, not {agent}" + (" with --full-observability" if full_observability else "")
            )
        extra_opts["messages"] = messages
    policy = make_agent(
        agent,
        full_observability,
        corner_cutting=corner_cutting,
        checkpoint=checkpoint,
        dataset=dataset,
        size=h if h == w else None,
        device=device,
        grids=sc.grids,
        memory=memory,
        fov=fov,
        sample=sample,
        seed=seed,
        repair=repair,
        avoid_robots=avoid_robots,
        **extra_opts,
    )
    t0 = time.perf_counter()
    extra: dict = {}
    if full_observability:
        res = rollout_full_observability(sc, policy, corner_cutting, deadlock=True)
    else:
        res = simulate(sc, policy, world, seed, record_paths=paths is not None)
        msg = int(policy.message_bytes())
        extra = team_metrics(res.on_goal, res.goal_time) | {
            "neighbours_per_step": res.neighbours,
            "message_bytes": msg,
            "bytes_received_per_robot_step": res.neighbours * msg,
            "robot_steps": res.robot_steps,
            "collisions": collisions,
            "coordination": coordination if collisions == "block" else None,
            "coordination_bytes_per_robot_step": res.coordination_bytes,
            "coordination_fallbacks": res.fallbacks,
            "horizon_steps": int(res.horizon.max()),
            "blocked_moves": res.blocked,
            "blocked_per_robot_step": res.blocked / max(res.correct.size, 1),
            "messages": messages,
        }
        stats = getattr(policy, "message_stats", lambda: None)()
        if stats is not None:  # incremental messages: what the links really carried
            extra |= {
                "message_bytes": round(stats["message_bytes"], 2),
                "message_bytes_full": msg,
                "message_bytes_max": stats["message_bytes_max"],
                "messages_sent": stats["messages_sent"],
                "bytes_received_per_robot_step": stats["bytes_sent"] / max(res.robot_steps, 1),
            }
    if paths is not None:
        from d2m2n import __version__
        from d2m2n.paths import save_paths

        meta = {"agent": agent, "world": asdict(world), "seed": seed, "version": __version__}
        save_paths(paths, res.paths, res.present, meta)
    out = summarize(sc, res)
    out.update(extra)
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
            "memory": str(getattr(policy, "memory_path", "")) or None,
            "belief": getattr(policy, "belief_kind", None),
            "repair": getattr(policy, "repair", None),
            "recent": getattr(policy, "recent", None),  # d2m2n-own: None, all its readings
            "message_bits": getattr(policy, "message_bits", None),
            "threshold": getattr(policy, "threshold", None),
            "variant": getattr(policy, "card", {}).get("variant"),
            "parameters": getattr(policy, "card", {}).get("parameters"),
            "sample": sample if agent == "magat" else None,
            "avoid_robots": getattr(policy, "avoiding", None),
            "version": __version__,
        }
    )
    return out


def summary_line(res: dict) -> str:
    """What ``d2m2n evaluate`` prints for :func:`evaluate`'s result."""
    blocked = res.get("blocked_per_robot_step") if res.get("collisions") == "block" else None
    return (
        f"{res['agent']}: asa {res['asa']:.4f}  spl {res['spl']:.4f}  "
        f"success {res['success_rate']:.4f}"
        + (f"  csr {res['csr']:.4f}  isr {res['isr']:.4f}" if "csr" in res else "")
        + f"  ({res['episodes']} episodes x {res['robots']} "
        f"robots, {res['decisions']} decisions, {res['wall_seconds']:.2f}s)"
        + (f"  blocked {blocked:.4f}/robot-step" if blocked is not None else "")
        + (
            f"  messages {res['message_bytes']:.1f} B mean, {res['message_bytes_max']} B max "
            f"(full {res['message_bytes_full']} B)"
            if "message_bytes_full" in res
            else ""
        )
    )
