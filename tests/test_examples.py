"""The scripts in examples/ run as a user runs them, and say what they should."""

import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _run(script: str, *args: str) -> str:
    out = subprocess.run(
        [sys.executable, str(ROOT / "examples" / script), *args],
        capture_output=True,
        text=True,
        timeout=600,
        cwd=ROOT,
    )
    assert out.returncode == 0, out.stderr
    return out.stdout


def _numbers(line: str, name: str) -> float:
    return float(re.search(rf"{name} ([0-9.]+)", line).group(1))


@pytest.mark.slow
def test_own_map_runs_d2m2n_and_the_oracle_on_a_drawn_floorplan():
    lines = _run("own_map.py", "--episodes", "4").splitlines()
    by_agent = {line.split()[0]: line for line in lines}
    assert set(by_agent) == {"d2m2n", "oracle"}
    assert _numbers(by_agent["oracle"], "success") == 1.0  # it knows what the team saw
    assert 0.5 < _numbers(by_agent["d2m2n"], "SPL") <= 1.0
    assert "message 128 bytes" in by_agent["d2m2n"]  # H = 32 float32 values


@pytest.mark.slow
def test_custom_policy_runs_in_the_pettingzoo_env_beside_d2m2n():
    out = _run("custom_policy.py", "--episodes", "3")
    own, ours = out.splitlines()
    assert own.startswith("own map") and ours.startswith("d2m2n")
    for line in (own, ours):
        assert 0.5 < _numbers(line, "SPL") <= _numbers(line, "success") <= 1.0


@pytest.mark.slow
def test_memory_stream_decodes_what_the_robot_saw():
    out = _run("memory_stream.py", "--steps", "30")
    for memory in ("default", "max"):
        block = out.split(f"memory {memory}:")[1].split("memory ")[0]
        accuracy = [_numbers(line, "accuracy") for line in block.splitlines() if "step" in line]
        assert len(accuracy) == 4  # steps 0, 5, 20 and the last
        assert accuracy[0] > 0.95  # one view, decoded
