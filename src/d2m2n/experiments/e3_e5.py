"""E3–E5: the multi-robot task under partial observability (COMPLEX 16×16; docs/results.md).

- E3: SPL against the number of robots (1–6), the communication range (4–14) and the field of
  view (5–15), the other two at the defaults (4 robots, range 8, 7×7 field); and the defaults'
  episodes once more with bodies (collisions blocked, PIBT coordination: SPL, CSR, ISR);
- E4: SPL against the sensor noise p ∈ {0, .005, .01, .02, .05};
- E5: SPL of each goal index 1–5 when every robot visits five goals in order.

Every point runs on its own freshly generated held-out scenario file (``--episodes``, at least
500 by default) with every multi-robot agent but the true-map expert: D2M2N, D2M2N with its own
map, MAGAT (argmax; at the E3 defaults also sampling from its softmax, once; a field of view
without a shipped MAGAT model is left out of MAGAT's curve unless the models are trained) and the
Oracle. ``style`` picks whose floorplans the held-out maps are: this project's (``e3.json``, …)
or the authors' (``e3-authors.json``, …, on scenario seeds of their own).
"""

from __future__ import annotations

from pathlib import Path

from d2m2n.agents import AGENTS, NAMES
from d2m2n.checkpoints import MemoryChoice, choose_memory
from d2m2n.configs import command_line
from d2m2n.configs.experiments import E3E5Config
from d2m2n.evaluation import evaluate
from d2m2n.experiments import Experiment, RunSettings
from d2m2n.experiments.e3_e5_report import headline_rows, report_block, save
from d2m2n.experiments.episodes import E3_DEFAULTS as DEFAULTS
from d2m2n.experiments.episodes import E3_SEED as SEED
from d2m2n.experiments.episodes import E3_SWEEPS as SWEEPS
from d2m2n.experiments.episodes import STYLE_SEED
from d2m2n.maps.generate import generate_scenarios
from d2m2n.sweep import Plan, Task, run_plan

NOISE = [0.0, 0.005, 0.01, 0.02, 0.05]
# Paper numbers (D2M2N, MAGAT); E3's figure gives no table, only D2M2N ≈ 0.66, MAGAT ≈ 0.13 and
# Oracle ≈ D2M2N + 0.2 at the defaults.
PAPER = {
    "E3_defaults": {"d2m2n": 0.66, "magat": 0.13, "oracle": 0.86},
    "E4": {"d2m2n": [0.66, 0.63, 0.59, 0.53, 0.42], "magat": [0.13, 0.13, 0.12, 0.11, 0.10]},
    "E5": {"d2m2n": [0.60, 0.66, 0.70, 0.74, 0.78], "magat": [0.13] * 5},
}


def memory_models(memory: str | MemoryChoice) -> dict[str, str] | None:
    """``models`` for the memory agents on the memory ``memory`` with the shipped VIN (``None``:
    the shipped default memory too)."""
    memory = choose_memory(memory)
    return None if memory.is_default else {"vin": "default", "memory": memory.value}


def agents_to_run() -> list[str]:
    """Every multi-robot agent but the true-map expert (it scores 1.0 by construction)."""
    return [a for a in NAMES if AGENTS[a].sim and a != "expert"]


def result_name(experiment: str, style: str = "project") -> str:
    """The file stem of ``experiment``'s results on ``style``'s floorplans (``e3``, ``e3-authors``)."""
    if style not in STYLE_SEED:
        from d2m2n.errors import D2M2NError

        raise D2M2NError(f"unknown style {style!r}; choose one of {', '.join(STYLE_SEED)}")
    return experiment if style == "project" else f"{experiment}-{style}"


TASKS = {result_name(e, s): (e, s) for s in STYLE_SEED for e in ("e3", "e4", "e5")}
"""Every multi-robot result by name (``e3`` … ``e5-authors``): its experiment and style."""


def _choose(agents: list[str] | None, out: Path, name: str, episodes: int):
    """The agents to run now and the earlier results to keep: with ``agents`` given, the other
    agents' numbers already in ``out/name.json`` (same episodes per point) are kept."""
    import json

    from d2m2n.errors import D2M2NError

    every = agents_to_run()
    if agents is None:
        return every, None
    bad = [a for a in agents if a not in every]
    if bad:
        raise D2M2NError(f"unknown agent(s) {', '.join(bad)}; choose from {', '.join(every)}")
    f = out / f"{name}.json"
    prev = json.loads(f.read_text()) if f.is_file() else None
    n = (prev or {}).get("episodes_per_point", (prev or {}).get("episodes"))
    return agents, (prev if n == episodes else None)


def _merged(new: dict, old: dict | None) -> dict:
    """One point's agents: the earlier run's, overwritten by this run's."""
    return {**(old or {}), **new}


def _order(result_agents: set[str]) -> list[str]:
    return [a for a in agents_to_run() if a in result_agents]


def _point(
    robots: int,
    goals: int,
    episodes: int,
    seed: int,
    agents: list[str],
    sampled_magat: bool = False,
    magat_dir: Path | None = None,
    models: dict[str, str] | None = None,
    style: str = "project",
    **world,
) -> dict:
    seed += STYLE_SEED[style]
    sc = generate_scenarios(
        "complex", 16, episodes, robots=robots, goals=goals, seed=seed, style=style
    )
    out = {}
    runs = [(a, a, False) for a in agents]
    if sampled_magat and "magat" in agents:  # reported once: MAGAT sampling from its softmax
        runs.append(("magat-sampled", "magat", True))
    for key, a, sample in runs:
        ck, mem = "default", "default"
        if models is not None and AGENTS[a].memory == "chosen":  # --memory, or retrained ones
            ck, mem = models["vin"], models["memory"]
        if AGENTS[a].memory == "paper":  # the paper's memory (the full run's retrained one)
            ck, mem = (models or {}).get("vin", "default"), (models or {}).get("paper", "paper")
        if a == "magat":
            from d2m2n.checkpoints import SHIPPED, shipped_name
            from d2m2n.experiments.recipes import magat_checkpoint

            name = shipped_name("magat-ego", fov=world["fov"])
            if magat_dir is None and not (SHIPPED / f"{name}.safetensors").is_file():
                continue  # not shipped (the full reproduction trains it); the point lacks MAGAT
            ck = magat_checkpoint(name, magat_dir)
        r = evaluate(
            sc,
            a,
            full_observability=False,
            seed=seed,
            sample=sample,
            checkpoint=ck,
            memory=mem,
            **world,
        )
        keep = (
            "spl",
            "success_rate",
            "asa",
            "episodes",
            "robots",
            "neighbours_per_step",
            "bytes_received_per_robot_step",
            "message_bytes",
            "spl_per_goal",
            "variant",
            "parameters",
            "csr",
            "isr",
        )
        out[key] = {k: r[k] for k in keep if r.get(k) is not None}
        if AGENTS[a].memory:
            out[key]["memory"] = str(mem)
    return out


def _memories(entries) -> dict[str, str]:
    """The memory each memory agent used, from a result's per-point entries (``{agent: name}``;
    the plot labels a non-default one)."""
    return {a: e["memory"] for pts in entries for a, e in pts.items() if "memory" in e}


def _command(experiment: str, out: Path, episodes: int, agents, models, style: str) -> str:
    """The command that resumes one of these experiments."""
    memory = models["memory"] if models else E3E5Config.memory
    cfg = E3E5Config(episodes, tuple(agents or ()), memory, style)
    return command_line(f"d2m2n experiment {experiment}", cfg, out=out)


def _tasks(name: str, out: Path, command: str, points: list[tuple[str, dict]]) -> list[Task]:
    """One task per point (``(key, _point's arguments)``), kept in ``out/tasks``."""
    return [
        Task(
            f"{name}/{key}",
            _point,
            kw,
            command=command,
            result=out / "tasks" / f"{name}-{key}.json",
            cost=kw["robots"] * kw["goals"] * (1 + len(kw["agents"])),
        )
        for key, kw in points
    ]


def _world(**changes) -> dict:
    cfg = {**DEFAULTS, **changes}
    return {"fov": cfg["fov"], "comm_range": cfg["comm_range"], "noise": cfg["noise"]}


def plan_e3(
    out: Path,
    episodes: int = E3E5Config.episodes,
    magat_dir: Path | None = None,
    agents: list[str] | None = None,
    models: dict[str, str] | None = None,
    style: str = E3E5Config.style,
    defaults_only: bool = False,
    command: str | None = None,
) -> Plan:
    """E3 as a sweep, one task a point; finishing writes ``e3.json`` and ``e3.png``
    (``agents``: only those, keeping the others' results already in ``out``; ``defaults_only``:
    only the point at the defaults, the same numbers as in the full sweep)."""
    name = result_name("e3", style)
    command = command or _command("e3", out, episodes, agents, models, style)
    agents, prev = _choose(agents, out, name, episodes)
    todo = [
        (si, sweep, i, v)
        for si, (sweep, values) in enumerate(SWEEPS.items())
        for i, v in enumerate(values)
        if not defaults_only or (si == 0 and v == DEFAULTS[sweep])
    ]
    points = []
    for si, sweep, i, v in todo:
        cfg = {**DEFAULTS, sweep: v}
        kw = dict(
            robots=cfg["robots"],
            goals=1,
            episodes=episodes,
            seed=SEED + 1_000 * si + 100 * i,  # fixed per point (str hash is salted)
            agents=agents,
            sampled_magat=si == 0 and cfg == DEFAULTS,
            magat_dir=magat_dir,
            models=models,
            style=style,
            **_world(**{sweep: v}),
        )
        points.append((f"{sweep}-{v}", kw))
        if si == 0 and cfg == DEFAULTS:  # the paper's setting with bodies: the same episodes
            points.append(("bodies", {**kw, "sampled_magat": False, "collisions": "block"}))
    tasks = _tasks(name, out, command, points)
    bodies = next((t for t in tasks if t.key.endswith("/bodies")), None)
    tasks_sweep = [t for t in tasks if t is not bodies]

    def finish(results: dict) -> dict:
        sweeps: dict[str, list] = {}
        for (_, sweep, _, v), t in zip(todo, tasks_sweep, strict=True):
            old = next(
                (
                    p["agents"]
                    for p in (prev or {}).get("sweeps", {}).get(sweep, [])
                    if p["value"] == v
                ),
                None,
            )
            sweeps.setdefault(sweep, []).append(
                {"value": v, "agents": _merged(results[t.key], old)}
            )
        result = {
            "experiment": "E3",
            "style": style,
            "episodes_per_point": episodes,
            "defaults": DEFAULTS,
            "agents": _order({a for pts in sweeps.values() for p in pts for a in p["agents"]}),
            "sweeps": sweeps,
            "memory": _memories(p["agents"] for pts in sweeps.values() for p in pts),
            "paper": PAPER["E3_defaults"],
        }
        if bodies is not None:  # the defaults with collisions blocked and PIBT coordination
            old = (prev or {}).get("bodies", {}).get("agents")
            result["bodies"] = {
                "collisions": "block",
                "coordination": "pibt",
                "agents": _merged(results[bodies.key], old),
            }
        save(out, name, result)
        return result

    return Plan(name.upper(), tasks, finish)


def plan_e4(
    out: Path,
    episodes: int = E3E5Config.episodes,
    magat_dir: Path | None = None,
    agents: list[str] | None = None,
    models: dict[str, str] | None = None,
    style: str = E3E5Config.style,
    command: str | None = None,
) -> Plan:
    """E4 (sensor noise) as a sweep, one task a noise level; writes ``e4.json`` and ``e4.png``."""
    name = result_name("e4", style)
    command = command or _command("e4", out, episodes, agents, models, style)
    agents, prev = _choose(agents, out, name, episodes)
    common = dict(robots=DEFAULTS["robots"], goals=1, episodes=episodes, agents=agents)
    common |= dict(magat_dir=magat_dir, models=models, style=style)
    tasks = _tasks(
        name,
        out,
        command,
        [
            (f"noise-{p}", {**common, "seed": SEED + 7_000 + i, **_world(noise=p)})
            for i, p in enumerate(NOISE)
        ],
    )

    def finish(results: dict) -> dict:
        points = [
            {
                "value": p,
                "agents": _merged(results[t.key], prev["points"][i]["agents"] if prev else None),
            }
            for i, (p, t) in enumerate(zip(NOISE, tasks, strict=True))
        ]
        result = {
            "experiment": "E4",
            "style": style,
            "episodes_per_point": episodes,
            "defaults": DEFAULTS,
            "agents": _order({a for p in points for a in p["agents"]}),
            "points": points,
            "memory": _memories(p["agents"] for p in points),
            "paper": PAPER["E4"],
        }
        save(out, name, result)
        return result

    return Plan(name.upper(), tasks, finish)


def plan_e5(
    out: Path,
    episodes: int = 500,
    goals: int = 5,
    magat_dir: Path | None = None,
    agents: list[str] | None = None,
    models: dict[str, str] | None = None,
    style: str = E3E5Config.style,
    command: str | None = None,
) -> Plan:
    """E5 (five goals per robot, SPL per goal index): one task per agent; writes ``e5.json``
    and ``e5.png``."""
    name = result_name("e5", style)
    command = command or _command("e5", out, episodes, agents, models, style)
    agents, prev = _choose(agents, out, name, episodes)
    common = dict(robots=DEFAULTS["robots"], goals=goals, episodes=episodes, seed=SEED + 8_000)
    common |= dict(magat_dir=magat_dir, models=models, style=style, **_world())
    tasks = _tasks(name, out, command, [(a, {**common, "agents": [a]}) for a in agents])

    def finish(results: dict) -> dict:
        res = {k: v for t in tasks for k, v in results[t.key].items()}
        merged = _merged(res, prev and prev["results"])
        result = {
            "experiment": "E5",
            "style": style,
            "episodes": episodes,
            "goals": goals,
            "defaults": DEFAULTS,
            "agents": _order(set(merged)),
            "results": merged,
            "memory": _memories([merged]),
            "paper": PAPER["E5"],
        }
        save(out, name, result)
        return result

    return Plan(name.upper(), tasks, finish)


def _runner(plan, doc: str):
    """``run_eN(out, episodes, progress, workers, ray, **plan options)``: ``plan``'s sweep run
    (``workers`` / ``ray``: :mod:`d2m2n.sweep`) and finished."""

    def run(
        out: Path,
        episodes: int = E3E5Config.episodes,
        progress: bool = True,
        workers: int = 1,
        ray: str | None = None,
        **kw,
    ) -> dict:
        return run_plan(plan(out, episodes, **kw), workers, ray, progress)

    run.__doc__ = doc
    return run


run_e3 = _runner(plan_e3, "E3: the three sweeps (see :func:`plan_e3`).")
run_e4 = _runner(plan_e4, "E4: sensor noise (see :func:`plan_e4`).")
run_e5 = _runner(plan_e5, "E5: five goals per robot (see :func:`plan_e5`).")


def command(name: str, cfg: E3E5Config, out: Path, **sweep) -> str:
    """``d2m2n experiment e3|e4|e5`` (``name``): run ``cfg`` into ``out``; returns what was
    written."""
    choose_memory(cfg.memory)  # a clear error for an unknown memory, before the first point
    run = {"e3": run_e3, "e4": run_e4, "e5": run_e5}[name]
    kw = {"agents": list(cfg.agents) or None, "models": memory_models(cfg.memory)}
    res = run(out, cfg.episodes, style=cfg.style, **kw, **sweep)
    stem = out / result_name(name, cfg.style)
    return f"wrote {stem}.json and {stem}.png (agents: {', '.join(res['agents'])})"


def plan_run(name: str, out: Path, run: RunSettings) -> Plan:
    """One of E3–E5 on one floorplan style in ``d2m2n reproduce`` (the quick run: the authors'
    floorplans at E3's defaults only)."""
    experiment, style = TASKS[name]
    kw = {"defaults_only": True} if run.quick and experiment == "e3" and style != "project" else {}
    plan = {"e3": plan_e3, "e4": plan_e4, "e5": plan_e5}[experiment]
    return plan(
        out,
        run.episodes,
        magat_dir=run.magat_dir,
        models=run.models,
        style=style,
        command=run.command,
        **kw,
    )


EXPERIMENT = Experiment(
    tuple(result_name(e, s) for s in STYLE_SEED for e in ("e3", "e4", "e5")),
    plan_run,
    report_block,
    headline_rows,
    quick_leaves_out=("e4-authors", "e5-authors"),
    uses=frozenset({"d2m2n", "magat"}),
)
