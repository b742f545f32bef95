"""``d2m2n demo``: the main job. One COMPLEX scenario, every agent that exists, tables, pictures.

In the multi-robot simulator (7×7 fields of view, communication range 8): D2M2N on the shipped
checkpoints (also with each robot's own map), MAGAT, the Oracle and the true-map expert; with the
whole map in view, the expert, the shipped VIN planner and the whole-map MAGAT. The picture and the animation show D2M2N's
episode, with every robot's decoded belief beside the map.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from d2m2n.agents.make import FULL_AGENTS, SIM_AGENTS, make_agent
from d2m2n.configs.experiments import DemoConfig
from d2m2n.evaluation import summarize
from d2m2n.io import atomic_write_json
from d2m2n.maps.generate import generate_scenarios
from d2m2n.render import animate_episode, plot_episode
from d2m2n.world.rollout import rollout_full_observability
from d2m2n.world.scenarios import Scenarios, save_scenarios
from d2m2n.world.sim import World, WorldConfig, simulate


def _demo_scenario(seed: int, robots: int, size: int, map_file: str | Path | None) -> Scenarios:
    if map_file is None:
        return generate_scenarios("complex", size, 1, robots=robots, seed=seed)
    from d2m2n.maps.movingai import crop_scenarios, read_map
    from d2m2n.world.scenarios import load_scenarios

    map_file = Path(map_file)
    if map_file.suffix.lower() == ".map":
        return crop_scenarios(
            read_map(map_file), size, 1, seed=seed, robots=robots, source=map_file.name
        )
    sc = load_scenarios(map_file)
    return Scenarios(sc.grids[:1], sc.starts[:1], sc.goals[:1], sc.meta)


def command(cfg: DemoConfig, out: Path) -> str:
    """``d2m2n demo``: run ``cfg`` into ``out`` (prints the tables as it goes); returns what was
    written."""
    frames = run_demo(out, cfg)["frames"]
    return (
        f"wrote {out / 'episode.png'}, {out / 'episode.gif'} ({frames} frames, orange lines: "
        "robots in communication range; right: each robot's decoded belief, red/blue dots: "
        f"lost/phantom obstacles), {out / 'results.json'}, {out / 'scenario.npz'}"
    )


def run_demo(out: Path, cfg: DemoConfig = DemoConfig()) -> dict:
    """Run the demo into ``out``; prints the tables and returns the results (``frames``: the
    animation's)."""
    seed, memory = cfg.seed, cfg.memory
    sc = _demo_scenario(seed, cfg.robots, cfg.size, cfg.map_file)
    out.mkdir(parents=True, exist_ok=True)
    save_scenarios(out / "scenario.npz", sc)
    h, w = sc.grids.shape[1:]
    gen = sc.meta.get("generator")
    opts = {
        "dataset": gen if gen in ("simple", "complex") else "complex",
        "size": h if h == w else None,
        "grids": sc.grids,
        "memory": memory,
    }
    world = WorldConfig()
    multi, full, paths = {}, {}, None
    for name in SIM_AGENTS:
        agent = make_agent(name, False, **opts)
        if name == "d2m2n":
            res, beliefs, exact = _run_recording_beliefs(sc, agent, world, seed)
            paths = [p for p in res.paths[0]]
            gif = out / "episode.gif"
            frames = animate_episode(
                gif,
                sc.grids[0],
                res.paths[0],
                sc.goals[0],
                world.comm_range,
                beliefs=beliefs,
                exact=exact,
            )
        else:
            res = simulate(sc, agent, world, seed=seed, record_paths=True)
        multi[name] = summarize(sc, res) | {
            "bytes_per_message": agent.message_bytes(),
            "neighbours_per_step": res.neighbours,
        }
    for name in FULL_AGENTS:
        res = rollout_full_observability(sc, make_agent(name, True, **opts))
        full[name] = summarize(sc, res)
    print(f"d2m2n demo: {gen or 'map'} {h}x{w}, {sc.robots} robots, seed {seed}")
    print(
        f"multi-robot, {world.fov}x{world.fov} field of view, communication range "
        f"{world.comm_range}:"
    )
    print(
        f"  {'agent':<12} {'ASA':>7} {'SPL':>7} {'success':>8} {'msg bytes':>10} {'neighbours':>11}"
    )
    for name, r in multi.items():
        print(
            f"  {name:<12} {r['asa']:>7.3f} {r['spl']:>7.3f} {r['success_rate']:>8.3f} "
            f"{r['bytes_per_message']:>10d} {r['neighbours_per_step']:>11.2f}"
        )
    print("full observability, every robot plans on the true map alone:")
    print(f"  {'agent':<12} {'ASA':>7} {'SPL':>7} {'success':>8}")
    for name, r in full.items():
        print(f"  {name:<12} {r['asa']:>7.3f} {r['spl']:>7.3f} {r['success_rate']:>8.3f}")
    png = out / "episode.png"
    plot_episode(
        png,
        sc.grids[0],
        sc.starts[0],
        sc.goals[0],
        paths,
        title=f"D2M2N paths, {h}x{w}, {sc.robots} robots, 7x7 view (seed {seed})"
        + ("" if memory == "default" else f", memory {memory}"),
    )
    results = {
        "seed": seed,
        "memory": memory,
        "multi_robot": multi,
        "full_observability": full,
        "meta": sc.meta,
    }
    atomic_write_json(out / "results.json", results)
    return results | {"frames": frames}


def _run_recording_beliefs(sc: Scenarios, agent, world: WorldConfig, seed: int):
    """Simulate episode 0 with the D2M2N agent, keeping each step's decoded beliefs and the
    exact shared beliefs (an Oracle's belief update run alongside) for the pictures."""
    from d2m2n.agents.oracle import OracleAgent

    w = World(sc, world, seed, record_paths=True)
    agent.reset(w.n, w.r, (w.h, w.w), world)
    shadow = OracleAgent()
    shadow.reset(w.n, w.r, (w.h, w.w), world)
    beliefs, exact = [], []
    while w.running:
        inp = w.observe()
        actions = agent.act(inp)
        shadow.act(inp)
        beliefs.append(agent.last_belief[0].copy())
        exact.append(shadow.belief[0].copy())
        w.step(actions)
    return w.result(), np.stack(beliefs), np.stack(exact)
