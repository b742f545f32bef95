"""E8 (beyond the paper): scale. SPL and success against the map size (16, 32, 64) and the team
size (4, 8, 16, 32), on COMPLEX floorplans and on whole MAPF-benchmark maps, with inter-robot
collisions ignored (the paper's rule) and blocked, and each agent's message bytes per robot-step
beside the bit-packed map's size.

- Maps: COMPLEX floorplans of every size (held-out scenario seeds of their own); the MAPF
  benchmark's 32×32 (maze, random, rooms) and 64×64 (rooms, random) maps shipped in
  ``data/movingai``, whole, with random tasks (rule ``any``, distinct starts; episodes spread
  evenly over the maps). The benchmark's own ``.scen`` convention gives one episode per file
  (``d2m2n generate mapf --scen``); too few files ship to fill a point, so E8 draws tasks.
- Agents: the Oracle (exact shared map), the Oracle without communication (range 0: each robot
  its own exact map; what messages add is the difference), MAGAT (ego windows; the shipped
  16×16 model on every size), the true-map expert (an upper bound), and D2M2N and
  ``d2m2n-own`` with the default memory of each size (16×16: H = 128 at 8 bits a value; 32×32 and
  64×64: the grid memory, one file for both, whose message grows with the map).
- Three rules run on the same scenario file: collisions ignored; blocked under the freeze rule
  (a move into a held cell waits; the Oracles plan around adjacent robots, their default then);
  blocked with PIBT coordination among robots in range. Blocked moves per robot-step, CSR
  (every robot of an episode on its goal at the end) and ISR are reported.

Each agent under each rule at each (maps, size, team) is one task of a sweep
(:mod:`d2m2n.sweep`; the dearest, a memory agent at 64×64 with 32 robots, under an hour of one
core), kept in ``out/tasks`` as it finishes (a rerun skips it); a point's tasks share one
scenario file, made by the first. Then ``e8.json``, ``e8.md`` and ``e8.png``.
"""

from __future__ import annotations

import contextlib
from pathlib import Path

from d2m2n.agents import AGENTS
from d2m2n.configs import command_line, flag
from d2m2n.configs.experiments import E8_EPISODES as EPISODES
from d2m2n.configs.experiments import E8_FAMILIES as FAMILIES
from d2m2n.configs.experiments import E8_LARGE_TEAMS as LARGE_TEAMS
from d2m2n.configs.experiments import E8_SIZES as SIZES
from d2m2n.configs.experiments import E8_TEAMS as TEAMS
from d2m2n.configs.experiments import E8Config
from d2m2n.errors import D2M2NError
from d2m2n.evaluation import evaluate
from d2m2n.experiments import Experiment, RunSettings, save_result
from d2m2n.experiments.e8_report import (
    HEADLINE,
    headline_rows,
    plot_e8,
    plot_e8_scale,
    report_section,
    table,
)
from d2m2n.experiments.episodes import MAPF_MAPS
from d2m2n.experiments.episodes import e8_point_seed as point_seed
from d2m2n.experiments.episodes import e8_scenarios as scenarios
from d2m2n.maps.movingai import MAPS, checkout_maps
from d2m2n.sweep import Plan, Task, run_plan
from d2m2n.world.scenarios import Scenarios, load_scenarios, save_scenarios
from d2m2n.world.sim import WorldConfig

RULES = {"ignore": ("ignore", "pibt"), "freeze": ("block", "none"), "pibt": ("block", "pibt")}
"""E8's interaction rules: (collisions, coordination) — ignored (the paper's), blocked under the
freeze rule, blocked with PIBT coordination (:mod:`d2m2n.world.coordination`)."""
LINEUP = ("oracle", "oracle-alone", "magat", "d2m2n", "d2m2n-own", "expert")
"""E8's agents and variants, in its tables' order."""
MEMORY_AGENTS = tuple(a for a in LINEUP if AGENTS[a].memory)


QUICK = E8Config.QUICK
MAPS_DIR = MAPS


def bitmap_bytes(size: int) -> int:
    """The whole map, one bit a cell: what an exact map message costs."""
    return (size * size + 7) // 8


def point_teams(size: int, cfg: E8Config) -> tuple[int, ...]:
    """The teams E8 runs at ``size``: ``teams`` up to 64 a side, ``large_teams`` above."""
    return cfg.teams if size <= max(SIZES) else cfg.large_teams


def _agent_runs(size: int) -> list[tuple[str, str, dict]]:
    """(result key, agent, options) of every agent at ``size``."""
    runs = [(a, AGENTS[a].base or a, dict(AGENTS[a].world)) for a in LINEUP if not AGENTS[a].memory]
    for key, _, opts in runs:
        if key == "magat":  # the ego checkpoint of E8's view
            opts["checkpoint"] = _magat_checkpoint()
    if memory_name(size):
        runs[:0] = [(a, a, {}) for a in MEMORY_AGENTS]
    return runs


def memory_name(size: int) -> str | None:
    """The default memory shipped for ``size`` (its file stem), or ``None``."""
    from d2m2n.checkpoints import SHIPPED, shipped_name

    name = shipped_name("mm", "complex", size)
    return name if (SHIPPED / f"{name}.safetensors").is_file() else None


def _magat_checkpoint() -> str:
    from d2m2n.checkpoints import SHIPPED, shipped_name

    return str(SHIPPED / f"{shipped_name('magat-ego', fov=WorldConfig.fov)}.safetensors")


KEEP = (
    "wall_seconds",
    "robot_steps",
    "csr",
    "isr",
    "spl",
    "success_rate",
    "asa",
    "message_bytes",
    "bytes_received_per_robot_step",
    "blocked_per_robot_step",
    "neighbours_per_step",
)
"""What a point keeps of an agent's evaluation."""


def run_agent(sc: Scenarios, size: int, rule: str, seed: int, key: str) -> dict:
    """The agent ``key`` of :func:`_agent_runs` on the episodes ``sc`` under ``rule``: what
    :data:`KEEP` names of its evaluation, and its message bytes whole and incremental."""
    collisions, coordination = RULES[rule]
    _, agent, opts = next(r for r in _agent_runs(size) if r[0] == key)
    world = {"fov": WorldConfig.fov, "comm_range": WorldConfig.comm_range, **opts}
    ck = world.pop("checkpoint", "default")
    if AGENTS[agent].delta_messages and world["comm_range"] > 0:
        world["messages"] = "delta"  # the same run; it also counts the incremental bytes
        # (d2m2n.world.comms: only the blocks changed since the sender last reached a receiver)
    r = evaluate(
        sc,
        agent,
        seed=seed,
        collisions=collisions,
        coordination=coordination,
        checkpoint=ck,
        **world,
    )
    out = {k: r[k] for k in KEEP if r.get(k) is not None}
    if "message_bytes_full" in r:
        out |= {"message_bytes": r["message_bytes_full"], "delta_bytes": r["message_bytes"]}
    if key == "oracle-alone":
        out["message_bytes"] = 0  # no one in range: it sends nothing
    return out


TIMINGS = ("wall_seconds",)
"""What a point keeps that is measured, not computed: it differs between runs of the same seeds."""


def without_timings(points: list[dict]) -> list[dict]:
    """``points`` with :data:`TIMINGS` left out: what the same seeds give on any machine."""
    return [
        p
        | {
            "agents": {
                a: {k: v for k, v in m.items() if k not in TIMINGS} for a, m in p["agents"].items()
            }
        }
        for p in points
    ]


def plan_e8(
    out: Path,
    episodes: int = EPISODES,
    sizes: tuple[int, ...] = SIZES,
    teams: tuple[int, ...] = TEAMS,
    families: tuple[str, ...] = FAMILIES,
    maps_dir: Path = MAPS_DIR,
    command: str | None = None,
    only: tuple[tuple[str, int, int], ...] | None = None,
    large_teams: tuple[int, ...] = LARGE_TEAMS,
    large_episodes: int = E8Config.large_episodes,
) -> Plan:
    """E8 as a sweep: one task per agent and rule at each (maps, size, team), a point's tasks on
    one scenario file, kept in ``out/tasks``; finishing writes ``e8.json``, ``e8.md`` and
    ``e8.png``. ``only``: just these (family, size, team) points of the grid (``reproduce
    --quick``: :data:`HEADLINE`)."""
    cfg = E8Config(
        episodes,
        tuple(sizes),
        tuple(teams),
        tuple(families),
        str(maps_dir),
        tuple(large_teams),
        large_episodes,
    )
    cfg.check()
    maps_dir = checkout_maps(maps_dir)
    grid = [
        (fam, s, k)
        for fam in families
        for s in sizes
        for k in point_teams(s, cfg)
        if (fam == "complex" or s in MAPF_MAPS) and (only is None or (fam, s, k) in only)
    ]
    command = command or command_line("d2m2n experiment e8", cfg, out=out)
    tasks: dict[tuple, Task] = {}
    for fam, s, k in grid:
        n = episodes if s <= max(SIZES) else large_episodes
        point = {"family": fam, "size": s, "robots": k, "episodes": n, "maps_dir": maps_dir}
        point["scenarios"] = out / "tasks" / f"{fam}-{s}-{k}-{n}.npz"
        for rule in RULES:
            for key, _, _ in _agent_runs(s):
                # a memory agent's result kept from before another memory shipped reruns
                memory = {"memory": memory_name(s)} if key in MEMORY_AGENTS else {}
                tasks[fam, s, k, rule, key] = Task(
                    f"e8/{fam}-{s}-{k}/{rule}/{key}",
                    _agent_task,
                    {**point, "rule": rule, "agent": key, **memory},
                    command=command,
                    result=out / "tasks" / f"{fam}-{s}-{k}" / f"{rule}-{key}.json",
                    cost=s * s * k * (8 if key in MEMORY_AGENTS else 1),  # the dearest first
                )

    def finish(results: dict) -> dict:
        points = []
        for fam, s, k in grid:
            for rule in RULES:
                agents = {key: tasks[fam, s, k, rule, key] for key, _, _ in _agent_runs(s)}
                points.append(
                    {
                        "family": fam,
                        "size": s,
                        "robots": k,
                        "rule": rule,
                        "collisions": RULES[rule][0],
                        "episodes": next(iter(agents.values())).kwargs["episodes"],
                        "bitmap_bytes": bitmap_bytes(s),
                        "memory": memory_name(s),
                        "agents": {key: results[t.key] for key, t in agents.items()},
                    }
                )
        result = _result(points, episodes)

        saved = save_result(out, "e8", result, table, plot_e8)
        if len({p["size"] for p in result["points"]}) > 1:
            plot_e8_scale(out / "e8-scale.png", result)
        return saved

    return Plan("E8", list(tasks.values()), finish)


def run_e8(
    out: Path,
    episodes: int = EPISODES,
    sizes: tuple[int, ...] = SIZES,
    teams: tuple[int, ...] = TEAMS,
    families: tuple[str, ...] = FAMILIES,
    progress: bool = True,
    maps_dir: Path = MAPS_DIR,
    workers: int = 1,
    ray: str | None = None,
    large_teams: tuple[int, ...] = LARGE_TEAMS,
    large_episodes: int = E8Config.large_episodes,
) -> dict:
    """Every point of the grid (see :func:`plan_e8`; ``workers`` / ``ray``: see
    :mod:`d2m2n.sweep`); seeds are fixed per point, so the results do not depend on them."""
    plan = plan_e8(
        out, episodes, sizes, teams, families, maps_dir, None, None, large_teams, large_episodes
    )
    return run_plan(plan, workers, ray, progress)


def _agent_task(
    family: str,
    size: int,
    robots: int,
    episodes: int,
    maps_dir: Path,
    scenarios: Path,
    rule: str,
    agent: str,
    memory: str | None = None,
) -> dict:
    """One task: one agent under one rule at one (family, size, team), on the point's scenario
    file, made once and kept at ``scenarios`` for the point's other tasks (``memory``: the
    default memory of ``size`` a memory agent loads, recorded)."""
    sc = point_scenarios(Path(scenarios), family, size, robots, episodes, Path(maps_dir))
    return run_agent(sc, size, rule, point_seed(family, size, robots), agent)


def point_scenarios(
    path: Path, family: str, size: int, robots: int, episodes: int, maps_dir: Path
) -> Scenarios:
    """:func:`scenarios` of one point, read from ``path`` when an earlier task of the point
    kept them there (made from the same seeds: the same episodes), else made and kept."""
    if path.is_file():
        with contextlib.suppress(D2M2NError):
            return load_scenarios(path)
    sc = scenarios(family, size, robots, episodes, maps_dir)
    with contextlib.suppress(OSError):  # a cache only: a folder this worker cannot write
        path.parent.mkdir(parents=True, exist_ok=True)
        save_scenarios(path, sc)
    return sc


def _result(points: list[dict], episodes: int) -> dict:
    return {
        "experiment": "E8",
        "episodes_per_point": episodes,
        "large_episodes_per_point": max(
            (p["episodes"] for p in points if p["size"] > max(SIZES)), default=None
        ),
        "fov": WorldConfig.fov,
        "comm_range": WorldConfig.comm_range,
        "agents": [a for a in LINEUP if any(a in p["agents"] for p in points)],
        "mapf_maps": {str(k): list(v) for k, v in MAPF_MAPS.items()},
        "d2m2n_memory": {str(s): memory_name(s) for s in sorted({p["size"] for p in points})},
        "points": points,
    }


def check(cfg: E8Config) -> None:
    """The maps folder holds the MAPF-benchmark maps of the sizes asked (before any work)."""
    d = checkout_maps(cfg.maps)
    if "mapf" in cfg.families and not all(
        (d / f"{m}.map").is_file()
        for s in cfg.sizes
        if s <= max(SIZES)
        for m in MAPF_MAPS.get(s, ())
    ):
        raise D2M2NError(f"E8: the MAPF-benchmark maps are not in {d} (give {flag('maps')} DIR)")


def command(cfg: E8Config, out: Path, **sweep) -> str:
    """``d2m2n experiment e8``: run ``cfg`` into ``out``; returns what was written and the table."""
    c = cfg
    check(c)
    big = {"large_teams": c.large_teams, "large_episodes": c.large_episodes}
    res = run_e8(
        out, c.episodes, c.sizes, c.teams, c.families, maps_dir=Path(c.maps), **big, **sweep
    )
    return f"wrote {out / 'e8.json'}, {out / 'e8.md'} and {out / 'e8.png'}\n{table(res)}"


def plan_run(name: str, out: Path, run: RunSettings) -> Plan:
    """E8 in ``d2m2n reproduce``: the quick run makes the headline's points only."""
    maps_dir = checkout_maps()
    quick = run.quick
    return plan_e8(
        out,
        min(run.episodes, QUICK["episodes"] if quick else EPISODES),
        SIZES,
        tuple(sorted({k for _, _, k in HEADLINE})) if quick else TEAMS,
        FAMILIES if (maps_dir / "room-64-64-8.map").is_file() else ("complex",),
        maps_dir,
        command=run.command,
        only=tuple(HEADLINE) if quick else None,
    )


def report(results: dict, quick: bool, missing: dict) -> list[str]:
    """The report's E8 section (nothing when the run left E8 out)."""
    if "e8" in results:
        return report_section(results["e8"])
    if "e8" in missing:
        return ["## E8 — scale (beyond the paper)", "", f"Missing: {missing['e8']}.", ""]
    return []


EXPERIMENT = Experiment(
    ("e8",), plan_run, report, lambda results: headline_rows(results.get("e8")), beyond=True
)
