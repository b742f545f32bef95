import numpy as np
import pytest

from d2m2n.errors import D2M2NError
from d2m2n.evaluation import evaluate
from d2m2n.maps.movingai import crop_scenarios, read_map, read_scen, scen_scenarios
from d2m2n.world.scenarios import validate

MAP = """type octile
height 4
width 6
map
..@...
.T..G.
.S.@@.
......
"""
SCEN = "version 1\n0\tm.map\t6\t4\t0\t0\t5\t3\t6.0\n1\tm.map\t6\t4\t4\t1\t0\t3\t4.0\n"


@pytest.mark.parametrize("eol", ["\n", "\r\n"])
def test_read_map_and_scen_with_any_line_ending(tmp_path, eol):
    (tmp_path / "m.map").write_bytes(MAP.replace("\n", eol).encode())
    (tmp_path / "m.map.scen").write_bytes(SCEN.replace("\n", eol).encode())
    g = read_map(tmp_path / "m.map")
    assert g.shape == (4, 6)
    assert g[0, 2] == 1 and g[1, 1] == 1 and g[2, 3] == 1  # @ and T occupied
    assert g[1, 4] == 0 and g[2, 1] == 0  # G and S passable
    entries = read_scen(tmp_path / "m.map.scen")
    assert entries[0].start == (0, 0) and entries[0].goal == (3, 5)  # x = column, y = row
    assert entries[1].start == (1, 4) and entries[1].goal == (3, 0)
    sc = scen_scenarios(g, entries)
    validate(sc)
    res = evaluate(sc, "expert", full_observability=True)
    assert res["asa"] == 1.0 and res["spl"] == 1.0


@pytest.mark.parametrize(
    "text, message",
    [
        ("type octile\nheight 2\nwidth 2\n..\n..\n", "no 'map'"),
        ("type octile\nheight x\nwidth 2\nmap\n..\n..\n", "integer"),
        ("type octile\nheight 3\nwidth 2\nmap\n..\n..\n", "rows"),
        ("type octile\nheight 99999\nwidth 2\nmap\n", "outside"),
    ],
)
def test_bad_maps(tmp_path, text, message):
    p = tmp_path / "bad.map"
    p.write_text(text)
    with pytest.raises(D2M2NError, match=message):
        read_map(p)
    p.write_bytes("héllo".encode())
    with pytest.raises(D2M2NError, match="ASCII"):
        read_map(p)


def test_crops_of_a_large_map():
    rng = np.random.default_rng(0)
    big = (rng.random((80, 90)) < 0.25).astype(np.uint8)
    sc = crop_scenarios(big, 16, 40, seed=1, robots=2)
    assert sc.grids.shape == (40, 16, 16)
    validate(sc)
    res = evaluate(sc, "expert", full_observability=True)
    assert res["asa"] == 1.0 and res["spl"] == 1.0 and res["episodes"] == 40
    again = crop_scenarios(big, 16, 40, seed=1, robots=2)
    np.testing.assert_array_equal(sc.grids, again.grids)
    with pytest.raises(D2M2NError, match="does not fit"):
        crop_scenarios(big, 100, 5)


def _scen(rows):
    return "version 1\n" + "".join(
        f"0\tm.map\t6\t4\t{sx}\t{sy}\t{gx}\t{gy}\t1.0\n" for sx, sy, gx, gy in rows
    )


def test_mapf_convention_first_k_tasks_length_zero_skipped(tmp_path):
    """One k-robot episode per .scen from its first k tasks; a task with start = goal is
    skipped (and counted), later tasks are never read."""
    from d2m2n.maps.generate import load_any_scenarios

    (tmp_path / "m.map").write_text(MAP)
    a = tmp_path / "a.scen"
    a.write_text(_scen([(0, 0, 5, 3), (4, 1, 4, 1), (4, 1, 0, 3), (5, 0, 1, 0), (0, 1, 5, 1)]))
    b = tmp_path / "b.scen"
    b.write_text(_scen([(5, 3, 0, 0), (0, 3, 4, 1), (2, 3, 2, 3), (3, 3, 3, 3)]))
    sc = load_any_scenarios(tmp_path / "m.map", scen=[a, b], robots=2)
    assert sc.episodes == 2 and sc.robots == 2
    assert sc.starts[0].tolist() == [[0, 0], [1, 4]] and sc.goals[0, :, 0].tolist() == [
        [3, 5],
        [3, 0],
    ]
    assert sc.starts[1].tolist() == [[3, 5], [3, 0]]
    assert sc.meta["skipped_zero_length"] == [1, 0] and sc.meta["scen"] == ["a.scen", "b.scen"]
    with pytest.raises(D2M2NError, match="fewer than --robots 3"):
        load_any_scenarios(tmp_path / "m.map", scen=[b], robots=3)  # two of four are length 0
    assert load_any_scenarios(tmp_path / "m.map", scen=[a], robots=4).robots == 4
    one = load_any_scenarios(tmp_path / "m.map", scen=a)  # without --robots: a task an episode
    assert one.episodes == 4 and one.robots == 1 and one.meta["skipped_zero_length"] == 1


def test_mapf_tasks_on_walls_or_shared_starts_are_refused(tmp_path):
    from d2m2n.maps.generate import load_any_scenarios

    (tmp_path / "m.map").write_text(MAP)
    bad = tmp_path / "bad.scen"
    bad.write_text(_scen([(0, 0, 5, 3), (2, 0, 0, 3)]))  # (x=2, y=0) is a wall
    with pytest.raises(D2M2NError, match="task 2: start"):
        load_any_scenarios(tmp_path / "m.map", scen=[bad], robots=2)
    with pytest.raises(D2M2NError, match="is for m.map, not other.map"):
        (tmp_path / "other.map").write_text(MAP)
        load_any_scenarios(tmp_path / "other.map", scen=[bad], robots=1)
    same = tmp_path / "same.scen"
    same.write_text(_scen([(0, 0, 5, 3), (0, 0, 0, 3)]))
    with pytest.raises(D2M2NError, match="share their starts"):
        load_any_scenarios(tmp_path / "m.map", scen=[same], robots=2)


def test_shipped_benchmark_files_make_a_32_robot_episode():
    from pathlib import Path

    from d2m2n.maps.generate import load_any_scenarios

    data = Path(__file__).resolve().parents[1] / "data" / "movingai"
    sc = load_any_scenarios(
        data / "random-32-32-20.map", scen=[data / "random-32-32-20-random-1.scen"], robots=32
    )
    assert sc.grids.shape == (1, 32, 32) and sc.robots == 32
    res = evaluate(sc, "expert", full_observability=False)
    assert res["success_rate"] == 1.0
    assert read_map(data / "room-64-64-8.map").shape == (64, 64)
