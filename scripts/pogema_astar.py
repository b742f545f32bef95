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
from pogema import GridConfig, pogema_v0
from pogema.a_star_policy import BatchAStarAgent

KEYS = {"CSR": "csr", "ISR": "isr", "SoC": "sum_of_costs", "makespan": "makespan"}


def episode(grid, starts, goals, horizon, radius):
    """One episode of BatchAStarAgent; POGEMA's metrics at its end."""
    rows = ["".join("#" if c else "." for c in row) for row in grid]
    config = GridConfig(
        map="\n".join(rows), agents_xy=starts.tolist(), targets_xy=goals.tolist(), num_agents=len(starts),
        max_episode_steps=horizon, collision_system="soft", on_target="nothing",
        observation_type="POMAPF", obs_radius=radius, seed=0,
    )  # fmt: skip
    env = pogema_v0(grid_config=config)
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
