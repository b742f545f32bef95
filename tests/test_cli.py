import json
import subprocess
import sys

import numpy as np
import pytest

from d2m2n.cli.app import main


def run(capsys, *args):
    code = main(list(args))
    out, err = capsys.readouterr()
    return code, out, err


def test_generate_evaluate_and_stats(tmp_path, capsys):
    f = tmp_path / "f.npz"
    code, out, _ = run(
        capsys,
        "generate",
        "complex",
        "--size",
        "16",
        "--episodes",
        "30",
        "--seed",
        "7",
        "--out",
        str(f),
        "--stats",
    )
    assert code == 0 and "largest distance" in out and "occupancy" in out
    code, out, _ = run(
        capsys,
        "evaluate",
        "--agent",
        "expert",
        "--full-observability",
        "--scenarios",
        str(f),
        "--json",
        str(tmp_path / "o.json"),
    )
    assert code == 0
    res = json.loads((tmp_path / "o.json").read_text())
    assert res["asa"] == 1.0 and res["spl"] == 1.0 and res["episodes"] == 30
    g = tmp_path / "g.npz"
    run(
        capsys,
        "generate",
        "complex",
        "--size",
        "16",
        "--episodes",
        "30",
        "--seed",
        "7",
        "--out",
        str(g),
    )
    with np.load(f) as a, np.load(g) as b:
        for k in a.files:
            np.testing.assert_array_equal(a[k], b[k])


def test_movingai_crops_from_the_cli(tmp_path, capsys):
    rng = np.random.default_rng(0)
    rows = ["".join("@" if x else "." for x in r) for r in rng.random((40, 50)) < 0.2]
    m = tmp_path / "big.map"
    m.write_text("type octile\nheight 40\nwidth 50\nmap\n" + "\n".join(rows) + "\n")
    code, _, err = run(
        capsys,
        "evaluate",
        "--scenarios",
        str(m),
        "--crop",
        "16",
        "--episodes",
        "20",
        "--full-observability",
        "--json",
        str(tmp_path / "o.json"),
    )
    assert code == 0, err
    assert json.loads((tmp_path / "o.json").read_text())["spl"] == 1.0
    f = tmp_path / "crops.npz"
    code, _, err = run(
        capsys,
        "generate",
        "movingai",
        "--map",
        str(m),
        "--size",
        "16",
        "--episodes",
        "10",
        "--out",
        str(f),
    )
    assert code == 0, err and f.exists()


def test_labels_command(tmp_path, capsys):
    code, out, _ = run(
        capsys,
        "labels",
        "complex",
        "--size",
        "12",
        "--states",
        "3000",
        "--out",
        str(tmp_path / "lab"),
    )
    assert code == 0 and (tmp_path / "lab" / "train.npz").exists()
    assert (tmp_path / "lab" / "test.npz").exists()


@pytest.fixture()
def scen(tmp_path, capsys):
    f = tmp_path / "f.npz"
    assert (
        run(capsys, "generate", "simple", "--size", "12", "--episodes", "3", "--out", str(f))[0]
        == 0
    )
    return f


@pytest.mark.parametrize(
    "args, message",
    [
        (["evaluate", "--scenarios", "MISSING.npz"], "no such file"),
        (["evaluate", "--scenarios", "{scen}", "--agent", "nobody"], "unknown agent"),
        (["evaluate", "--scenarios", "{scen}", "--fov", "6"], "odd"),
        (["evaluate", "--scenarios", "{scen}", "--fov", "-1"], "odd"),
        (["evaluate", "--scenarios", "{scen}", "--noise", "2"], "noise"),
        (["evaluate", "--scenarios", "{text}"], "not a readable"),
        (["evaluate", "--scenarios", "{scen}", "--fov", "seven"], "--fov"),
        (["generate", "mazes", "--out", "x.npz"], "mazes"),
        (["generate", "movingai", "--out", "x.npz"], "--map"),
        (["frobnicate"], "frobnicate"),
        (["reproduce", "--device", "tpu", "--out", "{tmp}/r"], "unknown device"),
        (["train", "memory", "--blocks", "2", "--out", "{tmp}/m"], "--kind conv"),
    ],
)
def test_user_mistakes_are_one_line_exit_2(tmp_path, capsys, scen, args, message):
    text = tmp_path / "t.npz"
    text.write_text("not a zip")
    args = [a.format(scen=scen, text=text, tmp=tmp_path) for a in args]
    code, _, err = run(capsys, *args)
    assert code == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("d2m2n: error:"), err
    assert message in lines[0]
    assert "Traceback" not in err


def test_bad_scenario_contents_from_the_cli(tmp_path, capsys):
    g = np.ones((1, 4, 4), np.uint8)
    g[0, 1:3, 1:3] = 0
    np.savez(
        tmp_path / "obst.npz", grids=g, starts=np.array([[[0, 0]]]), goals=np.array([[[[1, 1]]]])
    )
    code, _, err = run(capsys, "evaluate", "--scenarios", str(tmp_path / "obst.npz"))
    assert code == 2 and "obstacle" in err and len(err.strip().splitlines()) == 1
    g2 = np.zeros((1, 4, 4), np.uint8)
    g2[0, :, 1] = 1
    np.savez(
        tmp_path / "unr.npz", grids=g2, starts=np.array([[[0, 0]]]), goals=np.array([[[[0, 3]]]])
    )
    code, _, err = run(capsys, "evaluate", "--scenarios", str(tmp_path / "unr.npz"))
    assert code == 2 and "unreachable" in err


def _leaf_commands():
    import typer

    from d2m2n.cli.app import app

    todo, out = [((), typer.main.get_command(app))], []
    while todo:
        path, cmd = todo.pop()
        subs = getattr(cmd, "commands", None)
        if subs:
            todo += [((*path, name), c) for name, c in subs.items()]
        else:
            out.append((path, cmd))
    return sorted(out, key=lambda pc: pc[0])


@pytest.mark.slow
def test_help_explains_every_option(capsys):
    """Every command's --help runs, the command says what it does, and every option (and
    argument) has a sentence of help."""
    leaves = _leaf_commands()
    assert len(leaves) >= 28  # generate, evaluate, ..., every trainer, benchmark and experiment
    for path, cmd in leaves:
        assert (cmd.help or "").strip(), path
        for p in cmd.params:
            assert len((getattr(p, "help", None) or "").split()) >= 2, (path, p.name)
        code, out, _ = run(capsys, *path, "--help")
        shown = [p.opts[0] for p in cmd.params if p.param_type_name == "option"]
        assert code == 0 and all(flag[:13] in out for flag in shown), (path, shown)  # rich may cut


@pytest.mark.slow
def test_console_script_runs_as_a_process(tmp_path):
    exe = [sys.executable, "-m", "d2m2n"]
    p = subprocess.run(
        exe + ["evaluate", "--scenarios", str(tmp_path / "none.npz")],
        capture_output=True,
        text=True,
    )
    assert (
        p.returncode == 2 and p.stderr.startswith("d2m2n: error:") and "Traceback" not in p.stderr
    )


@pytest.mark.slow
def test_demo_writes_table_and_picture(tmp_path, capsys):
    code, out, err = run(capsys, "demo", "--out", str(tmp_path / "demo"), "--seed", "3")
    assert code == 0, err
    assert "expert" in out and "SPL" in out
    assert (tmp_path / "demo" / "episode.png").stat().st_size > 10_000
    from PIL import Image

    with Image.open(tmp_path / "demo" / "episode.gif") as gif:
        assert gif.n_frames > 5
        assert gif.width > 1.5 * gif.height  # the map, and the belief panels beside it
    res = json.loads((tmp_path / "demo" / "results.json").read_text())
    assert res["multi_robot"]["expert"]["spl"] == 1.0
    assert res["multi_robot"]["d2m2n"]["bytes_per_message"] == 128  # H = 128 at 8 bits
    assert res["full_observability"]["vin"]["spl"] >= 0.9 and "oracle" in res["multi_robot"]
    assert res["multi_robot"]["magat"]["bytes_per_message"] == 512  # F = 128 float32
    assert "magat" in res["full_observability"] and "magat" in out


@pytest.mark.slow
def test_demo_with_another_memory(tmp_path, capsys):
    code, out, err = run(capsys, "demo", "--out", str(tmp_path / "d"), "--memory", "max128")
    assert code == 0, err
    res = json.loads((tmp_path / "d" / "results.json").read_text())
    assert res["memory"] == "max128"
    assert res["multi_robot"]["d2m2n"]["bytes_per_message"] == 512  # H = 128 float32
    assert res["multi_robot"]["d2m2n-own"]["bytes_per_message"] == 512
    code, _, err = run(capsys, "demo", "--out", str(tmp_path / "e"), "--memory", "nope")
    assert code == 2 and err.startswith("d2m2n: error:") and len(err.strip().splitlines()) == 1


def test_bench_expert_quick(tmp_path, capsys):
    code, out, _ = run(capsys, "bench", "expert", "--quick", "--json", str(tmp_path / "b.json"))
    assert code == 0 and "ratio" in out
    res = json.loads((tmp_path / "b.json").read_text())
    assert {"ours", "reference", "ratio", "unit"} <= set(res)
    assert res["agree"] and res["ratio"] > 1


@pytest.mark.slow
def test_train_vin_quick_then_evaluate(tmp_path, capsys):
    out = tmp_path / "vin"
    code, text, err = run(
        capsys, "train", "vin", "--dataset", "simple", "--size", "12", "--quick", "--out", str(out)
    )
    assert code == 0, err
    assert "test ASA" in text and (out / "vin.safetensors").exists() and (out / "vin.json").exists()
    f = tmp_path / "s.npz"
    run(capsys, "generate", "simple", "--size", "12", "--episodes", "20", "--out", str(f))
    code, text, err = run(
        capsys,
        "evaluate",
        "--agent",
        "vin",
        "--full-observability",
        "--scenarios",
        str(f),
        "--planner",
        str(out / "vin.safetensors"),
        "--json",
        str(tmp_path / "o.json"),
    )
    assert code == 0, err
    res = json.loads((tmp_path / "o.json").read_text())
    assert res["agent"] == "vin" and res["episodes"] == 20 and 0 <= res["spl"] <= 1


def test_vin_checkpoint_errors(tmp_path, capsys):
    f = tmp_path / "s.npz"
    run(capsys, "generate", "simple", "--size", "12", "--episodes", "3", "--out", str(f))
    bad = tmp_path / "bad.safetensors"
    bad.write_bytes(b"\x00" * 64)
    (tmp_path / "bad.json").write_text('{"model": "vin", "config": {}}')
    code, _, err = run(
        capsys,
        "evaluate",
        "--agent",
        "vin",
        "--full-observability",
        "--scenarios",
        str(f),
        "--planner",
        str(bad),
    )
    assert code == 2 and "not a readable" in err and len(err.strip().splitlines()) == 1
    code, _, err = run(capsys, "evaluate", "--agent", "vin", "--scenarios", str(f))
    assert code == 2 and "full-observability" in err


@pytest.mark.slow
def test_bench_train_tiny_budget():
    from d2m2n.bench.train import bench_train

    res = bench_train(budget_minutes=0.1, progress=False)
    assert {"ours", "reference", "ratio", "unit", "curves"} <= set(res)
    assert res["curves"]["project"] and res["curves"]["paper"]
    assert res["ratio"] is not None and res["ratio"] > 0


@pytest.mark.slow
def test_bench_sim_quick(tmp_path, capsys):
    # the Oracle: the CLI's path, fast (D2M2N's loops agree in test_d2m2n_agent.py)
    json_out = str(tmp_path / "s.json")
    code, out, _ = run(capsys, "bench", "sim", "--quick", "--agent", "oracle", "--json", json_out)
    assert code == 0 and "ratio" in out
    res = json.loads((tmp_path / "s.json").read_text())
    assert res["identical_outcomes"] and res["ratio"] > 0  # a speed, not a timed test: no bound
    assert res["repeat"] == 1 and res["ratios"] == [res["ratio"]]


@pytest.mark.slow
def test_bench_sim_at_scale_and_bench_vin(tmp_path, capsys, monkeypatch):
    """bench sim on 32x32 maps with 8 robots (the Oracle; D2M2N's memory is 16x16 only), and
    bench vin's FLOP count and JSON (a speed, so no bound on the ratio)."""
    from d2m2n.bench import vin as bv
    from d2m2n.models.vin import VINConfig

    code, out, _ = run(
        capsys, "bench", "sim", "--quick", "--agent", "oracle", "--size", "32", "--robots", "8"
    )
    assert code == 0 and "ratio" in out
    code, _, err = run(capsys, "bench", "sim", "--quick", "--size", "32")
    assert code == 2 and "16x16" in err
    cfg = VINConfig(l_h=150, l_q=10)
    assert bv.vin_flops(cfg, 16, 16, 3) == 2 * 18 * 18 * (2 * 150 * 9 + 150 + 90 + 2 * 90)
    monkeypatch.setattr(bv, "SIZES", (16, 32))
    res = bv.bench_vin(quick=True, repeat=1)
    assert set(res["sizes"]) == {"16", "32"} and res["ratio"] == res["sizes"]["32"]["ratio"] > 0
    assert res["sizes"]["32"]["checkpoint"] == "vin-complex-24.safetensors"
    assert res["sizes"]["32"]["k"] >= 116 and "GFLOP/s" in bv.summary(res)


@pytest.mark.slow
def test_bench_sim_repeats_report_the_median(capsys, monkeypatch):
    """Three rounds on a fake clock: the batched loop takes 1, 3, 2 s, the plain one 10 s."""
    import d2m2n.bench.sim as bs

    clock, fast_times = {"t": 0.0}, iter([1.0, 3.0, 2.0])

    def ticking(fn, seconds):
        def run_and_tick(*args, **kwargs):
            out = fn(*args, **kwargs)
            clock["t"] += seconds()
            return out

        return run_and_tick

    monkeypatch.setattr(bs.time, "perf_counter", lambda: clock["t"])
    monkeypatch.setattr(bs, "simulate", ticking(bs.simulate, lambda: next(fast_times)))
    monkeypatch.setattr(bs, "simulate_reference", ticking(bs.simulate_reference, lambda: 10.0))
    res = bs.bench_sim(quick=True, repeat=3, agent="oracle")
    steps = res["robot_steps"]
    assert res["ratios"] == pytest.approx([10.0, 10 / 3, 5.0])
    assert res["ratio"] == pytest.approx(5.0) and res["ours"] == pytest.approx(steps / 2.0)
    assert res["identical_outcomes"] and res["repeat"] == 3
    code, _, err = run(capsys, "bench", "sim", "--quick", "--repeat", "0")
    assert code == 2 and "repeat must be at least 1" in err


@pytest.mark.slow
def test_train_d2m2n_quick_writes_both_checkpoints(tmp_path, capsys):
    out = tmp_path / "e2e"
    code, text, err = run(capsys, "train", "d2m2n", "--quick", "--out", str(out))
    assert code == 0, err
    assert "validation SPL" in text
    from d2m2n.checkpoints import load_checkpoint

    vin, vcard = load_checkpoint(out / "vin.safetensors")
    mm, mcard = load_checkpoint(out / "mm.safetensors")
    assert vcard["model"] == "vin" and mcard["model"] == "mm"
    assert vcard["finetuned"]["end_to_end"]["steps"] == 20 and "finetuned" in mcard
    hist = json.loads((out / "history.json").read_text())
    assert hist[0]["step"] == 0 and hist[-1]["step"] == 20
    code, text, err = run(
        capsys,
        "evaluate",
        "--agent",
        "d2m2n",
        "--scenarios",
        str(_multi(tmp_path)),
        "--planner",
        str(out / "vin.safetensors"),
        "--memory",
        str(out / "mm.safetensors"),
    )
    assert code == 0 and "d2m2n: asa" in text, err


def _multi(tmp_path):
    from d2m2n.maps.generate import generate_scenarios
    from d2m2n.world.scenarios import save_scenarios

    f = tmp_path / "multi.npz"
    save_scenarios(f, generate_scenarios("complex", 16, 6, robots=3, seed=4))
    return f


@pytest.mark.parametrize(
    "args",
    [
        ["generate", "complex", "--episodes", "5", "--out", "{afile}/x.npz"],
        ["evaluate", "--scenarios", "{scen}", "--json", "{afile}/x.json"],
        ["demo", "--out", "{afile}"],
        ["experiment", "e7", "--out", "/proc/e7"],
        ["train", "vin", "--quick", "--out", "/proc/vin"],
        ["labels", "complex", "--states", "2000", "--out", "{afile}/labels"],
        ["bench", "expert", "--quick", "--json", "{afile}/b.json"],
    ],
)
def test_a_bad_output_path_is_refused_before_any_work(tmp_path, capsys, scen, args):
    afile = tmp_path / "afile"
    afile.write_text("a file, not a folder")
    args = [a.format(scen=scen, afile=afile) for a in args]
    code, out, err = run(capsys, *args)
    assert code == 2, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("d2m2n: error:"), err
    assert "cannot write" in lines[0] or "not a folder" in lines[0]
    assert out == ""  # nothing ran: no result line, no progress, nothing written
    assert afile.read_text() == "a file, not a folder"


@pytest.mark.parametrize("model", ["vin", "magat"])
def test_trainers_refuse_an_unknown_dataset_before_any_work(tmp_path, capsys, model):
    code, _, err = run(capsys, "train", model, "--dataset", "bogus", "--out", str(tmp_path / "o"))
    assert code == 2 and "unknown dataset 'bogus'" in err and "state/s" not in err
    assert not any((tmp_path / "o").iterdir())  # the folder is checked writable, nothing written


def test_the_cli_page_is_the_command_line():
    """docs/cli.md's reference part is what the command line declares: every command, option,
    help and default (``python -m d2m2n.cli.reference`` writes it)."""
    from d2m2n.cli import reference

    text = reference.PAGE.read_text()
    assert reference.MARK in text
    assert text == reference.page(text), "docs/cli.md is stale: python -m d2m2n.cli.reference"
    for shown in (
        "### `d2m2n train memory`",
        "| `--vin-scope` | `auto` |",
        "### `d2m2n bench sim`",
    ):
        assert shown in text
