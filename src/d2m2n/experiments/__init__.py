"""The experiments: one module each (its config, the tasks it plans, how one task runs, the
tables and the figure it writes), and what they share: the interface ``d2m2n reproduce`` runs
them through (:class:`Experiment`, :class:`RunSettings`) and how a result is saved."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from d2m2n.sweep import Plan, Task


def save_result(
    out: Path, name: str, result: dict, table: Callable[[dict], str], plot: Callable | None
) -> dict:
    """Write ``out/name.json``, ``out/name.md`` (``table(result)``) and, with ``plot``,
    ``out/name.png``; returns ``result``."""
    from d2m2n.io import atomic_write_bytes, atomic_write_json

    out.mkdir(parents=True, exist_ok=True)
    atomic_write_json(out / f"{name}.json", result)
    atomic_write_bytes(out / f"{name}.md", table(result).encode())
    if plot is not None:
        plot(out / f"{name}.png", result)
    return result


def table_start(caption: str, head: str) -> list[str]:
    """A Markdown table's first lines: its caption, a blank line, the header row ``head`` and
    the rule under it."""
    return [caption, "", head, "|" + "---|" * (head.count("|") - 1)]


@dataclass(frozen=True)
class RunSettings:
    """What ``d2m2n reproduce`` hands every experiment it plans."""

    quick: bool
    """The quick run: shipped checkpoints, small samples."""
    episodes: int
    """Episodes a multi-robot point."""
    command: str = ""
    """The command that resumes the run (what a task that did not finish names)."""
    device: str = "cpu"
    """Where the full run trains."""
    magat_dir: Path | None = None
    """The full run's retrained MAGATs (``None``: the shipped ones)."""
    models: dict[str, str] | None = None
    """E3–E5's VIN and memories (``{"vin", "memory", "paper"}``; ``None``: the shipped ones)."""
    e1_budget: float | None = None
    """Seconds of training per E1 memory in the full run (``None``: E1's own default)."""
    e1_steps: int | None = None
    """Optimizer steps per E1 memory instead of the budget."""


def _no_rows(results: dict) -> list[str]:
    return []


@dataclass(frozen=True)
class Experiment:
    """One experiment module's part in ``d2m2n reproduce``: declared in the module as
    ``EXPERIMENT``, listed in :mod:`d2m2n.experiments.registry`."""

    names: tuple[str, ...]
    """The results it makes, each in its folder of the run (``out/NAME/NAME.json``)."""
    plan: Callable[[str, Path, RunSettings], Plan]
    """The tasks of one of its results, into that result's folder."""
    report: Callable[[dict, bool, dict], list[str]]
    """Its section of ``report.md``, from the run's results by name, whether the run was quick
    and what did not finish (name -> why)."""
    headline: Callable[[dict], list[str]] = _no_rows
    """Its rows of ``headline.md``, from the run's results by name."""
    quick_leaves_out: tuple[str, ...] = ()
    """Results the quick run does not make."""
    beyond: bool = False
    """Beyond the paper's scale: ``--skip-e8`` leaves it out."""
    uses: frozenset[str] = frozenset()
    """The full run's retrained models it evaluates: ``"d2m2n"`` (E3–E5's VIN and memories)
    and ``"magat"``; without any, its tasks run beside the trainings."""


def section(title: str, name: str, results: dict, missing: dict, body) -> list[str]:
    """A report section: its heading, then ``body(results[name])``, or why it is missing."""
    lines = [f"## {title}", ""]
    if name in results:
        return lines + body(results[name])
    return lines + [f"Missing: {missing.get(name, 'not run')}.", ""]


def one_task(name: str, fn: Callable, out: Path, run: RunSettings) -> Plan:
    """The plan of an experiment that is one task, ``fn(out=out)``, its result what it returns."""
    task = Task(name, fn, {"out": out}, command=run.command, cost=1, writes=True)
    return Plan(name.upper(), [task], lambda results: results[name])


def one_section(title: str, name: str, body: Callable[[dict], list[str]]):
    """The report of an experiment with one result: :func:`section` of ``body``."""
    return lambda results, quick, missing: section(title, name, results, missing, body)
