"""POGEMA's BatchAStarAgent on d2m2n's POGEMA scenario files: run by scripts/pogema-astar.sh
inside POGEMA's own environment, so it imports numpy and pogema only, never d2m2n.

    python scripts/pogema_astar.py SCEN.npz HORIZON RADIUS OUT.json

Every episode is built in POGEMA with its own map, starts and targets (soft collisions, agents
that stay on their targets, the horizon as POGEMA's episode length, observation radius RADIUS:
5 is an 11x11 view); each agent plans A* on what it has seen, as POGEMA's authors wrote it.
Writes POGEMA's CSR, ISR, SoC and makespan, each episode's and their means.
"""

import json
import os
import sys

import numpy as np
from pogema.a_star_policy import BatchAStarAgent
from pogema_referee import KEYS, environment  # beside this file: the same episodes


def episode(grid, starts, goals, horizon, radius):
    """One episode of BatchAStarAgent; POGEMA's metrics at its end."""
    env = environment(grid, starts, goals, horizon, "POMAPF", radius)
    obs, _ = env.reset()
    agent = BatchAStarAgent()
    while True:
        obs, _, terminated, truncated, infos = env.step(agent.act(obs))
        if all(terminated) or all(truncated):
            return infos[0]["metrics"]


def main(scen_file, horizon, radius, out):
    with np.load(scen_file) as z:
        grids, starts, goals = z["grids"], z["starts"], z["goals"][:, :, 0]
        shapes = json.loads(str(z["meta"]))["shapes"]
    each = {key: [] for key in KEYS.values()}
    for e, (h, w) in enumerate(shapes):
        m = episode(grids[e, :h, :w], starts[e], goals[e], horizon, radius)
        for k, key in KEYS.items():
            each[key].append(float(m[k]))
    result = {key: float(np.mean(v)) for key, v in each.items()}
    result |= {"episodes": len(shapes), "radius": radius, "horizon": horizon, "per_episode": each}
    tmp = f"{out}.tmp"
    with open(tmp, "w") as f:
        json.dump(result, f)
    os.replace(tmp, out)
    print(
        f"BatchAStarAgent {len(shapes)} episodes: "
        + "  ".join(f"{k} {result[k]:.4f}" for k in KEYS.values())
    )
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1], int(sys.argv[2]), int(sys.argv[3]), sys.argv[4]))
