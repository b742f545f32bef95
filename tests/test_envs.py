import gymnasium
import numpy as np
from gymnasium.utils.env_checker import check_env
from pettingzoo.test import parallel_api_test

from d2m2n.envs import MultiRobotNavEnv
from d2m2n.maps.generate import generate_scenarios
from d2m2n.world.expert import FIRST_OPTIMAL, expert_labels


def test_pettingzoo_parallel_api():
    parallel_api_test(MultiRobotNavEnv(size=12, robots=3, noise=0.01), num_cycles=300)


def test_gymnasium_single_robot_env():
    env = gymnasium.make("d2m2n/SingleRobotNav-v0", size=12)
    check_env(env.unwrapped)
    obs, info = env.reset(seed=3)
    assert obs["window"].shape == (7, 7) and "neighbours" in info


def test_expert_actions_through_the_env_reach_every_goal():
    sc = generate_scenarios("complex", 12, 5, robots=3, goals=2, seed=8)
    env = MultiRobotNavEnv(scenarios=sc)
    obs, _ = env.reset(seed=0)
    grid = env.world.sc.grids[0]
    total = {a: 0.0 for a in env.possible_agents}
    for _ in range(200):
        if not env.agents:
            break
        acts = {}
        for a in env.agents:
            lab = expert_labels(grid[None], obs[a]["goal"][None])
            acts[a] = int(FIRST_OPTIMAL[lab.optimal[0][tuple(obs[a]["position"])]])
        obs, rew, term, trunc, info = env.step(acts)
        for a, r in rew.items():
            total[a] += r
        assert not any(trunc.values())
    assert not env.agents and env.world.success.all()
    assert all(v > 1.5 for v in total.values())  # two goals reached, small step costs


def test_reset_with_a_seed_is_reproducible():
    env = MultiRobotNavEnv(size=12, robots=2, noise=0.05)
    a, _ = env.reset(seed=11)
    b, _ = env.reset(seed=11)
    for k in a:
        for f in a[k]:
            np.testing.assert_array_equal(a[k][f], b[k][f])
