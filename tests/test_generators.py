import numpy as np
import pytest
import scipy.ndimage

from d2m2n.errors import D2M2NError
from d2m2n.maps.generate import generate_scenarios, scenario_stats
from d2m2n.maps.generators import PIECES, make_grids, sample_tasks
from d2m2n.world.expert import expert_labels
from d2m2n.world.scenarios import leg_lengths


def test_tetromino_pieces():
    assert PIECES.shape == (7, 4, 4, 2)
    for shape in PIECES:
        for rot in shape:
            assert len({tuple(p) for p in rot}) == 4  # four distinct cells
            assert rot.min() == 0


@pytest.mark.parametrize("size", [12, 16, 20, 24])
def test_simple_occupancy(size):
    g = make_grids("simple", 200, size, np.random.default_rng(size))
    occ = g.mean((1, 2))
    assert 0.19 <= occ.min() and occ.max() <= 0.25
    # pieces never overlap: occupied count is a multiple of 4
    assert (g.sum((1, 2)) % 4 == 0).all()


@pytest.mark.parametrize("size", [12, 16, 20, 24])
def test_complex_floorplans(size):
    g = make_grids("complex", 200, size, np.random.default_rng(size))
    assert g[:, 0].all() and g[:, -1].all() and g[:, :, 0].all() and g[:, :, -1].all()
    occ = g[:, 1:-1, 1:-1].mean()
    assert 0.30 <= occ <= 0.40, occ
    for m in g[:50]:  # every room reachable: free space is one 4-connected component
        assert scipy.ndimage.label(m == 0)[1] == 1


def test_generation_is_seeded_and_deterministic():
    for ds in ("simple", "complex"):
        a = make_grids(ds, 30, 16, np.random.default_rng(5))
        b = make_grids(ds, 30, 16, np.random.default_rng(5))
        c = make_grids(ds, 30, 16, np.random.default_rng(6))
        np.testing.assert_array_equal(a, b)
        assert not np.array_equal(a, c)


@pytest.mark.parametrize("dataset", ["simple", "complex"])
def test_every_leg_obeys_the_rule(dataset):
    sc = generate_scenarios(dataset, 16, 60, robots=4, goals=3, seed=2)
    length = leg_lengths(sc)
    manh = np.abs(sc.leg_starts() - sc.goals).sum(-1)
    assert (length > 0).all()
    if dataset == "simple":
        assert (length < 1.5 * manh).all()
    else:
        assert (length >= 2 * manh).all()
    for e in range(sc.episodes):  # distinct starts, distinct goals of each index
        assert len({tuple(p) for p in sc.starts[e]}) == sc.robots
        for k in range(sc.goals_per_robot):
            assert len({tuple(p) for p in sc.goals[e, :, k]}) == sc.robots
    assert scenario_stats(sc)["rules_checked"][dataset]


def test_sample_tasks_reports_impossible_maps():
    g = np.ones((2, 6, 6), np.uint8)
    g[0, 1:5, 1:5] = 0  # open room: a COMPLEX pair needs a detour, impossible here
    g[1, 2, 2] = g[1, 2, 3] = 0
    _, _, ok = sample_tasks(g, 1, 1, "complex", np.random.default_rng(0), attempts=3)
    assert not ok.any()
    s, gl, ok = sample_tasks(g, 1, 1, "any", np.random.default_rng(0), attempts=3)
    assert ok.all()
    d = expert_labels(g, gl[:, 0, 0]).dist
    assert (d[np.arange(2), s[:, 0, 0], s[:, 0, 1]] > 0).all()


def test_authors_floorplans_are_trees_of_rooms_at_their_measured_occupancy():
    from d2m2n.maps.generators import complex_grids

    for size, occupancy in ((16, 0.475), (24, 0.45)):
        grids = complex_grids(200, size, np.random.default_rng(size), style="authors")
        assert abs(grids.mean() - occupancy) < 0.01, grids.mean()
        for g in grids:
            assert g[0].all() and g[-1].all() and g[:, 0].all() and g[:, -1].all()
            free = g == 0
            assert scipy.ndimage.label(free)[1] == 1  # every free cell reachable
            p = np.pad(g, 1, constant_values=1)
            walled_lr = (p[1:-1, :-2] == 1) & (p[1:-1, 2:] == 1)
            walled_ud = (p[:-2, 1:-1] == 1) & (p[2:, 1:-1] == 1)
            doors = free & (walled_lr | walled_ud)  # rooms are at least 2 cells wide
            rooms = scipy.ndimage.label(free & ~doors)[1]
            assert doors.sum() == rooms - 1  # one door per edge of a spanning tree


def test_a_style_is_recorded_and_only_for_floorplans():
    sc = generate_scenarios("complex", 16, 5, seed=1, style="authors")
    assert sc.meta["style"] == "authors"
    assert "style" not in generate_scenarios("complex", 16, 5, seed=1).meta
    with pytest.raises(D2M2NError, match="style"):
        generate_scenarios("simple", 16, 5, seed=1, style="authors")
