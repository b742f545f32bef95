"""Multi-process training under torchrun, and kill-and-resume of a training run."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch
from safetensors.torch import load_file

from d2m2n.checkpoints import load_checkpoint
from d2m2n.errors import D2M2NError
from d2m2n.train.distributed import load_state

ENV = {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONUNBUFFERED": "1"}
VIN_QUICK = ["-m", "d2m2n", "train", "vin", "--quick", "--size", "12"]


def _run(args: list[str], **kw) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, *args], env=ENV, capture_output=True, text=True, timeout=300, **kw
    )


def _torchrun(args: list[str]) -> subprocess.CompletedProcess:
    """Two processes under torchrun on a free port. One retry: a 2-process gloo job on a loaded
    2-core machine was once seen to abort a rank (SIGABRT) at start-up; a real failure fails
    twice."""
    cmd = ["-m", "torch.distributed.run", "--standalone", "--nproc_per_node=2", *args]
    r = _run(cmd)
    return r if r.returncode == 0 else _run(cmd)


def _why(r: subprocess.CompletedProcess) -> str:
    """A failed torchrun's story: the workers' own error lines (a C++ ``terminate ... what()``
    comes long before the launcher's traceback that ends the output), then the end."""
    keys = ("terminate", "what()", "Error", "error:", "Exception")
    own = [line for line in r.stderr.splitlines() if any(k in line for k in keys)]
    return "\n".join(own[:20]) + "\n...\n" + r.stderr[-1500:]


@pytest.mark.slow
def test_torchrun_two_processes_trains_vin_like_one(tmp_path):
    one, two = tmp_path / "one", tmp_path / "two"
    r1 = _run([*VIN_QUICK, "--out", str(one)])
    assert r1.returncode == 0, r1.stderr[-2000:]
    r2 = _torchrun([*VIN_QUICK, "--out", str(two)])
    assert r2.returncode == 0, _why(r2)
    assert r2.stdout.count("wrote ") == 1  # one writer
    model, card = load_checkpoint(two / "vin.safetensors")
    assert card["metrics"]["test_asa"] > 0.5
    a, b = load_file(one / "vin.safetensors"), load_file(two / "vin.safetensors")
    for k in a:  # the same global batches: the same training, up to the order of float sums
        assert torch.allclose(a[k], b[k], atol=1e-3), k


def _wait_for(path: Path, proc: subprocess.Popen, limit: float = 240.0) -> None:
    t0 = time.time()
    while not path.exists():
        assert proc.poll() is None, proc.stderr.read()[-2000:]
        assert time.time() - t0 < limit, "no training state appeared"
        time.sleep(0.02)


@pytest.mark.slow
def test_sigkill_mid_training_then_resume_finishes_identically(tmp_path):
    args = [*VIN_QUICK, "--epochs", "8"]
    ref, run = tmp_path / "ref", tmp_path / "run"
    r = _run([*args, "--out", str(ref)])
    assert r.returncode == 0, r.stderr[-2000:]
    proc = subprocess.Popen(
        [sys.executable, *args, "--out", str(run)],
        env=ENV,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
    )
    _wait_for(run / "state.pt", proc)
    time.sleep(0.3)  # into the next epoch
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert proc.returncode == -signal.SIGKILL
    # Whatever the kill interrupted, every artifact is whole: each one reads back.
    st = load_state(run / "state.pt")
    assert 1 <= st["epoch"] < 8
    load_checkpoint(run / "vin.safetensors")
    json.loads((run / "history.json").read_text())
    assert all(
        p.name.startswith(".") and p.suffix == ".tmp" for p in run.iterdir() if "tmp" in p.name
    )
    r = _run([*args, "--out", str(run), "--resume"])
    assert r.returncode == 0, r.stderr[-2000:]
    assert not list(run.glob(".*.tmp"))
    assert load_state(run / "state.pt")["epoch"] == 8
    a, b = load_file(ref / "vin.safetensors"), load_file(run / "vin.safetensors")
    assert all(torch.equal(a[k], b[k]) for k in a)  # resumed == uninterrupted, bit for bit
    card = json.loads((run / "vin.json").read_text())
    assert (
        card["metrics"]["test_asa"]
        == json.loads((ref / "vin.json").read_text())["metrics"]["test_asa"]
    )


@pytest.mark.slow
def test_resume_refuses_other_settings_and_unsafe_state(tmp_path):
    r = _run([*VIN_QUICK, "--out", str(tmp_path)])
    assert r.returncode == 0, r.stderr[-2000:]
    r = _run([*VIN_QUICK, "--out", str(tmp_path), "--resume", "--lr", "0.5"])
    assert r.returncode == 2 and "other settings" in r.stderr
    assert "Traceback" not in r.stderr

    class Boom:
        def __reduce__(self):
            return (os.system, ("touch " + str(tmp_path / "pwned"),))

    torch.save({"x": Boom()}, tmp_path / "state.pt")
    with pytest.raises(D2M2NError, match="never run as code"):
        load_state(tmp_path / "state.pt")
    assert not (tmp_path / "pwned").exists()
    r = _run([*VIN_QUICK, "--out", str(tmp_path / "none"), "--resume"])
    assert r.returncode == 2 and "no training state" in r.stderr


MM_SCRIPT = """
import sys
from pathlib import Path
from d2m2n.train.memory import TrainMemoryConfig, train_memory
out, mode, *budget = sys.argv[1:] + ["fresh"][len(sys.argv) > 2 :]
cfg = TrainMemoryConfig(
    maps=150, steps=60, batch=32, teams=8, eval_every=20, max_walk=20, seed=3,
    time_budget=float(budget[0]) if budget else None,
)
train_memory(cfg, out=Path(out), progress=False, resume=mode == "resume")
"""


@pytest.mark.slow
def test_memory_training_killed_and_resumed_ends_with_the_same_weights(tmp_path):
    ref, run = tmp_path / "ref", tmp_path / "run"
    r = _run(["-c", MM_SCRIPT, str(ref)])
    assert r.returncode == 0, r.stderr[-2000:]
    proc = subprocess.Popen(
        [sys.executable, "-c", MM_SCRIPT, str(run)], env=ENV, stderr=subprocess.PIPE, text=True
    )
    _wait_for(run / "state.pt", proc)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert load_state(run / "state.pt")["step"] < 60
    r = _run(["-c", MM_SCRIPT, str(run), "resume"])
    assert r.returncode == 0, r.stderr[-2000:]
    a, b = load_file(ref / "mm.safetensors"), load_file(run / "mm.safetensors")
    assert all(torch.equal(a[k], b[k]) for k in a)
    # a run stopped by its time budget resumes without one (the budget is not a setting)
    short = tmp_path / "short"
    r = _run(["-c", MM_SCRIPT, str(short), "fresh", "1e-9"])
    assert r.returncode == 0 and load_state(short / "state.pt")["step"] == 1, r.stderr[-2000:]
    r = _run(["-c", MM_SCRIPT, str(short), "resume"])
    assert r.returncode == 0, r.stderr[-2000:]
    c = load_file(short / "mm.safetensors")
    assert all(torch.equal(a[k], c[k]) for k in a)


@pytest.mark.slow
@pytest.mark.parametrize(("trainer", "stem"), [("memory", "mm"), ("magat", "magat")])
def test_torchrun_two_processes_other_trainers(tmp_path, trainer, stem):
    r = _torchrun(["-m", "d2m2n", "train", trainer, "--quick", "--out", str(tmp_path)])
    assert r.returncode == 0, _why(r)
    assert r.stdout.count("wrote ") == 1
    model, card = load_checkpoint(tmp_path / f"{stem}.safetensors")
    assert card["metrics"]
    # what it trained on: one thread a process here, this torch, a kernel set named
    assert card["machine"]["threads"] == 1 and card["machine"]["torch"] == torch.__version__
    assert card["machine"]["cpu_capability"]


@pytest.mark.slow
def test_magat_training_killed_and_resumed_ends_with_the_same_weights(tmp_path):
    """The snapshot buffer and the RNGs are saved with the state: a resumed DAgger run collects
    the rounds the uninterrupted one collects and ends with its weights."""
    ref, run = tmp_path / "ref", tmp_path / "run"
    args = ["-m", "d2m2n", "train", "magat", "--quick"]
    r = _run([*args, "--out", str(ref)])
    assert r.returncode == 0, r.stderr[-2000:]
    proc = subprocess.Popen(
        [sys.executable, *args, "--out", str(run)],
        env=ENV,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
    )
    _wait_for(run / "state.pt", proc)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert load_state(run / "state.pt")["step"] == 30
    assert (run / "snapshots-30.npz").is_file()  # written before the state it belongs to
    r = _run([*args, "--out", str(run), "--resume"])
    assert r.returncode == 0, r.stderr[-2000:]
    hist = json.loads((run / "history.json").read_text())
    assert [h["step"] for h in hist] == [30, 60]

    def course(h: list[dict]) -> list[dict]:  # all but the clock
        return [{k: v for k, v in e.items() if "seconds" not in k} for e in h]

    assert course(hist) == course(json.loads((ref / "history.json").read_text()))
    a, b = load_file(ref / "magat.safetensors"), load_file(run / "magat.safetensors")
    assert all(torch.equal(a[k], b[k]) for k in a)  # resumed == uninterrupted, bit for bit
    assert not list(run.glob("snapshots-*.npz"))  # a complete run keeps no buffer
