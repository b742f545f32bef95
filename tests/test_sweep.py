"""The sweep runner: one process, the local pool and a 2-CPU local Ray cluster agree; a killed
task is retried and resumes; a task that keeps dying is reported with its command; kept
results are reused."""

from __future__ import annotations

import json
import sys

import pytest
import sweep_tasks as st

from d2m2n.errors import D2M2NError
from d2m2n.sweep import Task, _ray_task, check_ray, run_tasks


def squares(tmp_path, n=4):
    return [
        Task(f"k{i}", st.square, {"x": i}, command=f"resume {i}", result=tmp_path / f"k{i}.json")
        for i in range(n)
    ]


def values(sweep):
    return {k: {a: b for a, b in v.items() if a != "pid"} for k, v in sweep.results.items()}


@pytest.mark.slow
def test_pool_matches_one_process_and_resumes(tmp_path):
    one = run_tasks(squares(tmp_path / "one"), workers=1, progress=False)
    seen = []
    pool = run_tasks(
        squares(tmp_path / "pool"), workers=2, progress=False, on_result=lambda k, r: seen.append(k)
    )
    assert values(one) == values(pool) == {f"k{i}": {"x": i, "square": i * i} for i in range(4)}
    assert sorted(seen) == [f"k{i}" for i in range(4)] and not pool.failures
    assert len({r["pid"] for r in pool.results.values()}) == 2  # two worker processes ran them
    stored = json.loads((tmp_path / "pool" / "k3.json").read_text())
    assert stored["kwargs"] == {"x": 3} and stored["result"]["square"] == 9
    assert 0 <= stored["seconds"] < 60
    # a rerun reuses every kept result: these tasks would fail if they ran
    again = [Task(t.key, st.fail, t.kwargs, result=t.result) for t in squares(tmp_path / "pool")]
    assert values(run_tasks(again, workers=2, progress=False)) == values(pool)
    # other arguments: the kept result is not theirs, the task runs
    other = run_tasks([Task("k3", st.square, {"x": 5}, result=tmp_path / "pool" / "k3.json")])
    assert other.results["k3"]["square"] == 25


def test_errors_are_reported_and_the_rest_goes_on(tmp_path):
    tasks = squares(tmp_path)[:2] + [Task("bad", st.fail, {"x": 7}, command="resume bad")]
    for workers in (1, 2):
        sweep = run_tasks(tasks, workers=workers, progress=False)
        assert sorted(sweep.results) == ["k0", "k1"] and sweep.missing(["k0", "bad"]) == ["bad"]
        (f,) = sweep.failures
        assert f.key == "bad" and f.command == "resume bad" and "task 7 broke" in f.reason


@pytest.mark.slow
def test_a_killed_task_is_retried_and_resumes(tmp_path):
    tasks = squares(tmp_path)[:3] + [
        Task(
            "slow",
            st.killed_once,
            {"marker": str(tmp_path / "m"), "progress": str(tmp_path / "p"), "x": 3},
        )
    ]
    sweep = run_tasks(tasks, workers=2, progress=False)
    assert not sweep.failures
    assert sweep.results["slow"] == {"x": 3, "value": 33, "resumed": True}
    assert (tmp_path / "m").read_text() == "killed"  # it did die once


@pytest.mark.slow
def test_a_task_that_keeps_dying_is_reported_with_its_command(tmp_path):
    tasks = squares(tmp_path)[:2] + [Task("dies", st.always_killed, {"x": 1}, command="redo it")]
    sweep = run_tasks(tasks, workers=2, progress=False)
    assert sorted(sweep.results) == ["k0", "k1"]
    (f,) = sweep.failures
    assert (
        f.key == "dies" and f.command == "redo it" and "died" in f.reason and "2 times" in f.reason
    )


def test_user_mistakes_stop_the_sweep(tmp_path, monkeypatch):
    def mistake(x):
        raise D2M2NError("bad map")

    with pytest.raises(D2M2NError, match="bad map"):
        run_tasks([Task("a", mistake, {"x": 1})], progress=False)
    monkeypatch.setitem(sys.modules, "ray", None)  # Ray not installed
    with pytest.raises(D2M2NError, match=r"d2m2n\[cluster\]"):
        check_ray("local")
    check_ray(None)


def test_files_come_back_without_shared_storage(tmp_path):
    """A worker that cannot see the driver's folder writes into scratch and returns the files."""
    status, value, _, files = _ray_task(
        st.writes_files, {"out": str(tmp_path / "driver"), "x": 4}, str(tmp_path / "no-marker")
    )
    assert (status, value, files) == ("ok", {"x": 4}, {"f4.txt": b"file 4"})
    assert not (tmp_path / "driver").exists()
    (tmp_path / "marker").write_text("")
    status, _, _, files = _ray_task(
        st.writes_files, {"out": str(tmp_path / "driver"), "x": 5}, str(tmp_path / "marker")
    )
    assert status == "ok" and files == {} and (tmp_path / "driver" / "f5.txt").is_file()


@pytest.mark.slow
def test_ray_local_cluster(tmp_path):
    """A 2-CPU embedded Ray cluster: the results of one process, a killed task retried and
    resumed, files written into the shared folder."""
    ray = pytest.importorskip("ray")
    pytest.importorskip("ray.cloudpickle").register_pickle_by_value(st)  # tasks go by value
    one = run_tasks(squares(tmp_path / "one"), progress=False)
    tasks = squares(tmp_path / "ray") + [
        Task(
            "slow",
            st.killed_once,
            {"marker": str(tmp_path / "m"), "progress": str(tmp_path / "p"), "x": 3},
        ),
        Task("files", st.writes_files, {"out": str(tmp_path / "out"), "x": 2}, writes=True),
        Task("dies", st.always_killed, {"x": 1}, command="redo it"),
    ]
    sweep = run_tasks(tasks, workers=2, ray="local", progress=False)
    assert not ray.is_initialized()  # the embedded cluster is shut down after the sweep
    assert values(sweep) == values(one) | {
        "slow": {"x": 3, "value": 33, "resumed": True},
        "files": {"x": 2},
    }
    assert (tmp_path / "out" / "f2.txt").read_text() == "file 2"
    assert not list((tmp_path / "out").glob(".d2m2n-shared-*"))  # markers removed
    (f,) = sweep.failures
    assert f.key == "dies" and f.command == "redo it"


CHURN = """
import gc, os
import numpy as np
from d2m2n.sweep import call

def rss_mb():
    return int(open("/proc/self/statm").read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2**20

CACHE = []  # what outlives a task in a worker (caches, modules): here 1 block in 100

def churn():
    a = np.ones(2**20)  # an 8 MB block freed raises glibc's threshold for mmap
    del a
    xs = [np.ones(6000) for _ in range(6000)]  # 48 KB each: about 290 MB on the heap
    CACHE.extend(xs[::100])
    del xs
    gc.collect()
    return rss_mb()

status, held, _ = call(churn, {})
print(status, held, rss_mb())
"""


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc's heap")
def test_a_finished_task_hands_its_freed_heap_back():
    """A sweep worker lives through many tasks: what one task freed goes back to the system
    when it ends, not kept by the allocator for the worker's life."""
    import subprocess

    r = subprocess.run([sys.executable, "-c", CHURN], capture_output=True, text=True, timeout=60)
    status, held, after = r.stdout.split()
    assert status == "ok", r.stderr[-2000:]
    assert float(held) - float(after) > 100, (held, after)  # MB the task's end gave back
