"""Replay d2m2n paths in POGEMA 1.4.0 and check that POGEMA agrees: run by
scripts/pogema-referee.sh inside its own environment (POGEMA's pins clash with d2m2n's), so it
imports numpy and pogema only, never d2m2n.

    python scripts/pogema_referee.py PATHS.npz SCEN.npz HORIZON

Every episode of the scenario file (made by `d2m2n generate pogema`) is built in POGEMA with its
own map, starts and targets (soft collisions, agents that stay on their targets, the horizon as
POGEMA's episode length); our moves are POGEMA's actions; after every step POGEMA's positions
must equal ours, and at the end POGEMA's CSR, ISR, SoC and makespan must equal the per-episode
values d2m2n wrote into the paths file. Prints POGEMA's means; exit 1 on any mismatch.
"""

import json
import sys

import numpy as np
from pogema import GridConfig, pogema_v0

ACTION = {(0, 0): 0, (-1, 0): 1, (1, 0): 2, (0, -1): 3, (0, 1): 4}  # POGEMA's MOVES order
KEYS = {"CSR": "csr", "ISR": "isr", "SoC": "sum_of_costs", "makespan": "makespan"}


def environment(grid, starts, goals, horizon, observation="MAPF", radius=5):
    """POGEMA's environment of one episode: its map (1: a wall), starts and targets, soft
    collisions, agents that stay on their targets, the horizon as its episode length."""
    rows = ["".join("#" if c else "." for c in row) for row in grid]
    config = GridConfig(
        map="\n".join(rows), agents_xy=starts.tolist(), targets_xy=goals.tolist(), num_agents=len(starts),
        max_episode_steps=horizon, collision_system="soft", on_target="nothing",
        observation_type=observation, obs_radius=radius, seed=0,
    )  # fmt: skip
    return pogema_v0(grid_config=config)


def episode(grid, starts, goals, pos, horizon):
    """Replay one episode; returns (POGEMA's metrics, the first mismatch or None)."""
    env = environment(grid, starts, goals, horizon)
    env.reset()
    for t in range(pos.shape[1] - 1):
        step = pos[:, t + 1] - pos[:, t]
        try:
            actions = [ACTION[(int(dr), int(dc))] for dr, dc in step]
        except KeyError:
            return None, f"step {t + 1}: a move POGEMA has not (diagonal or a jump)"
        _, _, terminated, truncated, infos = env.step(actions)
        theirs = np.array(env.grid.get_agents_xy(ignore_borders=True))
        if (theirs != pos[:, t + 1]).any():
            i = int(np.flatnonzero((theirs != pos[:, t + 1]).any(1))[0])
            return (
                None,
                f"step {t + 1}: robot {i} at {tuple(theirs[i])} in POGEMA, {tuple(pos[i, t + 1])} here",
            )
        if all(terminated) or all(truncated):
            return infos[0]["metrics"], None
    return None, f"POGEMA's episode did not end within our {pos.shape[1] - 1} steps"


def main(paths_file, scen_file, horizon):
    with np.load(paths_file) as z:
        positions, meta = z["positions"], json.loads(str(z["meta"]))
    with np.load(scen_file) as z:
        grids, starts, goals = z["grids"], z["starts"], z["goals"][:, :, 0]
        shapes = json.loads(str(z["meta"]))["shapes"]
    ours = meta.get("per_episode")
    if ours is None:
        sys.exit("the paths file has no per-episode metrics: run d2m2n evaluate with --horizon")
    got, bad = {k: [] for k in KEYS}, 0
    for e, (h, w) in enumerate(shapes):
        m, why = episode(grids[e, :h, :w], starts[e], goals[e], positions[e], horizon)
        if why is not None:
            print(f"episode {e}: {why}")
            bad += 1
            continue
        for k, key in KEYS.items():
            got[k].append(m[k])
            if not np.isclose(m[k], ours[key][e]):
                print(f"episode {e}: POGEMA's {k} {m[k]}, ours {ours[key][e]}")
                bad += 1
    means = "  ".join(f"{k} {np.mean(v):.4f}" for k, v in got.items() if v)
    print(f"POGEMA {len(shapes)} episodes: {means}; mismatches {bad}")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1], sys.argv[2], int(sys.argv[3])))
