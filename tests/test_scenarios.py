import json
import zipfile

import numpy as np
import pytest

from d2m2n.errors import D2M2NError
from d2m2n.maps.generate import generate_scenarios
from d2m2n.world.scenarios import Scenarios, load_scenarios, save_scenarios


@pytest.fixture()
def sc():
    return generate_scenarios("complex", 12, 8, robots=2, goals=2, seed=3)


def test_round_trip_and_meta(tmp_path, sc):
    p = tmp_path / "f.npz"
    save_scenarios(p, sc)
    back = load_scenarios(p)
    for k in ("grids", "starts", "goals"):
        np.testing.assert_array_equal(getattr(back, k), getattr(sc, k))
    assert back.grids.dtype == np.uint8
    assert back.meta["generator"] == "complex" and back.meta["seed"] == 3
    with np.load(p) as z:
        assert set(z.files) == {"grids", "starts", "goals", "meta"}
        assert json.loads(str(z["meta"]))["size"] == 12


def test_same_seed_same_bytes(tmp_path):
    for ds in ("simple", "complex"):
        a, b = tmp_path / f"{ds}a.npz", tmp_path / f"{ds}b.npz"
        save_scenarios(a, generate_scenarios(ds, 16, 50, seed=7))
        save_scenarios(b, generate_scenarios(ds, 16, 50, seed=7))
        with np.load(a) as za, np.load(b) as zb:
            for k in za.files:
                np.testing.assert_array_equal(za[k], zb[k])


def test_no_temporary_files_left(tmp_path, sc):
    save_scenarios(tmp_path / "f.npz", sc)
    assert [p.name for p in tmp_path.iterdir()] == ["f.npz"]


def _write(path, **arrays):
    np.savez(path, **arrays)
    return path


def _base(sc):
    return {"grids": sc.grids, "starts": sc.starts, "goals": sc.goals}


@pytest.mark.parametrize(
    "mutate, message",
    [
        (lambda a: a.pop("starts"), "missing key"),
        (lambda a: a.update(grids=a["grids"][0]), "shape"),
        (lambda a: a.update(grids=a["grids"].astype(np.float32)), "integers"),
        (lambda a: a.update(grids=a["grids"] * 3), "only 0"),
        (lambda a: a.update(starts=a["starts"][:, :, :1]), "shape"),
        (lambda a: a.update(goals=a["goals"][:-1]), "shape"),
        (lambda a: a.update(starts=a["starts"] + 100), "outside"),
        (lambda a: a.update(starts=a["starts"] * 0), "obstacle"),  # (0, 0) is a border wall
        (lambda a: a.update(meta=np.array("{not json")), "JSON"),
    ],
)
def test_bad_files_are_refused(tmp_path, sc, mutate, message):
    arrays = _base(sc)
    mutate(arrays)
    with pytest.raises(D2M2NError, match=message):
        load_scenarios(_write(tmp_path / "bad.npz", **arrays))


def test_unreachable_goal_is_refused(tmp_path):
    g = np.zeros((1, 5, 5), np.uint8)
    g[0, :, 2] = 1
    with pytest.raises(D2M2NError, match="unreachable"):
        load_scenarios(
            _write(
                tmp_path / "u.npz",
                grids=g,
                starts=np.array([[[0, 0]]]),
                goals=np.array([[[[0, 4]]]]),
            )
        )


def test_missing_and_non_npz_files(tmp_path):
    with pytest.raises(D2M2NError, match="no such file"):
        load_scenarios(tmp_path / "nope.npz")
    p = tmp_path / "text.npz"
    p.write_text("hello")
    with pytest.raises(D2M2NError, match="not a readable"):
        load_scenarios(p)
    z = tmp_path / "pickle.npz"
    with zipfile.ZipFile(z, "w") as f:
        f.writestr("grids.npy", b"\x93NUMPY garbage")
    with pytest.raises(D2M2NError):
        load_scenarios(z)


def test_single_goal_shape_is_accepted(tmp_path, sc):
    one = Scenarios(sc.grids, sc.starts, sc.goals[:, :, :1], {})
    p = _write(tmp_path / "g1.npz", grids=one.grids, starts=one.starts, goals=one.goals[:, :, 0])
    assert load_scenarios(p).goals.shape == one.goals.shape
