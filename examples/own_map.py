"""Your own map with the shipped D2M2N: draw a floorplan, give four robots tasks on it, run
D2M2N (learned memory + VIN, decentralized) beside the Oracle, and read the metrics.

    python examples/own_map.py [--episodes N]
"""

import argparse

import numpy as np

import d2m2n
from d2m2n.maps.movingai import crop_scenarios

# 16 x 16, '#' a wall, '.' free: two rooms and a corridor with doors
PLAN = """
################
#......#.......#
#......#.......#
#..............#
#......#.......#
####.#####.#####
#..............#
#..............#
####.#####.#####
#......#.......#
#......#.......#
#..............#
#......#.......#
#......#.......#
#......#.......#
################
"""


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--episodes", type=int, default=20, help="episodes of random tasks")
    args = ap.parse_args()

    grid = np.array([[c == "#" for c in row] for row in PLAN.split()], np.uint8)
    # the whole map as one window: random starts and goals, four robots each
    sc = crop_scenarios(grid, 16, args.episodes, seed=1, robots=4, source="own-map")
    for agent in ("d2m2n", "oracle"):
        res = d2m2n.evaluate(sc, agent, dataset="complex", collisions="block")
        print(
            f"{agent:7s} SPL {res['spl']:.3f}  success {res['success_rate']:.3f}  "
            f"CSR {res['csr']:.3f}  message {res['message_bytes']} bytes"
        )


if __name__ == "__main__":
    main()
