"""Independent tasks side by side: in this process, in local worker processes, or on Ray.

An experiment point or a training recipe is a :class:`Task`: a module-level function, its keyword
arguments, the command that resumes it, and where its result is kept. :func:`run_tasks` runs a
list of them on one of three backends, all giving the same results (every task's seeds are its
own):

- one process (``workers=1``): the tasks one after another here — the plain reference;
- a local pool (``workers=N``): ``N`` worker processes of the standard library's
  ``multiprocessing`` (spawned), each on ``cores // N`` torch threads;
- Ray (``ray="local"`` for an embedded cluster of ``workers`` CPUs, ``"auto"`` or an address for
  a running one; ``pip install d2m2n[cluster]``): one CPU a task.

A task's result (JSON) is written atomically to its ``result`` file by the driver as it arrives;
a rerun with the same arguments reuses it, so an interrupted sweep resumes where it stopped. A
task whose worker dies (killed, out of memory, node lost) is retried ``retries`` times, then
reported with its command; an exception raised by a task is reported at once (its seeds are
fixed: a retry would raise it again), a :class:`~d2m2n.errors.D2M2NError` (a user mistake) is
raised to the caller. The rest of the sweep goes on. On Ray without shared storage (the driver's
``--out`` not visible to a worker), a task that writes files into its ``out`` argument runs into
a scratch folder there and its files come back to the driver.
"""

from __future__ import annotations

import json
import os
import tempfile
import traceback
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from d2m2n.configs import option
from d2m2n.errors import D2M2NError
from d2m2n.io import atomic_write_bytes, atomic_write_json

RETRIES = 1
"""How many times a task whose worker died is run again before it is reported."""


@dataclass(frozen=True)
class SweepConfig:
    """Where a command's tasks run (``--workers``, ``--ray``)."""

    workers: int | None = option(
        None,
        "Tasks (experiment points, trainings) side by side in local processes, each on cores/N "
        "threads (default: one per core; 1: one after another in this process).",
    )
    ray: str | None = option(
        None,
        "Run the tasks on Ray (pip install 'd2m2n\\[cluster]'): 'local' starts an embedded "
        "cluster of --workers CPUs, 'auto' joins one started with 'ray start', or host:port. One "
        "CPU a task; see docs/cluster.md.",
        "--ray",
    )

    def check(self) -> None:
        if self.workers is not None and self.workers < 1:
            raise D2M2NError(f"--workers must be at least 1, got {self.workers}")
        check_ray(self.ray)

    def options(self) -> dict:
        """``workers`` (default: the cores) and ``ray``, as :func:`run_plan` takes them."""
        return {"workers": self.workers or os.cpu_count() or 1, "ray": self.ray}


@dataclass(frozen=True)
class Task:
    """One unit of a sweep: ``fn(**kwargs)`` returns a JSON-able result.

    ``command`` resumes it (reported when it fails); ``result`` is the JSON file the driver
    keeps the result in (``None``: not kept); ``cost`` orders the sweep, the dearest first;
    ``writes``: the task writes files into ``kwargs["out"]`` (a training run, a figure)."""

    key: str
    fn: Callable[..., Any]
    kwargs: dict = field(default_factory=dict)
    command: str = ""
    result: Path | None = None
    cost: float = 1.0
    writes: bool = False


@dataclass(frozen=True)
class Failure:
    """A task that did not finish: its key, the command that resumes it, and why."""

    key: str
    command: str
    reason: str

    def line(self) -> str:
        return f"{self.key}: {self.reason} (resume: {self.command})"


@dataclass
class Sweep:
    """What :func:`run_tasks` returns: results by task key, and the tasks that failed."""

    results: dict[str, Any]
    failures: list[Failure]

    def missing(self, keys: Sequence[str]) -> list[str]:
        return [k for k in keys if k not in self.results]


def signature(kwargs: dict) -> Any:
    """``kwargs`` as JSON (paths as text): what a kept result must have been made with."""
    return json.loads(json.dumps(kwargs, default=str, sort_keys=True))


def kept(task: Task) -> Any | None:
    """The result a previous run kept for ``task`` with the same arguments, else ``None``."""
    if task.result is None or not Path(task.result).is_file():
        return None
    try:
        stored = json.loads(Path(task.result).read_text())
    except (OSError, ValueError):
        return None
    return stored["result"] if stored.get("kwargs") == signature(task.kwargs) else None


def run_tasks(
    tasks: Sequence[Task],
    workers: int = 1,
    ray: str | None = None,
    retries: int = RETRIES,
    progress: bool = True,
    desc: str = "tasks",
    on_result: Callable[[str, Any], None] | None = None,
) -> Sweep:
    """Run ``tasks`` (see the module docstring); ``on_result(key, result)`` is called in this
    process as each one arrives, kept ones first, in the order given."""
    from tqdm import tqdm

    keys = [t.key for t in tasks]
    if len(set(keys)) != len(keys):
        raise ValueError("task keys must be unique")
    sweep = Sweep({}, [])
    todo = []
    for t in tasks:
        r = kept(t)
        if r is None:
            todo.append(t)
        else:
            sweep.results[t.key] = r
            if on_result:
                on_result(t.key, r)
    todo.sort(key=lambda t: -t.cost)  # the longest first: the last to finish starts early
    bar = tqdm(total=len(tasks), initial=len(tasks) - len(todo), desc=desc, disable=not progress)

    def done(task: Task, status: str, value: Any, seconds: float | None = None) -> None:
        if status == "user":
            raise D2M2NError(value)
        if status != "ok":
            sweep.failures.append(Failure(task.key, task.command, value))
            bar.write(f"failed: {sweep.failures[-1].line()}")
        else:
            if task.result is not None:
                atomic_write_json(
                    task.result,
                    {
                        "key": task.key,
                        "kwargs": signature(task.kwargs),
                        "seconds": seconds,  # the task's own wall time, where it ran
                        "result": value,
                    },
                )
            sweep.results[task.key] = value
            if on_result:
                on_result(task.key, value)
        bar.update()

    try:
        if ray is not None:
            _run_ray(todo, ray, workers, retries, done)
        elif workers <= 1 or len(todo) <= 1:
            for t in todo:
                done(t, *call(t.fn, t.kwargs))
        else:
            _run_pool(todo, min(workers, len(todo)), retries, done)
    finally:
        bar.close()
    return sweep


def call(fn: Callable[..., Any], kwargs: dict) -> tuple[str, Any, float]:
    """``fn(**kwargs)`` as ``("ok", result, seconds)``, ``("user", message, seconds)`` for a
    user mistake, or ``("error", traceback, seconds)``."""
    import time

    t0 = time.perf_counter()
    try:
        out = "ok", fn(**kwargs)
    except D2M2NError as e:
        out = "user", str(e)
    except Exception:
        out = "error", _last_lines(traceback.format_exc())
    seconds = time.perf_counter() - t0
    release_memory()
    return *out, seconds


def release_memory() -> None:
    """Hand the heap a finished task freed back to the system. glibc keeps freed mid-size
    blocks for later allocations: a long-lived worker held 5–6 GB after the full
    reproduction's MAGAT trainings, twice that for two, on a 24 GB machine. No-op elsewhere."""
    import ctypes
    import gc

    gc.collect()
    try:
        ctypes.CDLL("libc.so.6").malloc_trim(0)
    except (OSError, AttributeError):  # not glibc
        pass


def _last_lines(tb: str, n: int = 3) -> str:
    lines = [x.strip() for x in tb.strip().splitlines() if x.strip()]
    return " | ".join(lines[-n:])


def threads_per_task(workers: int) -> int:
    """Torch threads for each of ``workers`` tasks running side by side on this machine."""
    return max(1, (os.cpu_count() or 1) // max(1, workers))


# -- the local pool -----------------------------------------------------------------------------


def _pool_worker(conn, threads: int) -> None:
    """A worker process: runs the tasks the driver sends until it sends ``None``; exits as soon
    as the driver is gone (killed), even in the middle of a task."""
    import threading
    import time

    import torch

    parent = os.getppid()

    def watch() -> None:
        while os.getppid() == parent:
            time.sleep(1.0)
        os._exit(1)

    threading.Thread(target=watch, daemon=True).start()
    torch.set_num_threads(threads)
    while True:
        msg = conn.recv()
        if msg is None:
            return
        fn, kwargs = msg
        conn.send(call(fn, kwargs))


def _run_pool(todo: list[Task], workers: int, retries: int, done) -> None:
    """``workers`` long-lived processes; a worker that dies takes only its own task with it."""
    import multiprocessing as mp
    from collections import deque
    from multiprocessing.connection import wait

    ctx = mp.get_context("spawn")
    threads = threads_per_task(workers)
    queue = deque(todo)
    tries: dict[str, int] = {}
    busy: dict[Any, tuple[Any, Task | None]] = {}  # connection -> (process, its task)

    def start() -> Any:
        here, there = ctx.Pipe()
        p = ctx.Process(target=_pool_worker, args=(there, threads), daemon=True)
        p.start()
        there.close()
        busy[here] = (p, None)
        return here

    def give(conn) -> None:
        task = queue.popleft()
        tries[task.key] = tries.get(task.key, 0) + 1
        conn.send((task.fn, task.kwargs))
        busy[conn] = (busy[conn][0], task)

    try:
        for _ in range(workers):
            give(start())
            if not queue:
                break
        while any(task is not None for _, task in busy.values()):
            for conn in wait([c for c, (_, t) in busy.items() if t is not None]):
                proc, task = busy[conn]
                try:
                    status, value, seconds = conn.recv()
                except (EOFError, OSError):  # the worker died with the task
                    proc.join()
                    del busy[conn]
                    conn.close()
                    if tries[task.key] <= retries:
                        queue.appendleft(task)
                    else:
                        why = f"its worker died (exit code {proc.exitcode}) {tries[task.key]} times"
                        done(task, "died", why)
                    if queue:
                        give(start())
                    continue
                busy[conn] = (proc, None)
                done(task, status, value, seconds)
                if queue:
                    give(conn)
    finally:
        for conn in busy:
            try:
                conn.send(None)
            except OSError:
                pass
        for conn, (proc, _) in busy.items():
            proc.join(timeout=5)
            if proc.is_alive():
                proc.terminate()
            conn.close()


# -- Ray ----------------------------------------------------------------------------------------


def _import_ray():
    try:
        import ray
    except ImportError:
        raise D2M2NError(
            "--ray needs Ray, an optional extra: pip install 'd2m2n[cluster]'"
        ) from None
    return ray


def check_ray(address: str | None) -> None:
    """Fail now, with one line, if ``--ray`` was given and Ray is not installed."""
    if address is not None:
        if not address:
            raise D2M2NError("--ray needs local, auto or a cluster address (host:port)")
        _import_ray()


def _ray_task(
    fn: Callable[..., Any], kwargs: dict, marker: str | None, cwd: str | None = None
) -> tuple[str, Any, float, dict]:
    """Runs on a Ray worker: one thread, in the driver's working folder ``cwd`` where this node
    has it (relative paths then mean what they meant to the driver); with ``marker`` (a file in
    the driver's ``out``) not visible here, the task writes into a scratch folder whose files go
    back to the driver."""
    import torch

    torch.set_num_threads(1)
    if cwd is not None and Path(cwd).is_dir():
        os.chdir(cwd)
    if marker is None or Path(marker).is_file():
        return (*call(fn, kwargs), {})
    with tempfile.TemporaryDirectory(prefix="d2m2n-task-") as tmp:
        status, value, seconds = call(fn, {**kwargs, "out": Path(tmp)})
        files = {
            str(p.relative_to(tmp)): p.read_bytes() for p in Path(tmp).rglob("*") if p.is_file()
        }
    return status, value, seconds, files


def _run_ray(todo: list[Task], address: str, workers: int, retries: int, done) -> None:
    ray = _import_ray()
    started = not ray.is_initialized()
    if started:
        if address == "local":
            ray.init(num_cpus=max(1, workers), include_dashboard=False, log_to_driver=False)
        else:
            ray.init(address=address, log_to_driver=False)
    remote = ray.remote(num_cpus=1, max_retries=retries)(_ray_task)
    markers: list[Path] = []
    try:
        refs = {}
        for t in todo:
            marker = None
            if t.writes:  # shared storage: the worker sees this file in the driver's folder
                out = Path(t.kwargs["out"])
                out.mkdir(parents=True, exist_ok=True)
                fd, name = tempfile.mkstemp(prefix=".d2m2n-shared-", dir=out)
                os.close(fd)
                markers.append(Path(name))
                marker = str(Path(name).resolve())
            refs[remote.remote(t.fn, t.kwargs, marker, os.getcwd())] = t
        while refs:
            ready, _ = ray.wait(list(refs), num_returns=1)
            task = refs.pop(ready[0])
            try:
                status, value, seconds, files = ray.get(ready[0])
            except ray.exceptions.RayError as e:  # the worker or its node died, retries spent
                done(task, "died", f"{type(e).__name__} after {retries + 1} tries")
                continue
            for rel, data in files.items():
                atomic_write_bytes(Path(task.kwargs["out"]) / rel, data)
            done(task, status, value, seconds)
    finally:
        for m in markers:
            m.unlink(missing_ok=True)
        if started:
            ray.shutdown()


# -- experiments as sweeps ----------------------------------------------------------------------


class SweepFailed(RuntimeError):
    """Some tasks of a sweep did not finish (the others' results are kept for a rerun)."""

    def __init__(self, failures: list[Failure]):
        self.failures = failures
        super().__init__(
            f"{len(failures)} task(s) did not finish; rerun to resume: "
            + "; ".join(f.line() for f in failures)
        )


@dataclass
class Plan:
    """An experiment as a sweep: its tasks, and ``finish``, which turns every task's result
    (by key) into the experiment's result and writes its files (run in the driver)."""

    name: str
    tasks: list[Task]
    finish: Callable[[dict[str, Any]], dict]


def run_plan(plan: Plan, workers: int = 1, ray: str | None = None, progress: bool = True) -> dict:
    """Run one experiment's tasks and finish it; :class:`SweepFailed` if some did not finish."""
    sweep = run_tasks(plan.tasks, workers, ray, progress=progress, desc=plan.name)
    if sweep.failures:
        raise SweepFailed(sweep.failures)
    return plan.finish(sweep.results)
