"""The memory module alone: fold a stream of views into one embedding and decode it.

One robot walks a held-out floorplan; at every step its 7x7 view is encoded and aggregated into
its memory, ``m_t = A(m_{t-1}, E(o_t))``, and the decoded belief is compared with the exact OR
of everything the robot has seen: the shipped 16x16 default memory (32 float32 values, 128
bytes; its learned aggregator drifts over long streams) beside the max-aggregator one (no
drift by construction).

    python examples/memory_stream.py [--steps N]
"""

import argparse

import numpy as np
import torch

from d2m2n.checkpoints import load_memory
from d2m2n.maps.generators import make_grids
from d2m2n.maps.views import observations, walks
from d2m2n.metrics import cell_accuracy, obstacle_iou


@torch.no_grad()
def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=60, help="steps of the walk")
    args = ap.parse_args()

    rng = np.random.default_rng(2024)
    grid = make_grids("complex", 1, 16, rng)  # (1, 16, 16), 1 = wall
    path = walks(grid, args.steps, rng)  # (1, steps + 1, 2) positions of a goal-directed walk
    obs, seen = observations(grid, path, fov=7)  # each view, and the OR of the views so far
    for name in ("default", "max"):
        model, _, _ = load_memory(name, 16)
        memory = model.initial(1)  # m_0 = E(empty map)
        print(f"memory {name}: {memory.shape[1]} values, {4 * memory.shape[1]} bytes a message")
        for t in range(args.steps + 1):
            view = torch.from_numpy(obs[:, t].astype(np.float32))
            memory = model.agg_obs(memory, model.encode(view))
            if t in (0, 5, 20, args.steps):
                belief = (model.decode(memory) > 0).numpy()  # decoded walls
                truth = seen[:, t]
                print(
                    f"  step {t:3d}: {truth.mean():.0%} of the map seen as walls; decoded "
                    f"accuracy {cell_accuracy(belief, truth):.3f}, "
                    f"wall IoU {obstacle_iou(belief, truth):.3f}"
                )


if __name__ == "__main__":
    main()
