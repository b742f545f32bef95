import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from d2m2n.errors import D2M2NError
from d2m2n.maps.generators import make_grids
from d2m2n.world.expert import (
    FIRST_OPTIMAL,
    expert_labels,
    expert_labels_reference,
    expert_labels_scipy,
    optimal_set,
    reachable,
)
from d2m2n.world.grid import ACTIONS, DIAGONAL, NO_DIAGONALS, allowed_moves


def _agree(grids, goals, cc):
    fast = expert_labels(grids, goals, cc)
    for i in range(len(grids)):
        ref = expert_labels_reference(grids[i], goals[i], cc)
        sci = expert_labels_scipy(grids[i], goals[i], cc)
        np.testing.assert_array_equal(fast.dist[i], ref.dist)
        np.testing.assert_array_equal(fast.optimal[i], ref.optimal)
        np.testing.assert_array_equal(sci.dist, ref.dist)
        np.testing.assert_array_equal(sci.optimal, ref.optimal)
    return fast


@st.composite
def maps_and_goals(draw):
    h = draw(st.integers(1, 14))
    w = draw(st.integers(1, 70))  # past 64 columns: rows span two words
    n = draw(st.integers(1, 4))
    seed = draw(st.integers(0, 2**32 - 1))
    density = draw(st.floats(0.0, 0.6))
    rng = np.random.default_rng(seed)
    grids = (rng.random((n, h, w)) < density).astype(np.uint8)
    goals = np.stack([rng.integers(0, h, n), rng.integers(0, w, n)], 1)
    grids[np.arange(n), goals[:, 0], goals[:, 1]] = 0
    return grids, goals, draw(st.sampled_from([True, False, NO_DIAGONALS]))


@pytest.mark.slow
@settings(max_examples=60, deadline=None)
@given(maps_and_goals())
def test_fast_agrees_with_reference_and_scipy(case):
    grids, goals, cc = case
    _agree(grids, goals, cc)


@settings(max_examples=60, deadline=None)
@given(maps_and_goals(), st.integers(0, 2**32 - 1))
def test_reachable_agrees_with_the_reference_distances(case, seed):
    grids, goals, cc = case
    rng = np.random.default_rng(seed)
    n, h, w = grids.shape
    starts = np.stack([rng.integers(0, h, n), rng.integers(0, w, n)], 1)  # obstacles too
    want = [
        expert_labels_reference(grids[i], goals[i], cc).dist[tuple(starts[i])] >= 0
        for i in range(n)
    ]
    np.testing.assert_array_equal(reachable(grids, goals, starts, cc), want)


@pytest.mark.parametrize("cc", [True, False, NO_DIAGONALS])
def test_floorplans_and_tetrominoes(cc):
    rng = np.random.default_rng(1)
    for ds in ("simple", "complex"):
        g = make_grids(ds, 6, 24, rng)
        free = np.argwhere(g[0] == 0)
        goals = np.array([np.argwhere(x == 0)[rng.integers(len(np.argwhere(x == 0)))] for x in g])
        assert len(free)
        _agree(g, goals, cc)


def test_corridor_one_by_n():
    g = np.zeros((1, 1, 9), np.uint8)
    lab = _agree(g, np.array([[0, 0]]), True)
    assert lab.dist[0, 0].tolist() == list(range(9))
    assert (optimal_set(lab.optimal[0, 0, 1:]) == np.eye(8, dtype=bool)[3]).all()  # all W
    col = np.zeros((1, 7, 1), np.uint8)
    lab = _agree(col, np.array([[6, 0]]), False)
    assert lab.dist[0, :, 0].tolist() == list(range(6, -1, -1))


def test_goal_in_corner_and_diagonal_ties():
    g = np.zeros((1, 5, 5), np.uint8)
    lab = _agree(g, np.array([[4, 4]]), True)
    assert lab.dist[0, 0, 0] == 4  # Chebyshev distance on an open map
    # from (3, 2) both SE and E reach distance 1 cells: the full set is kept
    assert set(np.flatnonzero(optimal_set(lab.optimal[0, 3, 2]))) == {2, 6}
    assert lab.optimal[0, 4, 4] == 0 and lab.dist[0, 4, 4] == 0


def test_unreachable_regions_and_obstacles():
    g = np.array([[[0, 0, 1, 0], [0, 0, 1, 0], [1, 1, 1, 0]]], np.uint8)
    lab = _agree(g, np.array([[0, 0]]), True)
    assert (lab.dist[0, :, 3] == -1).all()  # walled-off column
    assert (lab.dist[0][g[0] == 1] == -1).all()
    assert (lab.optimal[0][lab.dist[0] < 0] == 0).all()


def test_corner_cutting_changes_distances():
    g = np.array([[[0, 1], [1, 0]]], np.uint8)
    on = _agree(g, np.array([[1, 1]]), True)
    off = _agree(g, np.array([[1, 1]]), False)
    assert on.dist[0, 0, 0] == 1 and off.dist[0, 0, 0] == -1


def test_four_moves_give_manhattan_distances_and_no_diagonal_is_ever_optimal():
    g = np.zeros((1, 6, 7), np.uint8)
    lab = _agree(g, np.array([[5, 6]]), NO_DIAGONALS)
    rows, cols = np.mgrid[:6, :7]
    assert (lab.dist[0] == (5 - rows) + (6 - cols)).all()
    bits = np.uint8(sum(1 << int(a) for a in np.flatnonzero(DIAGONAL)))
    assert not (lab.optimal & bits).any()
    assert not allowed_moves(g, NO_DIAGONALS)[..., DIAGONAL].any()
    corner = np.array([[[0, 1], [1, 0]]], np.uint8)  # joined by a diagonal only
    assert _agree(corner, np.array([[1, 1]]), NO_DIAGONALS).dist[0, 0, 0] == -1


def test_optimal_actions_decrease_distance():
    rng = np.random.default_rng(3)
    g = make_grids("complex", 20, 16, rng)
    goals = np.array([np.argwhere(x == 0)[0] for x in g])
    lab = expert_labels(g, goals)
    b, r, c = np.nonzero(lab.dist > 0)
    a = FIRST_OPTIMAL[lab.optimal[b, r, c]]
    assert (a >= 0).all()  # every reachable non-goal cell has an optimal action
    nr, nc = r + ACTIONS[a, 0], c + ACTIONS[a, 1]
    assert (lab.dist[b, nr, nc] == lab.dist[b, r, c] - 1).all()


def test_bad_goal_is_a_clear_error():
    g = np.ones((1, 3, 3), np.uint8)
    with pytest.raises(D2M2NError, match="obstacle"):
        expert_labels(g, np.array([[1, 1]]))
    with pytest.raises(D2M2NError, match="outside"):
        expert_labels(np.zeros((1, 3, 3)), np.array([[3, 0]]))
