import numpy as np
import torch

from d2m2n.maps.generators import make_grids
from d2m2n.world.expert import expert_labels
from d2m2n.world.symmetry import ACTION_PERM, d4, d4_bitmask


def test_action_permutations_are_permutations():
    for t in range(8):
        assert sorted(ACTION_PERM[t]) == list(range(8))
    assert ACTION_PERM[0].tolist() == list(range(8))


def test_transformed_labels_equal_labels_of_transformed_maps():
    g = make_grids("simple", 6, 12, np.random.default_rng(0))
    goals = np.array([np.argwhere(x == 0)[7] for x in g])
    lab = expert_labels(g, goals)
    goal_map = np.zeros_like(g)
    goal_map[np.arange(6), goals[:, 0], goals[:, 1]] = 1
    for t in range(8):
        tg = d4(torch.from_numpy(g), t).numpy()
        tgoal = np.array([np.argwhere(x)[0] for x in d4(torch.from_numpy(goal_map), t).numpy()])
        ref = expert_labels(tg, tgoal)
        np.testing.assert_array_equal(
            d4_bitmask(torch.from_numpy(lab.optimal), t).numpy(), ref.optimal
        )
        np.testing.assert_array_equal(d4(torch.from_numpy(lab.dist), t).numpy(), ref.dist)
