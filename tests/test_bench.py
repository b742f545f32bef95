"""The benchmarks' pieces at a size the fast tier affords; the whole benchmarks run in
tests/test_cli.py (marked slow)."""

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from d2m2n.bench.planning import bench_plan
from d2m2n.bench.planning import summary as plan_summary
from d2m2n.bench.sim import BenchSimConfig, bench_sim
from d2m2n.bench.train import _time_to
from d2m2n.bench.vin import BenchVINConfig, vin_flops
from d2m2n.errors import D2M2NError
from d2m2n.experiments.demo import _demo_scenario
from d2m2n.models.vin import VINConfig

ROOT = Path(__file__).resolve().parents[1]


def test_bench_sim_on_tiny_maps_finds_both_loops_identical():
    res = bench_sim(BenchSimConfig(quick=True, agent="oracle", size=8, robots=2))
    assert res["identical_outcomes"] is True
    assert res["robot_steps"] == 64  # 8 episodes x 2 robots, seed 0: what both loops simulate
    assert res["ratio"] == pytest.approx(res["ours"] / res["reference"])
    with pytest.raises(D2M2NError, match="decodes 16x16 maps"):
        bench_sim(BenchSimConfig(agent="d2m2n", size=8))


def test_bench_plan_refuses_a_map_too_small_and_says_its_line():
    with pytest.raises(D2M2NError, match="8x8 maps"):
        bench_plan(size=4)
    res = {
        "size": 64,
        "robots": 8,
        "local": {"ms": 0.5, "spl": 0.98},
        "full": {"ms": 40.0, "spl": 0.99, "k": 100},
        "ratio": 80.0,
    }
    assert plan_summary(res) == (
        "bench plan (64x64, 8 robots): local 0.50 ms/robot-step (SPL 0.980), full-map VIN 40 "
        "ms/robot-step (SPL 0.990, K=100), ratio 80x"
    )


def test_vin_flops_count_every_convolution_of_a_pass():
    cfg = VINConfig()
    cells = 18 * 18  # a 16x16 map, padded by one
    per_cell = 2 * cfg.l_h * 9 + cfg.l_h + cfg.l_q * 9 + 9 * cfg.l_q * 9  # h, r, q, 9 feedbacks
    assert vin_flops(cfg, 16, 16, 10) == 2 * cells * per_cell
    with pytest.raises(D2M2NError, match="repeat must be at least 1"):
        BenchVINConfig(repeat=0).check()


def test_bench_train_times_the_first_evaluation_at_the_target():
    history = [
        {"val_asa": 0.5, "train_seconds": 3.0},
        {"val_asa": 0.93, "train_seconds": 9.0},
        {"val_asa": 0.99, "train_seconds": 20.0},
    ]
    assert _time_to(history, 0.93) == 9.0
    assert _time_to(history, 0.999) is None


def test_the_demo_scenario_comes_from_a_generator_a_map_or_a_file(tmp_path):
    from d2m2n.world.scenarios import save_scenarios

    sc = _demo_scenario(3, 4, 16, None)
    assert sc.grids.shape == (1, 16, 16) and sc.starts.shape == (1, 4, 2)
    crop = _demo_scenario(3, 2, 20, ROOT / "data" / "movingai" / "room-32-32-4.map")
    assert crop.grids.shape == (1, 20, 20) and crop.starts.shape == (1, 2, 2)
    f = tmp_path / "two.npz"
    save_scenarios(f, _demo_scenario(1, 3, 12, None))
    kept = _demo_scenario(0, 9, 99, f)  # a file's first episode, whatever the other options
    assert kept.grids.shape == (1, 12, 12) and kept.robots == 3
    assert np.isin(kept.grids, (0, 1)).all()


def test_python_dash_m_d2m2n_is_the_command():
    run = subprocess.run(
        [sys.executable, "-m", "d2m2n", "--help"], capture_output=True, text=True, timeout=60
    )
    assert run.returncode == 0 and "Usage: d2m2n" in run.stdout
