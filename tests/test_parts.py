"""The full reproduction in parts: the listing, a part's record, and the assembled page."""

import json
import subprocess

import pytest

from d2m2n.cli.app import main
from d2m2n.experiments import parts
from d2m2n.experiments.parts import Part


def test_every_part_fits_a_working_day_and_names_real_commands(capsys):
    every = parts.parts()
    assert len({p.name for p in every}) == len(every)
    assert all(p.hours <= 2.5 for p in every)
    for p in every:  # each command is a d2m2n command the CLI knows, writing under the part
        for args in parts.commands(p, parts.ROOT / "runs"):
            assert args[0] in ("train", "experiment") and "--out" in args
    assert main(["reproduce", "--list"]) == 0
    assert "e8-64-complex-b" in capsys.readouterr().out
    assert main(["reproduce", "--part", "nope"]) == 2
    assert main(["reproduce", "--quick", "--part", "e2"]) == 2


def _git(repo, *args):
    subprocess.run(["git", *args], cwd=repo, check=True, capture_output=True)


def test_two_tiny_parts_are_recorded_and_assembled_done_stale_and_not_run(tmp_path):
    repo = tmp_path / "repo"
    (repo / "src").mkdir(parents=True)
    (repo / "src" / "a.py").write_text("A = 1\n")
    (repo / "src" / "b.py").write_text("B = 1\n")
    _git(repo, "init", "-q")
    _git(repo, "-c", "user.email=t@t", "-c", "user.name=t", "add", ".")
    _git(repo, "-c", "user.email=t@t", "-c", "user.name=t", "commit", "-qm", "one")
    gen = "d2m2n generate simple --size 12 --episodes 2 --out {out}/s.npz"
    ev = "d2m2n evaluate --scenarios {out}/s.npz --json {out}/expert.json"
    a = Part("tiny-a", "the expert on two maps", 0.1, (gen, ev), ("src/a.py",))
    b = Part("tiny-b", "two maps", 0.1, (gen,), ("src/b.py",))
    c = Part("tiny-c", "never run", 0.1, (gen,), ("src/b.py",))
    records = tmp_path / "records"
    for p in (a, b):
        dest = parts.run_part(p, tmp_path / "out" / p.name, records, repo=repo)
        rec = json.loads((dest / "record.json").read_text())
        assert rec["commands"][0].startswith("d2m2n generate") and rec["wall_seconds"] > 0
        assert rec["machine"]["cores"] >= 1 and len(rec["commit"]) == 40
    assert json.loads((records / "tiny-a" / "expert.json").read_text())["spl"] == pytest.approx(1.0)
    (repo / "src" / "a.py").write_text("A = 2\n")
    _git(repo, "-c", "user.email=t@t", "-c", "user.name=t", "commit", "-qam", "two")
    changed = subprocess.run(
        ["git", "log", "-1", "--format=%h"], cwd=repo, capture_output=True, text=True
    ).stdout.strip()
    (records / "tiny-b" / parts.VERDICT).write_text("Level with the quick run.\n")
    page = tmp_path / "page.md"
    text = parts.assemble(records, page, repo=repo, every=(a, b, c))
    assert "```\n\nLevel with the quick run." in text
    rows = {
        line.split(" | ")[0][2:]: line for line in text.splitlines() if line.startswith("| tiny")
    }
    assert f"stale: {changed}" in rows["tiny-a"]
    assert "| done |" in rows["tiny-b"] and "| not run |" in rows["tiny-c"]
    assert page.read_text() == text and "d2m2n evaluate --scenarios" in text
