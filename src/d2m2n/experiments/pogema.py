"""POGEMA's benchmark (beyond the paper): its Random and Mazes instances under its rules — four
moves and wait, 128 steps, every robot on the map to the end, solved when all stand on their
targets at once — beside the published results of LaCAM, SCRIMP, DCC and MAMBA on the same
instances, and refereed by POGEMA 1.4.0 itself.

- Map known (the published methods' information): the expert with the default coordination.
- Map unknown (ours): D2M2N, D2M2N + BFS and the Oracle at each view and communication range
  (11×11 is POGEMA's radius 5); the maps are padded with walls to 24×24 (exact: outside a map is
  a wall in both worlds), where the shipped 24×24 window memory and VIN run. POGEMA's own
  partially observed baseline, ``BatchAStarAgent``, runs in POGEMA's environment at each view.
- Referee: every episode's paths are replayed in POGEMA (``scripts/pogema-referee.sh``): its
  positions after every step and its CSR / ISR / SoC / makespan must equal ours.

One task per (suite, agents, run), kept in ``out/tasks``; then ``pogema.json``, ``pogema.md``
and ``pogema.png`` (CSR and SoC against the agent count, the published curves with 95%
intervals over their instances).
"""

from __future__ import annotations

import json
import os
import re
import subprocess
from pathlib import Path

import numpy as np

from d2m2n.agents import label
from d2m2n.configs.experiments import PogemaConfig
from d2m2n.errors import D2M2NError
from d2m2n.experiments import Experiment, RunSettings, save_result, section, table_start
from d2m2n.experiments.figures import plt, style
from d2m2n.io import atomic_save
from d2m2n.sweep import Plan, Task, run_plan

SEED = 8_600_001
SIDE = 24
"""The side the maps are padded to: the shipped 24×24 memory and VIN run there."""
MEMORY = "windows"
"""The map-unknown agents' memory: the shipped 24×24 one (random windows of the map, H = 32)."""
PUBLISHED = ("LaCAM", "SCRIMP", "DCC", "MAMBA")
SCRIPTS = Path(__file__).resolve().parents[3] / "scripts"
"""The referee's and BatchAStarAgent's scripts (a checkout's ``scripts/``: POGEMA runs in its
own environment, never imported here)."""
ASTAR = "astar"
KEEP = ("csr", "isr", "sum_of_costs", "makespan", "solved_episodes", "wall_seconds")


def runs(cfg: PogemaConfig) -> list[dict]:
    """Every run of ``cfg`` a (suite, count): the expert once (range 8), each map-unknown agent
    at each view and range, BatchAStarAgent at each view."""
    out = []
    for agent in cfg.agents:
        if agent == "expert":
            out.append(
                {"key": "expert", "agent": agent, "fov": 11, "comm_range": 8, "search": cfg.search}
            )
            continue
        for f in cfg.fovs:
            for r in cfg.ranges:
                out.append({"key": f"{agent}-f{f}-r{r}", "agent": agent, "fov": f, "comm_range": r})
    if cfg.astar:
        out += [
            {"key": f"{ASTAR}-f{f}", "agent": ASTAR, "fov": f, "comm_range": 0} for f in cfg.fovs
        ]
    return out


def run_label(run: dict) -> str:
    """A run's name in tables and legends."""
    f = run["fov"]
    if run["agent"] == "expert":
        return "expert (map known)"
    if run["agent"] == ASTAR:
        return f"POGEMA A* {f}x{f}"
    return f"{label(run['agent'])} {f}x{f}, range {run['comm_range']}"


def instances_file(out: Path, suite: str, team: int, instances: int) -> Path:
    """The scenario file of (suite, team), written once (atomically) into ``out/instances``."""
    from d2m2n.maps.pogema import pogema_scenarios, suite_files
    from d2m2n.world.scenarios import save_scenarios

    path = out / "instances" / f"{suite}-{team}-{instances}.npz"
    if not path.exists():
        path.parent.mkdir(parents=True, exist_ok=True)
        sc = pogema_scenarios(*suite_files(suite), team, source=suite, side=SIDE, first=instances)
        save_scenarios(path, sc)
    return path


def _script(name: str, *args) -> str:
    """Run ``scripts/NAME`` (POGEMA in its own environment); its output, or one line."""
    res = subprocess.run(
        ["bash", str(SCRIPTS / name), *map(str, args)], capture_output=True, text=True
    )
    if res.returncode not in (0, 1):
        raise D2M2NError(f"{name} failed: {res.stderr.strip().splitlines()[-1:]}")
    return res.stdout


def referee(paths: Path, scen: Path, horizon: int) -> dict:
    """POGEMA's replay of ``paths``: its means and the mismatches it found."""
    text = _script("pogema-referee.sh", paths, scen, horizon)
    last = text.strip().splitlines()[-1]
    means = dict(re.findall(r"(\w+) ([0-9.]+)[;\s]", last + " "))
    return {
        "mismatches": int(re.search(r"mismatches (\d+)", last).group(1)),
        "pogema": {k: float(v) for k, v in means.items() if k in ("CSR", "ISR", "SoC", "makespan")},
    }


def run_point(
    out: str, suite: str, team: int, instances: int, run: dict, horizon: int, judge: bool
) -> dict:
    """One task: ``run`` on the first ``instances`` ``team``-agent instances of ``suite``."""
    from d2m2n.evaluation import evaluate
    from d2m2n.world.scenarios import load_scenarios

    out = Path(out)
    scen = instances_file(out, suite, team, instances)
    point = {"suite": suite, "agents": team, "instances": instances, **run}
    if run["agent"] == ASTAR:
        dest = out / "astar" / f"{suite}-{team}-{run['key']}.json"
        dest.parent.mkdir(parents=True, exist_ok=True)
        _script("pogema-astar.sh", scen, horizon, (run["fov"] - 1) // 2, dest)
        got = json.loads(dest.read_text())
        return (
            point
            | {k: got[k] for k in ("csr", "isr", "sum_of_costs", "makespan")}
            | {"per_episode": got["per_episode"]}
        )
    paths = out / "paths" / f"{suite}-{team}-{run['key']}.npz"
    paths.parent.mkdir(parents=True, exist_ok=True)
    opts = {"fov": run["fov"], "comm_range": run["comm_range"], "paths": str(paths)}
    if "search" in run:
        opts["search"] = run["search"]
    if run["agent"] not in ("expert", "oracle"):  # the memory agents
        opts |= {"memory": MEMORY, "dataset": "complex"}
    r = evaluate(
        load_scenarios(scen), run["agent"], seed=SEED + team, collisions="block", moves=4,
        horizon=horizon, **opts,
    )  # fmt: skip
    point |= {k: r[k] for k in KEEP if k in r} | {"per_episode": r["per_episode"]}
    if judge:
        point["referee"] = referee(paths, scen, horizon)
    return point


def published(suite: str, maps: list[str]) -> dict:
    """The published per-instance CSR and SoC of each method on ``maps`` (by agent count, as
    text: what the JSON result holds)."""
    from d2m2n.maps.pogema import DATA

    data = json.loads((DATA / suite / "published.json").read_text())["methods"]
    out: dict = {}
    for method in PUBLISHED:
        for count, by_map in data.get(method, {}).items():
            rows = [by_map[m] for m in maps if m in by_map]
            if rows:
                out.setdefault(method, {})[count] = {
                    "csr": [r["CSR"] for r in rows],
                    "isr": [r["ISR"] for r in rows],
                    "sum_of_costs": [r["SoC"] for r in rows],
                }
    return out


def mean_ci(values) -> tuple[float, float]:
    """Mean and the half-width of its 95% interval (normal approximation)."""
    v = np.asarray(values, float)
    half = 1.96 * v.std(ddof=1) / np.sqrt(len(v)) if len(v) > 1 else 0.0
    return float(v.mean()), float(half)


def plan_pogema(
    out: Path, cfg: PogemaConfig | None = None, command: str | None = None, **options
) -> Plan:
    """The experiment: one task per (suite, count, run) (``cfg``, else a :class:`PogemaConfig`
    of ``options``)."""
    cfg = cfg or PogemaConfig(**options)
    cfg.check()
    command = command or cfg.command(out)
    every = runs(cfg)
    tasks = [
        Task(
            f"pogema/{s}-{k}-{run['key']}",
            run_point,
            {
                "out": str(out),
                "suite": s,
                "team": k,
                "instances": cfg.instances,
                "run": run,
                "horizon": cfg.horizon,
                "judge": cfg.referee and run["agent"] != ASTAR,
            },  # fmt: skip
            command=command,
            result=out / "tasks" / f"{s}-{k}-{run['key']}.json",
            cost=k * (4 if run["agent"] not in ("expert", ASTAR) else 1),
        )
        for s in cfg.suites
        for k in cfg.teams
        for run in every
    ]

    def finish(results: dict) -> dict:
        from d2m2n.maps.pogema import pogema_scenarios, suite_files

        pub = {}
        for s in cfg.suites:
            maps = pogema_scenarios(*suite_files(s), 1, first=cfg.instances).meta["maps"]
            pub[s] = published(s, maps)
        result = {
            "experiment": "POGEMA",
            "instances": cfg.instances,
            "horizon": cfg.horizon,
            "side": SIDE,
            "memory": MEMORY,
            "runs": every,
            "points": [results[t.key] for t in tasks],
            "published": pub,
        }
        return save_result(out, "pogema", result, table, plot_pogema)

    return Plan("POGEMA", tasks, finish)


def _cell(value, digits: str) -> str:
    return "—" if value is None else format(value, digits)


def table(result: dict) -> str:
    """Markdown: a row per (suite, agents): each run's CSR / SoC, then the published means."""
    every = result["runs"]
    head = (
        "| suite | agents | "
        + " | ".join(f"{run_label(r)} CSR / SoC" for r in every)
        + " | "
        + " | ".join(f"{m} CSR / SoC" for m in PUBLISHED)
        + " | replayed by POGEMA, mismatches |"
    )
    lines = table_start(
        f"POGEMA: the first {result['instances']} instances a suite, {result['horizon']} steps, "
        "four moves and wait, collisions blocked (POGEMA's soft collisions never undo a move of "
        "ours), CSR and SoC as POGEMA defines them; the published methods all read the map.",
        head,
    )
    by = {(p["suite"], p["agents"], p["key"]): p for p in result["points"]}
    for suite, team in dict.fromkeys((p["suite"], p["agents"]) for p in result["points"]):
        cells = []
        for r in every:
            p = by.get((suite, team, r["key"]))
            cells.append(
                "—" if p is None else f"{p['csr']:.3f} / {_cell(p.get('sum_of_costs'), '.0f')}"
            )
        for m in PUBLISHED:
            got = result["published"][suite].get(m, {}).get(str(team))
            cells.append(
                "—"
                if not got
                else f"{np.mean(got['csr']):.3f} / {np.mean(got['sum_of_costs']):.0f}"
            )
        judged = [
            by[(suite, team, r["key"])].get("referee")
            for r in every
            if (suite, team, r["key"]) in by
        ]
        bad = sum(j["mismatches"] for j in judged if j)
        n = sum(1 for j in judged if j)
        cells.append(f"{n} runs, {bad}" if n else "not run")
        lines.append(f"| {suite} | {team} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def _published_at(result: dict, suite: str, method: str) -> list[tuple[int, dict]]:
    got = result["published"][suite].get(method, {})
    return sorted((int(k), v) for k, v in got.items())


def plot_pogema(path: str | os.PathLike, result: dict) -> None:
    """CSR (top) and SoC (bottom) against the agent count, a column per suite: ours solid, the
    published methods dashed with their 95% intervals shaded, POGEMA's A* dotted."""
    suites = list(dict.fromkeys(p["suite"] for p in result["points"]))
    fig, axes = plt.subplots(
        2, len(suites), figsize=(5.2 * len(suites), 7.4), dpi=110, squeeze=False
    )
    greys = {"LaCAM": "#000000", "SCRIMP": "#e377c2", "DCC": "#bcbd22", "MAMBA": "#8c564b"}
    for col, suite in enumerate(suites):
        teams = sorted({p["agents"] for p in result["points"] if p["suite"] == suite})
        for row, key in enumerate(("csr", "sum_of_costs")):
            ax = axes[row, col]
            for m in PUBLISHED:
                have = [
                    (k, mean_ci(v[key])) for k, v in _published_at(result, suite, m) if k in teams
                ]
                if not have:
                    continue
                xs = [k for k, _ in have]
                mu = np.array([c[0] for _, c in have])
                half = np.array([c[1] for _, c in have])
                ax.plot(xs, mu, "--", color=greys[m], lw=1.2, label=f"{m} (published, map known)")
                ax.fill_between(xs, mu - half, mu + half, color=greys[m], alpha=0.12)
            for r in result["runs"]:
                pts = sorted(
                    (p for p in result["points"] if p["suite"] == suite and p["key"] == r["key"]),
                    key=lambda p: p["agents"],
                )
                if not pts:
                    continue
                c, marker, _ = ("#ff7f0e", "v", "") if r["agent"] == ASTAR else style(r["agent"])
                ls = (
                    ":"
                    if r["agent"] == ASTAR
                    else "-"
                    if r["comm_range"] or r["agent"] == "expert"
                    else "-."
                )
                alpha = 1.0 if r["fov"] == 11 else 0.55
                xs = [p["agents"] for p in pts]
                ys = [mean_ci(p["per_episode"][key]) for p in pts]
                ax.errorbar(
                    xs, [y[0] for y in ys], yerr=[y[1] for y in ys], fmt=ls, color=c,
                    marker=marker, alpha=alpha, capsize=2, label=run_label(r),
                )  # fmt: skip
            ax.set_xscale("log", base=2)
            ax.set_xticks(teams, [str(t) for t in teams])
            ax.grid(alpha=0.3)
            ax.set_xlabel("agents")
            if key == "csr":
                ax.set_ylim(-0.02, 1.02)
                ax.set_title(f"POGEMA {suite.capitalize()}")
            ax.set_ylabel("CSR" if key == "csr" else "sum of costs")
    axes[0, -1].legend(fontsize=6.5, loc="lower left")
    fig.suptitle(
        f"POGEMA, first {result['instances']} instances, {result['horizon']} steps, four moves\n"
        "(95% intervals over the instances)"
    )
    fig.tight_layout()
    atomic_save(path, lambda f: fig.savefig(f, format="png"))
    plt.close(fig)


def check(cfg: PogemaConfig) -> None:
    """What the run needs beyond its config: the repository's POGEMA scripts."""
    if (cfg.referee or cfg.astar) and not (SCRIPTS / "pogema-env.sh").is_file():
        raise D2M2NError(
            f"the referee and POGEMA's A* run from a checkout's scripts/ ({SCRIPTS} is missing); "
            "pass --no-referee --no-astar"
        )


def run_pogema(
    out: Path,
    cfg: PogemaConfig | None = None,
    progress: bool = True,
    workers: int = 1,
    ray: str | None = None,
    **options,
) -> dict:
    """Run the experiment (see :func:`plan_pogema`; ``workers`` / ``ray``: :mod:`d2m2n.sweep`)."""
    return run_plan(plan_pogema(out, cfg, **options), workers, ray, progress)


def command(cfg: PogemaConfig, out: Path, **sweep) -> str:
    """``d2m2n experiment pogema``: run ``cfg`` into ``out``; returns what was written and the
    table."""
    check(cfg)
    res = run_pogema(out, cfg, **sweep)
    return (
        f"wrote {out / 'pogema.json'}, {out / 'pogema.md'} and {out / 'pogema.png'}\n{table(res)}"
    )


REPORT_TITLE = "POGEMA's benchmark (beyond the paper): its instances, rules and referee"


def plan_run(name: str, out: Path, run: RunSettings) -> Plan:
    """The POGEMA experiment in ``d2m2n reproduce`` (the quick run: its quick preset)."""
    cfg = PogemaConfig(**(PogemaConfig.QUICK if run.quick else {}))
    return plan_pogema(out, cfg, command=run.command)


def report(results: dict, quick: bool, missing: dict) -> list[str]:
    """The report's POGEMA section (nothing when the run left it out)."""
    if "pogema" in results or "pogema" in missing:
        body = lambda r: [table(r), "![POGEMA](pogema/pogema.png)", ""]  # noqa: E731
        return section(REPORT_TITLE, "pogema", results, missing, body)
    return []


EXPERIMENT = Experiment(("pogema",), plan_run, report, quick_leaves_out=("pogema",), beyond=True)
"""In the full reproduction; the quick one leaves it out (its own ``--quick`` takes about four
minutes on two cores, and the quick reproduction keeps to ten)."""
