"""``d2m2n demo``: the main job. One COMPLEX scenario, every agent that exists, a table, a picture.

The agents grow with the project (D2M2N, Oracle and MAGAT join as their issues land); today it
runs the BFS expert (the upper bound every learned planner is measured against) and the shipped
VIN planner, both with the whole map in view.
"""

from __future__ import annotations

from pathlib import Path

from d2m2n.agents import AGENTS, make_agent
from d2m2n.evaluate import summarize
from d2m2n.io import atomic_write_json
from d2m2n.maps.scenarios import Scenarios, generate_scenarios, save_scenarios
from d2m2n.plots import plot_episode
from d2m2n.rollout import rollout_full_observability


def _demo_scenario(seed: int, robots: int, size: int, map_file: Path | None) -> Scenarios:
    if map_file is None:
        return generate_scenarios("complex", size, 1, robots=robots, seed=seed)
    from d2m2n.maps.movingai import crop_scenarios, read_map
    from d2m2n.maps.scenarios import load_scenarios

    if map_file.suffix.lower() == ".map":
        return crop_scenarios(
            read_map(map_file), size, 1, seed=seed, robots=robots, source=map_file.name
        )
    sc = load_scenarios(map_file)
    return Scenarios(sc.grids[:1], sc.starts[:1], sc.goals[:1], sc.meta)


def run_demo(
    out: Path, seed: int = 0, robots: int = 4, size: int = 16, map_file: Path | None = None
) -> dict:
    """Run the demo into ``out``; prints the table and returns the results."""
    sc = _demo_scenario(seed, robots, size, map_file)
    out.mkdir(parents=True, exist_ok=True)
    save_scenarios(out / "scenario.npz", sc)
    rows = {}
    paths = None
    h, w = sc.grids.shape[1:]
    dataset = (
        sc.meta.get("generator") if sc.meta.get("generator") in ("simple", "complex") else "complex"
    )
    for name in AGENTS:
        agent = make_agent(name, dataset=dataset, size=h if h == w else None)
        res = rollout_full_observability(sc, agent, record_paths=True)
        rows[name] = summarize(sc, res)
        paths = res.paths if name == "expert" else paths
    print(f"d2m2n demo: {sc.meta.get('generator', 'map')} {h}x{w}, {sc.robots} robots, seed {seed}")
    print("full observability: every robot plans on the true map")
    print(f"{'agent':<10} {'ASA':>7} {'SPL':>7} {'success':>8}")
    for name, r in rows.items():
        print(f"{name:<10} {r['asa']:>7.3f} {r['spl']:>7.3f} {r['success_rate']:>8.3f}")
    png = out / "episode.png"
    plot_episode(
        png,
        sc.grids[0],
        sc.starts[0],
        sc.goals[0],
        paths,
        title=f"expert paths, {h}x{w}, {sc.robots} robots (seed {seed})",
    )
    atomic_write_json(out / "results.json", {"seed": seed, "agents": rows, "meta": sc.meta})
    print(f"wrote {png}, {out / 'results.json'}, {out / 'scenario.npz'}")
    return rows
