"""The full reproduction in parts: each part a few commands that finish within a working day on
two cores, need no other part's folder, and leave a small record in the repository.

``d2m2n reproduce --list`` prints the parts and their estimated hours; ``--part NAME --out DIR``
runs one (its commands into ``DIR/NAME``, resumable as each command is) and writes its record —
the tables and figures its commands wrote (JSON, Markdown, PNG; at most :data:`RECORD_BYTES`), the
commit it ran at, wall time, the machine, the exact commands, and for a training part each
retrained model's held-out metrics beside its shipped twin's — into ``--records``/NAME;
``--assemble`` builds ``docs/full-reproduction.md`` from the records, each part done, stale (the
code it depends on changed since: the commits named) or not run.

Experiment parts run on the shipped checkpoints at full size; the training parts show that the
checkpoints can be remade by the commands on their cards.
"""

from __future__ import annotations

import json
import shlex
import shutil
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

from d2m2n.configs.experiments import ReproduceConfig
from d2m2n.errors import D2M2NError
from d2m2n.io import atomic_write_bytes, atomic_write_json

RECORD_BYTES = 1 << 20
"""A part's record keeps its files up to this many bytes in all (largest left out first)."""
CARDS = ("vin.json", "mm.json", "magat.json")
"""The cards a training writes beside its checkpoint."""
VERDICT = "verdict.md"
"""A record's hand-written verdict (its figures against the quick run's and the paper's),
shown under the part's commands on the assembled page."""
ROOT = Path(__file__).resolve().parents[3]
"""The checkout this package runs from (where ``git`` answers for the stale check)."""


@dataclass(frozen=True)
class Part:
    """One part: its name, what it makes, its estimated hours on two cores, its commands
    (``{out}``: the part's folder) and the paths whose change makes its record stale."""

    name: str
    what: str
    hours: float
    commands: tuple[str, ...]
    sources: tuple[str, ...]
    twins: tuple[tuple[str, str], ...] = field(default=())
    """Training parts: (card written under ``{out}``, the shipped twin's checkpoint name)."""

    @property
    def training(self) -> bool:
        return bool(self.twins)


E = "src/d2m2n/experiments/"
_E8 = (f"{E}e8.py", f"{E}e8_report.py", "src/d2m2n/agents/planning.py")


def _training_parts() -> list[Part]:
    """The VIN and memories of E3–E5, and the MAGAT recipes, from the shipped cards."""
    from d2m2n.checkpoints import SHIPPED, read_card
    from d2m2n.configs import command_line
    from d2m2n.configs.train import TrainMAGATConfig, TrainMemoryConfig, TrainVINConfig
    from d2m2n.experiments.recipes import SHIPPED_RUNS
    from d2m2n.experiments.reproduce import by_steps, model_jobs

    def model(folder: str, kind: str, source: Path) -> tuple[str, tuple[str, str]]:
        cls = TrainVINConfig if kind == "vin" else TrainMemoryConfig
        cfg = cls(**by_steps(read_card(source)))
        cmd = command_line(f"d2m2n train {'vin' if kind == 'vin' else 'memory'}", cfg)
        return f"{cmd} --out {{out}}/{folder} --resume", (f"{folder}/{kind}.json", source.stem)

    jobs = {key: model(folder, kind, src) for key, kind, folder, src in model_jobs("default")}

    def magat(names) -> tuple[tuple[str, ...], tuple[tuple[str, str], ...]]:
        cmds = tuple(
            command_line("d2m2n train magat", TrainMAGATConfig(**SHIPPED_RUNS[n]))
            + f" --out {{out}}/{n} --resume"
            for n in names
        )
        return cmds, tuple((f"{n}/magat.json", n) for n in names)

    trainers = ("src/d2m2n/train/", "src/d2m2n/models/")
    ego = [n for n in SHIPPED_RUNS if n.startswith("magat-ego")]
    simple = [n for n in SHIPPED_RUNS if "full-simple" in n]
    complex_ = [n for n in SHIPPED_RUNS if "full-complex" in n and not n.endswith("24")]
    out = [
        Part(
            "models",
            "E3–E5's VIN and the paper's H=32 memory",
            1.3,
            (jobs["vin"][0], jobs["paper"][0]),
            (*trainers, "src/d2m2n/maps/"),
            (jobs["vin"][1], jobs["paper"][1]),
        ),
        Part(
            "memory-default",
            "E3–E5's default memory (H=128, max aggregator)",
            2.3,
            (jobs["memory"][0],),
            (*trainers, "src/d2m2n/maps/"),
            (jobs["memory"][1],),
        ),
    ]
    for name, what, hours, names in (
        ("magat-ego", "the six ego-centric MAGATs of E3–E5 (F5–F15)", 1.6, ego),
        ("magat-full-simple", "the whole-map MAGATs on SIMPLE 12–24 (E2)", 1.3, simple),
        ("magat-full-complex", "the whole-map MAGATs on COMPLEX 12–20 (E2)", 1.3, complex_),
        ("magat-full-complex-24", "the whole-map MAGAT on COMPLEX 24 (E2)", 1.9, ["magat-full-complex-24"]),
    ):  # fmt: skip
        cmds, twins = magat(names)
        out.append(Part(name, what, hours, cmds, (*trainers, f"{E}recipes.py"), twins))
    assert all(Path(SHIPPED / f"{n}.json").is_file() for p in out for _, n in p.twins)
    return out


def _experiment_parts() -> list[Part]:
    styles = ("project", "authors")
    e3_e5 = tuple(
        f"d2m2n experiment {e} --style {s} --out {{out}}/{e}-{s}"
        for s in styles
        for e in ("e3", "e4", "e5")
    )
    e8 = "d2m2n experiment e8 --out {out}"
    # the rows docs/pogema.md reports at every count (the two views and ranges of the default
    # grid are its own measurements, hours more)
    pogema = "d2m2n experiment pogema --agents expert,d2m2n,d2m2n-own,oracle --fovs 11 --ranges 8 --out {out}"
    return [
        Part(
            "e1",
            "E1: the memory's reconstruction (walks and the paper's windows)",
            1.5,
            ("d2m2n experiment e1 --out {out}/e1", "d2m2n experiment e1 --protocol windows --out {out}/e1-windows"),
            (f"{E}e1.py", "src/d2m2n/train/memory.py", "src/d2m2n/models/memory.py"),
        ),  # fmt: skip
        Part("e2", "E2: the single-robot table", 1.5, ("d2m2n experiment e2 --out {out}",), (f"{E}e2.py", f"{E}e2_report.py")),
        Part("e3-e5", "E3–E5 on both floorplan styles, 500 episodes a point", 1.8, e3_e5, (f"{E}e3_e5.py", f"{E}e3_e5_report.py")),
        Part("e6-e7", "E6 and E7", 0.01, ("d2m2n experiment e6 --out {out}/e6", "d2m2n experiment e7 --out {out}/e7"), (f"{E}e6.py", f"{E}e7.py")),
        Part("e8-small", "E8 at 16×16 and 32×32", 0.8, (f"{e8} --sizes 16,32",), _E8),
        Part("e8-64-complex-a", "E8 at 64×64, COMPLEX, 4–16 robots", 0.6, (f"{e8} --sizes 64 --families complex --teams 4,8,16",), _E8),
        Part("e8-64-complex-b", "E8 at 64×64, COMPLEX, 32 robots", 2.0, (f"{e8} --sizes 64 --families complex --teams 32",), _E8),
        Part("e8-64-mapf-a", "E8 at 64×64, MAPF maps, 4–16 robots", 0.4, (f"{e8} --sizes 64 --families mapf --teams 4,8,16",), _E8),
        Part("e8-64-mapf-b", "E8 at 64×64, MAPF maps, 32 robots", 0.5, (f"{e8} --sizes 64 --families mapf --teams 32",), _E8),
        Part("mapf", "the MAPF-benchmark sweep", 0.6, ("d2m2n experiment mapf --out {out}",), (f"{E}mapf.py", "src/d2m2n/world/search.py", "src/d2m2n/world/component_search.py", "src/d2m2n/world/lns.py", "src/d2m2n/agents/d2m2n.py")),
        Part("pogema-mazes", "POGEMA Mazes, map known and unknown, refereed", 2.5, (f"{pogema} --suites mazes",), (f"{E}pogema.py", "src/d2m2n/world/search.py", "src/d2m2n/world/component_search.py", "src/d2m2n/world/lns.py", "src/d2m2n/agents/d2m2n.py")),
        Part("pogema-random", "POGEMA Random, map known and unknown, refereed", 2.5, (f"{pogema} --suites random",), (f"{E}pogema.py", "src/d2m2n/world/search.py", "src/d2m2n/world/component_search.py", "src/d2m2n/world/lns.py", "src/d2m2n/agents/d2m2n.py")),
    ]  # fmt: skip


def parts() -> tuple[Part, ...]:
    """Every part, trainings first."""
    return (*_training_parts(), *_experiment_parts())


def by_name(name: str) -> Part:
    """The part ``name``; one line naming them otherwise."""
    known = {p.name: p for p in parts()}
    if name not in known:
        raise D2M2NError(f"unknown part {name!r}; choose one of {', '.join(known)}")
    return known[name]


def listing() -> str:
    """``reproduce --list``: a line a part, with its estimated hours on two cores."""
    rows = [f"{p.name:24s} {p.hours:4.1f} h  {p.what}" for p in parts()]
    total = sum(p.hours for p in parts())
    return "\n".join([*rows, f"{'in all':24s} {total:4.1f} h  (estimated, 2 cores)"])


def commands(part: Part, out: Path) -> list[list[str]]:
    """The part's commands as argument lists (without the ``d2m2n`` word), into ``out``."""
    return [shlex.split(c.format(out=out))[1:] for c in part.commands]


def _run_command(args: list[str], threads: int | None = None) -> int:
    """``d2m2n ARGS`` in a process of its own (its output shown; ``threads``: torch's), an error
    if it fails."""
    import os

    env = os.environ | ({"OMP_NUM_THREADS": str(threads)} if threads else {})
    rc = subprocess.run([sys.executable, "-m", "d2m2n", *args], env=env).returncode
    if rc != 0:
        raise D2M2NError(f"`d2m2n {shlex.join(args)}` exited {rc}")
    return rc


def run_part(
    part: Part, out: Path, records: Path, workers: int | None = None, repo: Path = ROOT
) -> Path:
    """Run ``part`` into ``out`` and write its record under ``records``; returns the record's
    folder. A training part runs its commands two at a time (one thread each), an experiment
    part one after another (each spreads its own tasks over the cores)."""
    from d2m2n.sweep import SweepFailed, Task, run_tasks

    out.mkdir(parents=True, exist_ok=True)
    t0, started = time.perf_counter(), time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())
    argv = commands(part, out)
    if part.training:
        kw = {"threads": 1}
        tasks = [
            Task(f"{part.name}/{i}", _run_command, {"args": a, **kw}) for i, a in enumerate(argv)
        ]
        sweep = run_tasks(tasks, workers or 2, desc=part.name)
        if sweep.failures:
            raise SweepFailed(sweep.failures)
    else:
        for a in argv:
            _run_command(a)
    return write_record(part, out, records, started, time.perf_counter() - t0, repo)


def _git(*args: str, cwd: Path = ROOT) -> str | None:
    try:
        res = subprocess.run(["git", *args], cwd=cwd, capture_output=True, text=True, timeout=30)
    except (OSError, subprocess.TimeoutExpired):
        return None
    return res.stdout.strip() if res.returncode == 0 else None


def _twins(part: Part, out: Path) -> list[dict]:
    """Each retrained model's held-out metrics beside its shipped twin's."""
    from d2m2n.checkpoints import SHIPPED

    rows = []
    for card, twin in part.twins:
        mine = json.loads((out / card).read_text()).get("metrics", {})
        theirs = json.loads((SHIPPED / f"{twin}.json").read_text()).get("metrics", {})
        keys = [
            k for k in theirs if isinstance(theirs[k], float) and isinstance(mine.get(k), float)
        ]
        rows.append(
            {
                "model": twin,
                "retrained": {k: mine[k] for k in keys},
                "twin": {k: theirs[k] for k in keys},
            }
        )
    return rows  # fmt: skip


def write_record(
    part: Part, out: Path, records: Path, started: str, seconds: float, repo: Path = ROOT
) -> Path:
    """The record of a finished part: its files, ``record.json`` and ``record.md``."""
    from d2m2n import __version__
    from d2m2n.checkpoints import machine

    dest = records / part.name
    if dest.exists():
        shutil.rmtree(dest)
    dest.mkdir(parents=True)
    files = sorted(
        (f for f in out.rglob("*") if f.suffix in (".json", ".md", ".png") and f.is_file()
         and "tasks" not in f.relative_to(out).parts and f.stat().st_size < RECORD_BYTES // 4),
        key=lambda f: (f.suffix == ".png", f.stat().st_size),
    )  # fmt: skip
    kept, used = [], 0
    for f in files:
        if part.training and f.suffix == ".json" and f.name not in CARDS:
            continue  # a training part keeps its models' cards, not their histories
        if used + f.stat().st_size > RECORD_BYTES:
            continue
        name = "__".join(f.relative_to(out).parts)
        shutil.copyfile(f, dest / name)
        kept.append(name)
        used += f.stat().st_size
    record = {
        "part": part.name,
        "what": part.what,
        "commands": [c.format(out=out) for c in part.commands],
        "commit": _git("rev-parse", "HEAD", cwd=repo),
        "dirty": bool(_git("status", "--porcelain", "--untracked-files=no", cwd=repo)),
        "started": started,
        "wall_seconds": round(seconds, 1),
        "machine": machine() | {"cores": _cores()},
        "version": __version__,
        "files": kept,
        "twins": _twins(part, out) if part.training else [],
    }
    atomic_write_json(dest / "record.json", record)
    return dest


def _cores() -> int:
    import os

    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()


def status(part: Part, records: Path, repo: Path = ROOT) -> tuple[str, dict | None, list[str]]:
    """``done``, ``stale`` (with the commits since its run that touched its sources) or
    ``not run``, and its record."""
    path = records / part.name / "record.json"
    if not path.is_file():
        return "not run", None, []
    rec = json.loads(path.read_text())
    if not rec.get("commit"):
        return "done", rec, []
    since = _git("log", "--format=%h", f"{rec['commit']}..HEAD", "--", *part.sources, cwd=repo)
    changed = since.split() if since else []
    return ("stale" if changed else "done"), rec, changed


HEADER = """# The full reproduction, in parts

Assembled by `d2m2n reproduce --assemble` from the records under `docs/full-reproduction/`
(each written by `d2m2n reproduce --part NAME --out DIR`; `d2m2n reproduce --list` names the
parts). A part is **done** when its record is there and none of the code it depends on changed
since the commit it ran at, **stale** when some did (the commits are named), **not run**
otherwise. Experiment parts run on the shipped checkpoints at full size; training parts retrain
the shipped models by the commands on their cards and compare them with their twins. Earlier
attempts at the whole run in one go, and what they found: [history](full-reproduction/history.md).
"""


def assemble(
    records: Path, page: Path, repo: Path = ROOT, every: tuple[Part, ...] | None = None
) -> str:
    """Write ``page`` from the records under ``records``; returns its text."""
    every = parts() if every is None else every
    rows, bodies = [], []
    rel = Path(records.name)
    for p in every:
        state, rec, changed = status(p, records, repo)
        if rec is None:
            rows.append(f"| {p.name} | {p.what} | {p.hours:g} | not run | | | |")
            continue
        note = f"stale: {', '.join(changed)}" if changed else "done"
        m = rec["machine"]
        sec = rec["wall_seconds"]
        wall = f"{sec / 3600:.2f} h" if sec >= 360 else f"{sec:.0f} s"
        rows.append(
            f"| {p.name} | {p.what} | {p.hours:g} | {note} | `{(rec['commit'] or '?')[:10]}` | {wall} | {m.get('cores')} cores, {m.get('threads')} threads |"
        )
        bodies += [f"## {p.name}: {p.what}", "", "```bash", *rec["commands"], "```", ""]
        verdict = records / p.name / VERDICT
        if verdict.is_file():  # written by whoever ran it: the part against the quick run
            bodies += [verdict.read_text().strip(), ""]
        for t in rec.get("twins", []):
            pairs = ", ".join(
                f"{k} {t['retrained'][k]:.4f} (twin {t['twin'][k]:.4f})" for k in t["twin"]
            )
            bodies.append(f"- {t['model']}: {pairs}")
        for name in rec["files"]:
            f = records / p.name / name
            if name.endswith(".md"):
                bodies += ["", f.read_text().strip(), ""]
            elif name.endswith(".png"):
                bodies += ["", f"![{name}]({rel / p.name / name})", ""]
    table = ["| part | what | estimated h (2 cores) | status | commit | wall time | machine |", "|---|---|---|---|---|---|---|", *rows]  # fmt: skip
    text = "\n".join([HEADER, *table, "", *bodies]).rstrip() + "\n"
    atomic_write_bytes(page, text.encode())
    return text


def command(cfg: ReproduceConfig, out: Path, **sweep) -> str:
    """``d2m2n reproduce``: ``--list``, ``--part NAME``, ``--assemble``; else the whole run
    (:func:`d2m2n.experiments.reproduce.command`)."""
    from d2m2n.experiments import reproduce

    if not (cfg.list_parts or cfg.part or cfg.assemble):
        return reproduce.command(cfg, out, **sweep)
    records, lines = Path(cfg.records), []
    part = by_name(cfg.part) if cfg.part else None  # a wrong name fails before any work
    if cfg.list_parts:
        lines.append(listing())
    if part is not None:
        dest = run_part(part, out / part.name, records, sweep.get("workers"))
        lines.append(f"part {part.name} done: its record is {dest}")
    if cfg.assemble:
        page = records.parent / f"{records.name}.md"
        assemble(records, page)
        lines.append(f"wrote {page}")
    return "\n".join(lines)
