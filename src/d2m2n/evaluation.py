"""Evaluation: roll an agent out on a scenario file and report its metrics (docs/world.md)."""

from __future__ import annotations

import time
from dataclasses import asdict, fields, replace
from pathlib import Path

from d2m2n import __version__, metrics
from d2m2n.agents import AGENTS, NAMES, PLANNING_AGENTS, check_agent
from d2m2n.agents.make import make_agent
from d2m2n.configs import flag
from d2m2n.configs.evaluate import EvaluateConfig
from d2m2n.errors import D2M2NError
from d2m2n.world.grid import corner_rule
from d2m2n.world.paths import team_metrics
from d2m2n.world.rollout import RolloutResult, rollout_full_observability
from d2m2n.world.scenarios import Scenarios, validate
from d2m2n.world.sim import SimResult, WorldConfig, simulate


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


def scenarios_of(cfg: EvaluateConfig, path: Path) -> Scenarios:
    """The scenarios of ``path``: a scenario file, or a ``.map`` read by ``cfg``'s crop,
    episodes, scen and robots."""
    from d2m2n.maps.generate import load_any_scenarios

    scen = [Path(f) for f in cfg.scen]
    return load_any_scenarios(path, cfg.crop, cfg.episodes, cfg.seed, scen, cfg.robots)


WORLD_FIELDS = tuple(f.name for f in fields(WorldConfig))


def evaluate(
    sc: Scenarios,
    agent: str | None = None,
    *,
    config: EvaluateConfig | None = None,
    world: WorldConfig | None = None,
    **options,
) -> dict:
    """Evaluate ``agent`` on ``sc``; returns the JSON-ready metrics dict. ``config`` and
    ``world`` (defaults: :class:`EvaluateConfig`, :class:`~d2m2n.world.sim.WorldConfig`) with
    ``agent`` and ``options`` (fields of either) replaced.

    With ``full_observability`` every robot plans on the true map on its own (the single-robot
    setting of E2, with the deadlock rule); otherwise the episodes run in the multi-robot
    simulator with fields of view, communication and noise. ``paths``: write every robot's
    position at every step there (:mod:`d2m2n.world.paths`).
    """
    world = replace(
        world or WorldConfig(), **{k: options.pop(k) for k in WORLD_FIELDS if k in options}
    )
    cfg = replace(
        config or EvaluateConfig(), **options, **({} if agent is None else {"agent": agent})
    )
    world.check()
    cfg.check()
    check(cfg)
    _check_scenarios(sc, cfg, world)
    policy = make_agent(cfg.agent, cfg.full_observability, **_agent_options(sc, cfg, world))
    t0 = time.perf_counter()
    extra: dict = {}
    if cfg.full_observability:
        res = rollout_full_observability(sc, policy, world.move_rule, deadlock=True)
    else:
        res = simulate(sc, policy, world, cfg.seed, record_paths=cfg.paths is not None)
        extra = _world_metrics(res, policy, world, cfg.messages)
    if cfg.paths is not None:
        from d2m2n.world.paths import save_paths

        meta = {
            "agent": cfg.agent,
            "world": asdict(world),
            "seed": cfg.seed,
            "version": __version__,
        }
        if "per_episode" in extra:  # under a horizon: each episode's CSR, ISR, SoC, makespan
            meta["per_episode"] = extra["per_episode"]
        save_paths(cfg.paths, res.paths, res.present, meta)
    out = summarize(sc, res)
    out.update(extra)
    out.update({"wall_seconds": time.perf_counter() - t0, **_settings(sc, cfg, world, policy)})
    return out


def _check_scenarios(sc: Scenarios, cfg: EvaluateConfig, world: WorldConfig) -> None:
    """What ``sc`` must allow under ``cfg`` and ``world``, checked before any work."""
    if cfg.paths is not None and cfg.full_observability:
        raise D2M2NError(
            f"{flag('paths')} records the multi-robot world, not {flag('full_observability')}"
        )
    if world.collisions == "block" and not cfg.full_observability:
        from d2m2n.world.sim import check_bodies

        check_bodies(sc)
    if world.move_rule != corner_rule(sc.meta.get("corner_cutting", True)):
        validate(sc, "scenarios", world.move_rule)  # every leg reachable under this rule


def _agent_options(sc: Scenarios, cfg: EvaluateConfig, world: WorldConfig) -> dict:
    """The options :func:`~d2m2n.agents.make.make_agent` builds ``cfg.agent`` with; one line
    for an option the agent does not take."""
    agent = cfg.agent
    h, w = sc.grids.shape[1:]
    dataset = cfg.dataset
    if dataset is None and sc.meta.get("generator") in ("simple", "complex"):
        dataset = sc.meta["generator"]
    extra = {} if cfg.belief is None else {"belief": cfg.belief}
    if cfg.recent is not None:  # else the agent's default
        extra["recent"] = cfg.recent
    # d2m2n, d2m2n-own only: quantised messages; the planning threshold (else the card's)
    for name, value in (("message_bits", cfg.message_bits), ("threshold", cfg.threshold)):
        if value is not None:
            if agent not in ("d2m2n", "d2m2n-own"):
                raise D2M2NError(f"{flag(name)} is for d2m2n and d2m2n-own, not {agent}")
            extra[name] = value
    if cfg.messages != "full":  # incremental messages
        if not AGENTS[agent].delta_messages or cfg.full_observability:
            takers = ", ".join(a for a in NAMES if AGENTS[a].delta_messages)
            raise D2M2NError(
                f"{flag('messages')} {cfg.messages} is for {takers} in the multi-robot world, "
                f"not {agent}"
                + (f" with {flag('full_observability')}" if cfg.full_observability else "")
            )
        extra["messages"] = cfg.messages
    return {
        "corner_cutting": world.move_rule,
        "checkpoint": cfg.checkpoint,
        "vin_scope": cfg.vin_scope,
        "dataset": dataset,
        "size": h if h == w else None,
        "device": cfg.device,
        "grids": sc.grids,
        "memory": cfg.memory,
        "fov": world.fov,
        "sample": cfg.sample,
        "seed": cfg.seed,
        "repair": cfg.repair,
        "avoid_robots": cfg.avoid_robots,
        **extra,
    }


def _world_metrics(res, policy, world: WorldConfig, messages: str) -> dict:
    """What a multi-robot run adds to the metrics: the team's, messages, coordination, blocking."""
    msg = int(policy.message_bytes())
    out = team_metrics(res.on_goal, res.goal_time, world.horizon) | {
        "neighbours_per_step": res.neighbours,
        "message_bytes": msg,
        "bytes_received_per_robot_step": res.neighbours * msg,
        "robot_steps": res.robot_steps,
        "collisions": world.collisions,
        "coordination": world.rule if world.collisions == "block" else None,
        "coordination_bytes_per_robot_step": res.coordination_bytes,
        "coordination_fallbacks": res.fallbacks,
        "horizon_steps": int(res.horizon.max()),
        "blocked_moves": res.blocked,
        "blocked_per_robot_step": res.blocked / max(res.correct.size, 1),
        "wall_moves": res.wall_moves,
        "messages": messages,
    }
    stats = getattr(policy, "message_stats", lambda: None)()
    if stats is not None:  # incremental messages: what the links really carried
        out |= {
            "message_bytes": round(stats["message_bytes"], 2),
            "message_bytes_full": msg,
            "message_bytes_max": stats["message_bytes_max"],
            "messages_sent": stats["messages_sent"],
            "bytes_received_per_robot_step": stats["bytes_sent"] / max(res.robot_steps, 1),
        }
    return out


def _settings(sc: Scenarios, cfg: EvaluateConfig, world: WorldConfig, policy) -> dict:
    """What ran: the agent, the world's rules, and the settings the agent resolved."""
    card = getattr(policy, "card", {})
    return {
        "agent": cfg.agent,
        "full_observability": cfg.full_observability,
        "fov": world.fov,
        "comm_range": world.comm_range,
        "noise": world.noise,
        "seed": cfg.seed,
        "corner_cutting": world.corner_cutting,
        "moves": world.moves,
        "scenario_meta": sc.meta,
        "checkpoint": str(getattr(policy, "path", "")) or None,
        "memory": str(getattr(policy, "memory_path", "")) or None,
        "belief": getattr(policy, "belief_kind", None),
        "repair": getattr(policy, "repair", None),
        "recent": getattr(policy, "recent", None),  # d2m2n-own: None, all its readings
        "message_bits": getattr(policy, "message_bits", None),
        "threshold": getattr(policy, "threshold", None),
        "variant": card.get("variant"),
        "parameters": card.get("parameters"),
        "sample": cfg.sample if cfg.agent == "magat" else None,
        "avoid_robots": getattr(policy, "avoiding", None),
        "version": __version__,
    }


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


def check(cfg: EvaluateConfig) -> None:
    """What the config's own check cannot see: that the agent is one, and that ``--vin-scope``
    goes to an agent with a VIN; and that ``--paths`` can be written."""
    from d2m2n.io import check_output

    check_agent(cfg.agent)
    if cfg.paths is not None:
        check_output(cfg.paths)
    if cfg.vin_scope != "auto" and cfg.agent not in PLANNING_AGENTS:
        raise D2M2NError(
            f"{flag('vin_scope')} is for {', '.join(PLANNING_AGENTS)}, not {cfg.agent}"
        )


def command(scenarios: Path, cfg: EvaluateConfig, world: WorldConfig, json_out: Path | None) -> str:
    """``d2m2n evaluate``: ``cfg`` in ``world`` on the scenario file (or ``.map``)
    ``scenarios``; writes the metrics to ``json_out`` (if given) and returns their line."""
    from d2m2n.io import atomic_write_json

    check(cfg)

    res = evaluate(scenarios_of(cfg, scenarios), config=cfg, world=world) | {
        "scenarios": str(scenarios)
    }
    if json_out is not None:
        atomic_write_json(json_out, res)
    return summary_line(res)
