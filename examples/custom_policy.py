"""Your own policy in the PettingZoo environment, against D2M2N on the same episodes.

The policy below is the classical one a robot builder writes first: each robot ORs the walls
of its 7x7 view into a map of its own and follows a shortest path on it, unknown cells taken
as free. It sees what D2M2N sees, but sends no messages, so each robot learns the map alone.

    python examples/custom_policy.py [--episodes N]
"""

import argparse

import numpy as np

import d2m2n
from d2m2n.envs import MultiRobotNavEnv
from d2m2n.metrics import spl
from d2m2n.world.grid import ACTIONS
from d2m2n.world.scenarios import Scenarios, leg_lengths


class OwnMapPolicy:
    """BFS on the walls a robot has seen so far (unknown = free), one map per robot."""

    def __init__(self, size: int) -> None:
        self.size, self.walls = size, {}

    def act(self, name: str, obs: dict) -> int:
        walls = self.walls.setdefault(name, np.zeros((self.size, self.size), np.uint8))
        z = obs["window"].shape[0] // 2
        (r, c), (gr, gc) = obs["position"], obs["goal"]
        padded = np.pad(walls, z)  # the window around (r, c), in padded coordinates
        padded[r : r + 2 * z + 1, c : c + 2 * z + 1] |= obs["window"]
        walls[:] = padded[z:-z, z:-z]
        walls[gr, gc] = 0
        best = d2m2n.expert_labels(walls[None], np.array([[gr, gc]])).optimal[0, r, c]
        return int(np.flatnonzero([(best >> a) & 1 for a in range(len(ACTIONS))])[0])


def run_own_map(sc: Scenarios, seed: int = 0) -> tuple[float, float]:
    """Success rate and SPL of the policy over every episode of ``sc`` (one goal a robot)."""
    shortest = leg_lengths(sc)[..., 0]  # (episodes, robots) BFS lengths on the true map
    success, steps = np.zeros(shortest.shape, bool), np.zeros(shortest.shape, int)
    for e in range(sc.episodes):
        one = Scenarios(sc.grids[e : e + 1], sc.starts[e : e + 1], sc.goals[e : e + 1], sc.meta)
        env = MultiRobotNavEnv(scenarios=one, fov=7, comm_range=8)
        obs, _ = env.reset(seed=seed + e)
        policy = OwnMapPolicy(env.size)
        while env.agents:
            actions = {a: policy.act(a, obs[a]) for a in env.agents}
            obs, reward, _, _, _ = env.step(actions)
            for a, r in reward.items():
                i = env.possible_agents.index(a)
                steps[e, i] += 1
                success[e, i] |= r > 0.5  # +1 on reaching its goal
    return float(success.mean()), spl(success, shortest, steps)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--episodes", type=int, default=50, help="held-out episodes of 4 robots")
    args = ap.parse_args()
    sc = d2m2n.generate_scenarios("complex", 16, args.episodes, robots=4, seed=12_345)
    own_success, own_spl = run_own_map(sc)
    print(f"own map success {own_success:.3f}  SPL {own_spl:.3f}")
    res = d2m2n.evaluate(sc, "d2m2n")
    print(f"d2m2n   success {res['success_rate']:.3f}  SPL {res['spl']:.3f}")


if __name__ == "__main__":
    main()
