"""Hostile input, safe loading and determinism (issue: scale and robustness)."""

import io
import os
import pickle
import zipfile

import numpy as np
import pytest
import torch
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from d2m2n.checkpoints import load_checkpoint
from d2m2n.cli.app import main
from d2m2n.errors import D2M2NError
from d2m2n.maps.generate import generate_scenarios
from d2m2n.maps.movingai import read_map, read_scen
from d2m2n.world import scenarios as scenarios_mod
from d2m2n.world.scenarios import load_scenarios, save_scenarios

# derandomized: CI sees the same examples every run (a found bug fails every run, not one in ten);
# HYPOTHESIS_FUZZ=N explores N fresh random examples per test locally
_N = int(os.environ.get("HYPOTHESIS_FUZZ", "0"))
FUZZ = settings(
    max_examples=_N or 150,
    deadline=None,
    derandomize=not _N,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture],
)


def _loads_or_refuses(fn, path):
    try:
        fn(path)
    except D2M2NError:
        pass  # the project's clear error; anything else fails the test


@FUZZ
@given(st.binary(max_size=4096))
def test_random_bytes_as_scenario_file(tmp_path_factory, data):
    f = tmp_path_factory.mktemp("fuzz") / "x.npz"
    f.write_bytes(data)
    _loads_or_refuses(load_scenarios, f)


@pytest.mark.slow
@FUZZ
@given(st.binary(max_size=256), st.integers(0, 2000))
def test_corrupted_real_scenario_file(tmp_path_factory, junk, at):
    d = tmp_path_factory.mktemp("fuzz")
    good = d / "good.npz"
    save_scenarios(good, generate_scenarios("complex", 12, 2, robots=2, seed=1))
    raw = bytearray(good.read_bytes())
    at = at % len(raw)
    raw[at : at + len(junk)] = junk
    bad = d / "bad.npz"
    bad.write_bytes(bytes(raw))
    _loads_or_refuses(load_scenarios, bad)


@pytest.mark.slow
@FUZZ
@given(
    st.lists(
        st.one_of(
            st.sampled_from(
                [
                    "type octile",
                    "height 4",
                    "width 4",
                    "map",
                    "height -3",
                    "width 99999999999",
                    "....",
                    "@@@@",
                    ".@.@",
                    "height 1e9",
                ]
            ),
            st.text(max_size=12),
        ),
        max_size=12,
    )
)
def test_random_map_files(tmp_path_factory, lines):
    f = tmp_path_factory.mktemp("fuzz") / "x.map"
    f.write_bytes("\n".join(lines).encode("utf-8", "surrogatepass"))
    _loads_or_refuses(read_map, f)


@FUZZ
@given(
    st.lists(
        st.one_of(
            st.just("version 1"),
            st.builds(
                lambda v: "\t".join(str(x) for x in v),
                st.lists(
                    st.one_of(
                        st.integers(-(2**70), 2**70),
                        st.floats(allow_nan=True, allow_infinity=True),
                        st.text(max_size=5),
                    ),
                    min_size=0,
                    max_size=10,
                ),
            ),
        ),
        max_size=8,
    )
)
def test_random_scen_files(tmp_path_factory, lines):
    f = tmp_path_factory.mktemp("fuzz") / "x.scen"
    f.write_bytes("\n".join(lines).encode("utf-8", "surrogatepass"))
    _loads_or_refuses(read_scen, f)


def test_nan_and_float_arrays_are_refused(tmp_path):
    sc = generate_scenarios("complex", 12, 2, robots=1, seed=2)
    f = tmp_path / "nan.npz"
    starts = sc.starts.astype(float)
    starts[0, 0, 0] = np.nan
    np.savez(f, grids=sc.grids, starts=starts, goals=sc.goals)
    with pytest.raises(D2M2NError, match="integers"):
        load_scenarios(f)


def test_zip_bomb_is_refused_before_unpacking(tmp_path, monkeypatch):
    f = tmp_path / "bomb.npz"
    np.savez_compressed(f, grids=np.zeros((400, 100, 100), np.uint8), starts=0, goals=0)
    assert f.stat().st_size < 100_000  # 4 MB of zeros in a tiny file
    monkeypatch.setattr(scenarios_mod, "MAX_BYTES", 1 << 20)
    with pytest.raises(D2M2NError, match="unpacks to"):
        load_scenarios(f)


class _Payload:
    """Unpickling this would create a file: the proof that code ran."""

    def __init__(self, marker):
        self.marker = marker

    def __reduce__(self):
        return (open, (str(self.marker), "w"))


@pytest.mark.parametrize("kind", ["pickle", "torch"])
def test_pickle_with_a_code_payload_is_refused_without_running(tmp_path, capsys, kind):
    marker = tmp_path / "code-ran"
    ckpt = tmp_path / "evil.safetensors"
    if kind == "pickle":
        ckpt.write_bytes(pickle.dumps(_Payload(marker)))
    else:
        buf = io.BytesIO()
        torch.save({"weights": _Payload(marker)}, buf)
        ckpt.write_bytes(buf.getvalue())
    (tmp_path / "evil.json").write_text('{"model": "vin", "config": {}}')
    with pytest.raises(D2M2NError):
        load_checkpoint(ckpt)
    sc = tmp_path / "s.npz"
    save_scenarios(sc, generate_scenarios("complex", 12, 2, robots=1, seed=3))
    code = main(
        [
            "evaluate",
            "--agent",
            "vin",
            "--full-observability",
            "--scenarios",
            str(sc),
            "--planner",
            str(ckpt),
        ]
    )
    err = capsys.readouterr().err
    assert code == 2 and err.startswith("d2m2n: error:") and "Traceback" not in err
    assert not marker.exists()


def test_truncated_checkpoint_is_one_clear_error(tmp_path, capsys):
    from d2m2n.checkpoints import shipped_checkpoint

    src = shipped_checkpoint("mm", "complex", 16)
    dst = tmp_path / "mm.safetensors"
    dst.write_bytes(src.read_bytes()[:5000])
    (tmp_path / "mm.json").write_text(src.with_suffix(".json").read_text())
    with pytest.raises(D2M2NError, match="not a readable safetensors"):
        load_checkpoint(dst)


def test_scenario_npz_that_is_a_zip_of_something_else(tmp_path):
    f = tmp_path / "z.npz"
    with zipfile.ZipFile(f, "w") as z:
        z.writestr("grids.npy", b"\x93NUMPY garbage")
    with pytest.raises(D2M2NError):
        load_scenarios(f)


def test_memory_training_is_deterministic_on_cpu():
    from d2m2n.train.memory import TrainMemoryConfig, train_memory

    cfg = TrainMemoryConfig(
        size=12,
        h=8,
        maps=200,
        steps=30,
        batch=16,
        max_walk=12,
        teams=4,
        robots=3,
        team_length=10,
        hidden=32,
        agg_hidden=16,
    )
    a = train_memory(cfg, progress=False).model.state_dict()
    b = train_memory(cfg, progress=False).model.state_dict()
    assert all(torch.equal(a[k], b[k]) for k in a)


def test_evaluation_does_not_depend_on_batching():
    from d2m2n.agents.d2m2n import D2M2NAgent
    from d2m2n.world.scenarios import Scenarios
    from d2m2n.world.sim import WorldConfig, simulate

    sc = generate_scenarios("complex", 16, 8, robots=3, seed=12)
    cfg = WorldConfig(noise=0.01)
    whole = simulate(sc, D2M2NAgent(dataset="complex", size=16), cfg, seed=4)
    part = simulate(
        Scenarios(sc.grids[:4], sc.starts[:4], sc.goals[:4]),
        D2M2NAgent(dataset="complex", size=16),
        cfg,
        seed=4,
    )
    np.testing.assert_array_equal(whole.success[:4], part.success)
    np.testing.assert_array_equal(whole.steps[:4], part.steps)


@pytest.mark.slow
def test_vin_training_is_deterministic_on_cpu():
    from d2m2n.train.vin import TrainVINConfig, train_vin

    cfg = TrainVINConfig(dataset="complex", size=12, states=20_000, epochs=1, batch=32, seed=5)
    a = train_vin(cfg, progress=False).model.state_dict()
    b = train_vin(cfg, progress=False).model.state_dict()
    assert all(torch.equal(a[k], b[k]) for k in a)
