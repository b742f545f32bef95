import numpy as np

from d2m2n.world.grid import ACTION_NAMES, ACTIONS, allowed_moves, is_free, move_allowed, moves_at


def test_action_order_matches_the_authors():
    assert ACTION_NAMES == ("N", "S", "E", "W", "NE", "NW", "SE", "SW")
    assert ACTIONS.tolist() == [
        [-1, 0],
        [1, 0],
        [0, 1],
        [0, -1],
        [-1, 1],
        [-1, -1],
        [1, 1],
        [1, -1],
    ]


def test_outside_the_map_is_occupied():
    g = np.zeros((3, 4), np.uint8)
    assert is_free(g, 0, 0) and not is_free(g, -1, 0) and not is_free(g, 0, 4)
    assert not move_allowed(g, 0, 0, 0)  # N off the map
    assert move_allowed(g, 0, 0, 1)


def test_corner_cutting_rule():
    # free diagonal target between two occupied orthogonal neighbours
    g = np.array([[0, 1], [1, 0]], np.uint8)
    assert move_allowed(g, 0, 0, 6, corner_cutting=True)  # SE
    assert not move_allowed(g, 0, 0, 6, corner_cutting=False)
    # one occupied orthogonal neighbour is enough to forbid it without corner cutting
    g = np.array([[0, 1], [0, 0]], np.uint8)
    assert not move_allowed(g, 0, 0, 6, corner_cutting=False)
    assert move_allowed(g, 0, 0, 1, corner_cutting=False)


def test_allowed_moves_matches_plain_rule():
    rng = np.random.default_rng(0)
    grids = (rng.random((5, 6, 7)) < 0.35).astype(np.uint8)
    for cc in (True, False):
        m = allowed_moves(grids, cc)
        for b in range(5):
            for r in range(6):
                for c in range(7):
                    for a in range(8):
                        assert m[b, r, c, a] == move_allowed(grids[b], r, c, a, cc)


def test_moves_at_reads_the_whole_map_masks_at_each_position():
    rng = np.random.default_rng(1)
    grids = (rng.random((40, 6, 9)) < 0.35).astype(np.uint8)
    pos = np.stack([rng.integers(0, 6, 40), rng.integers(0, 9, 40)], 1)
    pos[:4] = [[0, 0], [5, 8], [0, 8], [5, 0]]  # the corners: outside is occupied
    for cc in (True, False):
        want = allowed_moves(grids, cc)[np.arange(40), pos[:, 0], pos[:, 1]]
        np.testing.assert_array_equal(moves_at(grids, pos, cc), want)


def test_share_beliefs_is_the_or_of_seen_and_heard():
    """The bit-packed belief exchange against its definition, robot by robot, at odd sizes."""
    from d2m2n.world.grid import share_beliefs

    rng = np.random.default_rng(0)
    for b, r, h, w in ((2, 4, 16, 16), (3, 5, 13, 29), (1, 1, 7, 9)):
        prev = rng.random((b, r, h, w)) < 0.3
        obs = (rng.random((b, r, h, w)) < 0.1).astype(np.uint8)
        nb = rng.random((b, r, r)) < 0.4
        want = prev | obs.astype(bool)
        for e in range(b):
            for i in range(r):
                for j in range(r):
                    if nb[e, i, j]:
                        want[e, i] |= prev[e, j]
        assert np.array_equal(share_beliefs(prev, obs, nb), want)
