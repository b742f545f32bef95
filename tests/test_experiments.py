import importlib.util
import json

import numpy as np
import pytest

from d2m2n.errors import D2M2NError
from d2m2n.experiments import e3_e5
from d2m2n.experiments.e2 import e2_table
from d2m2n.experiments.e3_e5_report import plot_multi
from d2m2n.sweep import Plan


@pytest.mark.slow
def test_e3_e4_e5_tiny(tmp_path):
    every = e3_e5.agents_to_run()
    assert "oracle" in every and "magat" in every and "d2m2n" in every and "expert" not in every
    # the memory agents run every point in the reproduce test; here the sweeps' structure
    agents = ["oracle", "magat"]
    r3 = e3_e5.run_e3(tmp_path, episodes=4, progress=False, agents=agents)
    assert [p["value"] for p in r3["sweeps"]["fov"]] == [5, 7, 9, 11, 13, 15]
    assert r3["agents"] == ["magat", "oracle"]  # in the agents' order
    sampled = [p for p in r3["sweeps"]["robots"] if "magat-sampled" in p["agents"]]
    assert [p["value"] for p in sampled] == [4]  # sampling reported once, at the defaults
    assert all("magat-sampled" not in p["agents"] for p in r3["sweeps"]["fov"])
    assert r3["sweeps"]["fov"][0]["agents"]["magat"]["parameters"] > 100_000
    r4 = e3_e5.run_e4(tmp_path, episodes=4, progress=False, agents=agents)
    assert len(r4["points"]) == 5
    r5 = e3_e5.run_e5(tmp_path, episodes=4, progress=False, agents=agents)
    assert len(r5["results"]["oracle"]["spl_per_goal"]) == 5
    for name in ("e3", "e4", "e5"):
        assert (tmp_path / f"{name}.png").stat().st_size > 10_000
        assert json.loads((tmp_path / f"{name}.json").read_text())["experiment"] == name.upper()


def test_plot_multi_draws_one_line_per_agent(tmp_path, monkeypatch):
    import matplotlib.pyplot as plt

    captured = {}
    real_close = plt.close

    def keep(fig):
        captured["fig"] = fig
        real_close(fig)

    monkeypatch.setattr(plt, "close", keep)
    res = {
        "experiment": "E4",
        "episodes_per_point": 1,
        "agents": ["oracle", "d2m2n"],
        "points": [
            {"value": v, "agents": {"oracle": {"spl": 0.5}, "d2m2n": {"spl": 0.4}}}
            for v in e3_e5.NOISE
        ],
        "paper": e3_e5.PAPER["E4"],
    }
    plot_multi(tmp_path / "e4.png", res)
    ax = captured["fig"].axes[0]
    assert len(ax.get_lines()) == 4  # two agents + two paper lines
    assert ax.get_xlabel().startswith("sensor noise") and ax.get_ylabel() == "SPL"


def _capture(monkeypatch):
    import matplotlib.pyplot as plt

    captured = {}
    real_close = plt.close

    def keep(fig):
        captured["fig"] = fig
        real_close(fig)

    monkeypatch.setattr(plt, "close", keep)
    return captured


def test_plot_e3_three_panels_one_line_per_agent_and_e5(tmp_path, monkeypatch):
    captured = _capture(monkeypatch)
    agents = ["d2m2n", "d2m2n-own", "magat", "oracle"]
    sweeps = {
        name: [
            {"value": v, "agents": {a: {"spl": 0.1 * i} for i, a in enumerate(agents)}}
            for v in values
        ]
        for name, values in e3_e5.SWEEPS.items()
    }
    res = {
        "experiment": "E3",
        "episodes_per_point": 1,
        "defaults": e3_e5.DEFAULTS,
        "agents": agents,
        "sweeps": sweeps,
        "paper": e3_e5.PAPER["E3_defaults"],
    }
    plot_multi(tmp_path / "e3.png", res)
    axes = captured["fig"].axes
    assert len(axes) == 3
    for ax in axes:  # one line per agent + one paper marker per paper agent
        assert len(ax.get_lines()) == len(agents) + len(e3_e5.PAPER["E3_defaults"])
        assert ax.get_xlabel()
    labels = [t.get_text() for t in captured["fig"].legends[0].get_texts()]
    assert "MAGAT" in labels and "Oracle" in labels
    res5 = {
        "experiment": "E5",
        "episodes": 1,
        "goals": 5,
        "agents": agents,
        "results": {a: {"spl_per_goal": [0.5] * 5} for a in agents},
        "paper": e3_e5.PAPER["E5"],
    }
    plot_multi(tmp_path / "e5.png", res5)
    ax = captured["fig"].axes[0]
    assert len(ax.get_lines()) == len(agents) + 2 and ax.get_xlabel() == "goal index"


def test_e2_table_renders_rows_and_targets():
    stat = {"mean": 0.999, "min": 0.998, "max": 1.0}
    run = {"dataset_states": 1000, "episodes": 10, "seed": 0}
    row = {
        "dataset": "complex",
        "size": 16,
        "runs": [run],
        "dataset_asa": stat,
        "rollout_asa": stat,
        "spl": stat,
        "success_rate": stat,
        "paper": {"asa": 0.93, "spl": 0.83, "magat_asa": 0.71, "magat_spl": 0.16},
        "target": {"asa": 0.995, "spl": 0.99},
        "meets_target": True,
        "magat": {
            "dataset_asa": 0.8,
            "rollout_asa": 0.75,
            "spl": 0.5,
            "success_rate": 0.55,
            "variant": "F-128",
            "parameters": 123,
            "dataset_states": 500,
        },
    }
    text = e2_table({"rows": [row], "eval_seed": 1, "movingai_crops": [], "ablation": []})
    assert "| complex | 16 |" in text and "93 / 0.83" in text and "✓" in text
    assert "80.00 / 75.00 / 0.500 / 0.550 | 71 / 0.16 |" in text and "16: 123" in text


@pytest.mark.slow
def test_e1_tiny_trains_evaluates_and_resumes(tmp_path):
    from d2m2n.experiments.e1 import e1_table, run_e1

    kw = dict(budget=2.0, sizes=(12,), hs=(8,), maps=20, pairs=64, walks=8, train_maps=200)
    res = run_e1(tmp_path, progress=False, **kw)
    (row,) = res["rows"]
    assert row["size"] == 12 and row["H"] == 8 and row["recipe"] == "teams"
    assert [d["aggregations"] for d in row["drift"]] == [1, 2, 5, 10, 20, 50, 100]
    assert 0 <= row["accuracy"] <= 1 and row["train_seconds"] <= 10 and row["train_steps"] >= 1
    weights = tmp_path / "models" / "12-8" / "mm.safetensors"
    stamp = weights.stat().st_mtime_ns
    again = run_e1(tmp_path, progress=False, **kw)  # reuses the trained model
    assert weights.stat().st_mtime_ns == stamp and again["rows"][0]["accuracy"] == row["accuracy"]
    table = e1_table(res)
    assert "| 12x12 |" in table and "12x12 H=8 teams" in table
    assert (tmp_path / "e1-drift.png").stat().st_size > 10_000
    # the paper's protocol: memories trained on windows or subsets, evaluated on windows
    win = run_e1(tmp_path, progress=False, protocol="windows", workers=2, **kw)
    (row,) = win["rows"]
    assert win["protocol"] == "windows" and row["recipe"] == "windows" and "drift" not in row
    card = json.loads((tmp_path / "models" / "12-8-windows" / "mm.json").read_text())
    assert card["training"]["protocol"] == "windows" and card["training"]["teams"] == 0
    assert card["training"]["lr"] == 3e-3 and card["training"]["anneal_to_budget"]
    table = (tmp_path / "e1-windows.md").read_text()
    assert "pairs of random windows" in table and "One view encoded and decoded" in table
    assert "| 12x12 | " in table and json.loads((tmp_path / "e1.json").read_text()) == again
    # a memory an older recipe made (another lr) is trained anew, not reused
    card["training"]["lr"] = 1e-3
    (tmp_path / "models" / "12-8-windows" / "mm.json").write_text(json.dumps(card))
    for f in (tmp_path / "tasks").glob("e1-windows-*.json"):
        f.unlink()
    run_e1(tmp_path, progress=False, protocol="windows", **kw)
    card = json.loads((tmp_path / "models" / "12-8-windows" / "mm.json").read_text())
    assert card["training"]["lr"] == 3e-3
    # trained by optimizer steps, not seconds: the schedule spans them, no budget stops it
    by_steps = run_e1(tmp_path / "steps", progress=False, protocol="windows", steps=40, **kw)
    card = json.loads((tmp_path / "steps" / "models" / "12-8-windows" / "mm.json").read_text())
    assert card["training"]["steps"] == 40 and card["training"]["time_budget"] is None
    assert card["metrics"]["steps"] == 40 and by_steps["steps_per_cell"] == 40
    assert by_steps["budget_seconds"] is None


def test_e7_draws_every_dataset_and_size(tmp_path):
    from d2m2n.experiments.e7 import run_e7

    res = run_e7(tmp_path, sizes=(12, 16))
    assert res["panels"] == 4 and {s["dataset"] for s in res["samples"]} == {"simple", "complex"}
    assert all(s["path_length"] >= 1 for s in res["samples"])
    assert (tmp_path / "e7.png").stat().st_size > 10_000


def test_e6_draws_the_qualitative_example(tmp_path):
    from d2m2n.experiments.e6 import run_e6

    res = run_e6(tmp_path, seed=0)
    assert res["panels"] == 7 and res["t"] >= 3 and res["robot"] != res["neighbour"]
    assert 0 <= res["false_negatives"] <= res["known_obstacles"]
    assert (tmp_path / "e6.png").stat().st_size > 20_000


@pytest.mark.slow
def test_reproduce_quick_at_test_scale_writes_the_report(tmp_path, monkeypatch):
    import shutil

    from d2m2n.cli.app import main
    from d2m2n.experiments.reproduce import run_reproduce

    quick = ["reproduce", "--quick", "--episodes", "3", "--skip-e8"]  # E8: test_e8_tiny…
    assert main([*quick, "--out", str(tmp_path)]) == 0
    report = (tmp_path / "report.md").read_text()
    for exp in ("E1", "E2", "E3", "E4", "E5", "E6", "E7"):
        assert f"## {exp} " in report
    assert "MAGAT (F-128" in report and "| magat |" in report and "paper magat" in report
    costs = report.split("## What each experiment cost", 1)[1].split("\n## ", 1)[0]
    e3_tasks = len(list((tmp_path / "e3" / "tasks").glob("*.json")))
    assert f"| E3 | {e3_tasks} |" in costs and e3_tasks > 1
    assert "Retrained models" not in report  # the quick run retrains nothing
    head = (tmp_path / "headline.md").read_text()
    assert "| E3 SPL, 4 robots" in head and "| E2 SPL" in head and head.count("\n|") >= 8
    assert "| E3 SPL, the same on the authors' floorplans" in head
    figs = ("e1/e1-drift.png", "e3/e3.png", "e4/e4.png", "e5/e5.png", "e6/e6.png", "e7/e7.png")
    for fig in (*figs, "e3-authors/e3-authors.png"):
        assert f"]({fig})" in report and (tmp_path / fig).stat().st_size > 10_000
    # the quick run: the authors' floorplans at E3's defaults only
    assert "## E3–E5 on the authors' floorplans" in report and "e4-authors" not in report
    authors = json.loads((tmp_path / "e3-authors" / "e3-authors.json").read_text())
    assert authors["style"] == "authors" and list(authors["sweeps"]) == ["robots"]
    assert "## E8" not in report
    stamp = (tmp_path / "e3" / "e3.json").stat().st_mtime_ns
    assert main([*quick, "--out", str(tmp_path)]) == 0
    assert (tmp_path / "e3" / "e3.json").stat().st_mtime_ns == stamp  # done parts are skipped
    # another memory: refused where the default one's results are, named in its own folder
    again = [*quick, "--memory", "max128"]
    assert main([*again, "--out", str(tmp_path)]) == 2
    assert (tmp_path / "e3" / "e3.json").stat().st_mtime_ns == stamp
    fresh = tmp_path / "max128"
    for e in ("e1", "e2", "e6", "e7"):  # done: skipped
        shutil.copytree(tmp_path / e, fresh / e)
    seen = {}

    def fake(name):
        def plan(d, episodes, magat_dir, models, style, command, **kw):
            key = e3_e5.result_name(name, style)
            seen[key] = models
            res = json.loads((tmp_path / key / f"{key}.json").read_text())
            return Plan(key, [], lambda results: res)

        return plan

    for e in ("e3", "e4", "e5"):
        monkeypatch.setattr(e3_e5, f"plan_{e}", fake(e))
    run_reproduce(
        fresh, quick=True, episodes=3, progress=False, memory="max128", workers=1, skip_e8=True
    )
    ran = ("e3", "e4", "e5", "e3-authors")
    assert seen == {e: {"vin": "default", "memory": "max128"} for e in ran}
    assert (
        "| D2M2N (max128, H=128) | D2M2N + own map (max128, H=128) |"
        in (fresh / "headline.md").read_text()
    )
    assert "D2M2N agents on the memory max128, H=128." in (fresh / "report.md").read_text()
    # a task that fails: the rest is reported, the report names what is missing, exit code 1
    import d2m2n.experiments.e7 as e7

    monkeypatch.setattr(e7, "run_e7", lambda out: 1 / 0)
    shutil.rmtree(tmp_path / "e7")
    assert main([*quick, "--out", str(tmp_path)]) == 1
    report = (tmp_path / "report.md").read_text()
    assert "## E7 " in report and "Missing: 1 of its 1 tasks did not finish" in report
    assert f"resume: d2m2n reproduce --out {tmp_path} --quick --episodes 3 --skip-e8" in report
    assert "## E6 " in report and "![E6](e6/e6.png)" in report
    assert "- E7: " in (tmp_path / "headline.md").read_text()


@pytest.mark.slow
def test_rerunning_some_agents_keeps_the_others(tmp_path):
    first = e3_e5.run_e5(tmp_path, episodes=2, goals=2, progress=False)
    assert first["agents"] == e3_e5.agents_to_run()
    again = e3_e5.run_e5(tmp_path, episodes=2, goals=2, progress=False, agents=["oracle"])
    assert again["agents"] == first["agents"]
    assert again["results"]["d2m2n"] == first["results"]["d2m2n"]
    assert again["results"]["oracle"] == first["results"]["oracle"]  # deterministic
    other = e3_e5.run_e5(tmp_path / "x", episodes=2, goals=2, progress=False, agents=["oracle"])
    assert other["agents"] == ["oracle"]


@pytest.mark.slow
def test_e1_at_16x16_h32_compares_three_recipes(tmp_path):
    """The multi-robot setting gets the project recipe, the paper's pairs-only recipe and the
    max aggregator with unrolled training, each trained as its recipe says."""
    from d2m2n.checkpoints import load_checkpoint
    from d2m2n.experiments.e1 import run_e1

    kw = dict(budget=1.0, sizes=(16,), hs=(32,), maps=10, pairs=32, walks=4, train_maps=120)
    res = run_e1(tmp_path, progress=False, **kw)
    assert [r["recipe"] for r in res["rows"]] == ["teams", "pairs", "max"]
    cards = {r["recipe"]: load_checkpoint(r["checkpoint"])[1] for r in res["rows"]}
    assert (
        cards["max"]["config"]["aggregator"] == "max" and cards["max"]["training"]["unroll"] == 100
    )
    assert cards["pairs"]["training"]["teams"] == 0 and cards["teams"]["training"]["teams"] == 64


@pytest.mark.slow
def test_full_reproduction_retrains_e3_to_e5_s_vin_and_memory_as_shipped(tmp_path, monkeypatch):
    import d2m2n.train.memory as tmm
    import d2m2n.train.vin as tvin
    from d2m2n.checkpoints import read_card, shipped_checkpoint
    from d2m2n.experiments.reproduce import by_steps, train_d2m2n_models

    calls = []

    def fake(model):
        def train(cfg, out, progress, resume):
            calls.append((model, cfg))
            out.mkdir(parents=True)
            (out / f"{model}.safetensors").write_bytes(b"")
            card = {"model": model, "config": {}, "metrics": {"steps": 1}}
            (out / f"{model}.json").write_text(json.dumps(card))

        return train

    monkeypatch.setattr(tvin, "train_vin", fake("vin"))
    monkeypatch.setattr(tmm, "train_memory", fake("mm"))
    paths = train_d2m2n_models(tmp_path, progress=False, device="cuda")
    assert paths == {
        "vin": str(tmp_path / "vin/vin.safetensors"),
        "memory": str(tmp_path / "mm-default/mm.safetensors"),  # the default: H=128, 8 bits
        "paper": str(tmp_path / "mm/mm.safetensors"),  # the paper's H=32 memory, its own row
    }
    sources = [("vin", "default"), ("mm", "default"), ("mm", "paper")]
    for (_, cfg), (kind, memory) in zip(calls, sources, strict=True):
        # the shipped card's settings, field for field, on the device asked; a time budget
        # replaced by the steps the shipped run made within it
        card = read_card(shipped_checkpoint(kind, "complex", 16, memory=memory))
        shipped = by_steps(card)
        if card["training"].get("time_budget"):
            assert shipped["steps"] == card["metrics"]["steps"] and shipped["time_budget"] is None
        assert {k: getattr(cfg, k) for k in shipped if k != "device"} == {
            k: v for k, v in shipped.items() if k != "device"
        }
        assert cfg.device == "cuda"
    assert [m for m, _ in calls] == ["vin", "mm", "mm"] and calls[1][1].h == 128
    assert calls[2][1].h == 32
    assert train_d2m2n_models(tmp_path, progress=False) == paths and len(calls) == 3  # kept
    # another memory: retrained with the settings on its own card, into its own folder
    other = train_d2m2n_models(tmp_path, progress=False, memory="max")
    assert other == {**paths, "memory": str(tmp_path / "mm-max/mm.safetensors")}
    shipped = by_steps(read_card(shipped_checkpoint("mm", "complex", 16, memory="max")))
    assert [m for m, _ in calls] == ["vin", "mm", "mm", "mm"] and shipped["aggregator"] == "max"
    assert {k: getattr(calls[-1][1], k) for k in shipped if k != "device"} == {
        k: v for k, v in shipped.items() if k != "device"
    }


def test_retrained_models_reach_only_the_memory_agents(monkeypatch):
    seen = {}

    def fake_evaluate(sc, agent, checkpoint, memory, **kw):
        seen[agent] = (checkpoint, memory)
        return {"spl": 1.0}

    monkeypatch.setattr(e3_e5, "evaluate", fake_evaluate)
    models = {"vin": "v.safetensors", "memory": "m.safetensors"}
    e3_e5._point(4, 1, 2, 5, ["d2m2n", "d2m2n-own", "oracle"], models=models, fov=7, comm_range=8)
    assert seen["d2m2n"] == seen["d2m2n-own"] == ("v.safetensors", "m.safetensors")
    assert seen["oracle"] == ("default", "default")


@pytest.mark.slow
def test_memory_option_reaches_only_the_memory_agents_and_is_recorded(tmp_path, monkeypatch):
    seen = {}

    def fake_evaluate(sc, agent, checkpoint, memory, **kw):
        seen[agent] = memory
        return {"spl": 0.5, "spl_per_goal": [0.5, 0.5]}

    monkeypatch.setattr(e3_e5, "evaluate", fake_evaluate)
    captured = _capture(monkeypatch)
    agents = ["d2m2n", "d2m2n-own", "oracle"]
    models = e3_e5.memory_models("max128")
    res = e3_e5.run_e5(tmp_path, 2, goals=2, progress=False, agents=agents, models=models)
    assert seen == {"d2m2n": "max128", "d2m2n-own": "max128", "oracle": "default"}
    assert res["memory"] == {"d2m2n": "max128", "d2m2n-own": "max128"}
    assert "memory" not in res["results"]["oracle"]
    labels = [t.get_text() for t in captured["fig"].axes[0].get_legend().get_texts()]
    assert "D2M2N [memory max128]" in labels and "Oracle" in labels
    # rerunning the Oracle alone keeps the memory agents' entries and what memory they used
    again = e3_e5.run_e5(tmp_path, 2, goals=2, progress=False, agents=["oracle"])
    assert again["memory"] == res["memory"] and seen["oracle"] == "default"


def test_experiment_refuses_an_unknown_memory_before_running(tmp_path):
    from d2m2n.cli.app import main

    assert main(["experiment", "e4", "--memory", "nope", "--out", str(tmp_path)]) == 2
    assert not any(tmp_path.iterdir())


@pytest.mark.slow
def test_multi_robot_experiments_on_the_authors_floorplans_keep_their_own_files(
    tmp_path, monkeypatch
):
    from d2m2n.errors import D2M2NError

    made = []
    real = e3_e5.generate_scenarios
    monkeypatch.setattr(
        e3_e5, "generate_scenarios", lambda *a, **kw: made.append(kw) or real(*a, **kw)
    )
    ours = e3_e5.run_e5(tmp_path, episodes=2, goals=2, progress=False, agents=["oracle"])
    theirs = e3_e5.run_e5(
        tmp_path, episodes=2, goals=2, progress=False, agents=["oracle"], style="authors"
    )
    assert [m["style"] for m in made] == ["project", "authors"]
    assert made[1]["seed"] != made[0]["seed"]  # held-out maps of their own
    assert (ours["style"], theirs["style"]) == ("project", "authors")
    saved = json.loads((tmp_path / "e5-authors.json").read_text())
    assert saved["style"] == "authors" and saved["results"] == theirs["results"]
    assert json.loads((tmp_path / "e5.json").read_text())["results"] == ours["results"]
    assert (tmp_path / "e5-authors.png").stat().st_size > 10_000
    with pytest.raises(D2M2NError, match="style"):
        e3_e5.result_name("e3", "mine")


@pytest.mark.slow
def test_e3_at_its_defaults_only_is_the_full_sweeps_point(tmp_path):
    full = e3_e5.run_e3(tmp_path / "full", episodes=2, progress=False, agents=["oracle"])
    one = e3_e5.run_e3(tmp_path, episodes=2, progress=False, agents=["oracle"], defaults_only=True)
    assert list(one["sweeps"]) == ["robots"] and len(one["sweeps"]["robots"]) == 1
    point = one["sweeps"]["robots"][0]
    assert point == next(p for p in full["sweeps"]["robots"] if p["value"] == 4)
    assert (tmp_path / "e3.json").is_file() and (tmp_path / "e3.png").stat().st_size > 10_000


@pytest.mark.slow
def test_e8_tiny_resumes_and_is_in_the_report(tmp_path, monkeypatch):
    """E8 at two sizes and both map families: every agent on both collision modes, message
    bytes against the bit-packed map, D2M2N with its size's default memory (the grid memory's
    message grows with the map); a rerun skips the done points; the reproduction report and
    headline show it."""
    from d2m2n.experiments import e8

    res = e8.run_e8(tmp_path, episodes=2, sizes=(16, 32), teams=(2,), progress=False)
    assert len(res["points"]) == 3 * 3  # complex 16, 32; mapf 32; each under three rules
    by = {(p["family"], p["size"], p["rule"]): p for p in res["points"]}
    assert set(by[("complex", 16, "ignore")]["agents"]) == set(e8.LINEUP)
    assert by[("complex", 16, "pibt")]["collisions"] == "block"
    assert by[("complex", 16, "pibt")]["agents"]["expert"]["csr"] == 1.0  # 2 robots always pass
    p = by[("mapf", 32, "freeze")]
    assert set(p["agents"]) == set(e8.LINEUP)
    from d2m2n.checkpoints import load_memory

    grid = load_memory("default", 32)[0]
    assert p["agents"]["d2m2n"]["message_bytes"] == 4 * grid.embedding_size > 128
    assert res["d2m2n_memory"] == {"16": "mm-max128-complex-16", "32": "mm-grid-complex-32"}
    assert p["bitmap_bytes"] == 128 and p["agents"]["oracle"]["message_bytes"] == 128
    assert p["agents"]["oracle-alone"]["message_bytes"] == 0
    assert 0 < p["agents"]["oracle"]["delta_bytes"] < 128  # incremental: what links carried
    inc = [q["agents"]["d2m2n"]["delta_bytes"] for q in res["points"] if q["size"] == 32]
    assert max(inc) > 0 and all(x < 4 * grid.embedding_size for x in inc), inc
    assert "blocked_per_robot_step" in p["agents"]["oracle"]
    # the true-map expert plans shortest paths: exactly 1 where robots may share cells
    assert by[("complex", 16, "ignore")]["agents"]["expert"]["spl"] == 1.0
    assert (tmp_path / "e8.png").stat().st_size > 10_000
    assert "| mapf | 32 | 2 | freeze |" in (tmp_path / "e8.md").read_text()
    assert "| mapf | 32 | 2 | pibt |" in (tmp_path / "e8.md").read_text()
    monkeypatch.setattr(e8, "run_agent", lambda *a, **k: pytest.fail("a done point reran"))
    again = e8.run_e8(tmp_path, episodes=2, sizes=(16, 32), teams=(2,), progress=False)
    assert again["points"] == res["points"]
    monkeypatch.undo()
    # a point stopped part way reruns only its unfinished agents, on the point's kept episodes
    (tmp_path / "tasks" / "mapf-32-2" / "pibt-d2m2n.json").unlink()
    ran, run_agent = [], e8.run_agent
    monkeypatch.setattr(e8, "run_agent", lambda *a: ran.append(a[2:]) or run_agent(*a))
    monkeypatch.setattr(e8, "scenarios", lambda *a, **k: pytest.fail("made the episodes again"))
    again = e8.run_e8(tmp_path, episodes=2, sizes=(16, 32), teams=(2,), progress=False)
    assert ran == [("pibt", e8.point_seed("mapf", 32, 2), "d2m2n")]
    assert e8.without_timings(again["points"]) == e8.without_timings(res["points"])
    monkeypatch.undo()
    with pytest.raises(D2M2NError, match="unknown map families"):
        e8.run_e8(tmp_path, families=("mazes",))
    assert not e8.headline_rows(res)  # no 32x32/8-robot point in this tiny run
    rows = e8.headline_rows({"points": [{**by[("complex", 32, "ignore")], "robots": 8}]})
    assert rows[0].startswith("| E8 SPL, COMPLEX 32×32, 8 robots")
    section = "\n".join(e8.report_section(res))
    assert "## E8" in section
    # two worker processes: the same points, in the same order, as the one-process run's
    small = {"sizes": (16,), "teams": (2,), "families": ("complex",), "progress": False}
    one = {"points": [p for p in res["points"] if p["size"] == 16]}  # complex 16, 2 robots
    two = e8.run_e8(tmp_path / "w2", episodes=2, workers=2, **{**small, "teams": (2, 3)})
    same = e8.without_timings  # each agent's wall seconds are measured, the rest computed
    assert same([p for p in two["points"] if p["robots"] == 2]) == same(one["points"])
    assert [p["robots"] for p in two["points"]] == [2, 2, 2, 3, 3, 3]
    if importlib.util.find_spec("ray"):  # the same sweep on a 2-CPU embedded Ray cluster
        three = e8.run_e8(tmp_path / "ray", episodes=2, ray="local", workers=2, **small)
        assert same(three["points"]) == same(one["points"])
    assert (
        "## E8" in section and "![E8](e8/e8.png)" in section and "| complex | 16 | 2 |" in section
    )


@pytest.mark.slow
def test_messages_sweep_tiny(tmp_path):
    """SPL against bytes per message: every (agent, bits) point, the Oracle's bit-packed map
    and the Oracle alone, the float32 point on E3's defaults file; a table and a figure."""
    from d2m2n.experiments.messages import run_messages, table

    res = run_messages(tmp_path, episodes=2, bits=(2, 8), progress=False, workers=2)
    by = {(p["agent"], p["bits"], p["comm_range"]): p for p in res["points"]}
    assert by[("d2m2n", 8, 8)]["message_bytes"] == 32 and by[("d2m2n", 2, 8)]["message_bytes"] == 8
    assert by[("d2m2n", None, 8)]["message_bytes"] == 128
    assert by[("oracle", None, 8)]["message_bytes"] == 32 == res["settings"]["16"]["bitmap_bytes"]
    assert by[("oracle", None, 0)]["message_bytes"] == 0
    # incremental: the Oracle's map changes a few bytes a step; the flat memory (one block)
    # sends all of itself (and a 1-byte bitmap) whenever it changed since the last contact
    assert 1 < by[("oracle", None, 8)]["delta_bytes"] < 32
    assert 64 < by[("d2m2n", None, 8)]["delta_bytes"] <= 129
    assert len(res["points"]) == 2 * 3 + 2 and all(0 <= p["spl"] <= 1 for p in res["points"])
    assert "| 16 | d2m2n | 8 bits a value | 32 | " in table(res)
    assert (tmp_path / "messages.png").stat().st_size > 10_000


def test_full_reproduce_trains_e1_by_steps_when_asked(tmp_path):
    """``--e1-steps``: every E1 cell of the full run trains that many steps, and the report's
    resume command keeps the length (a resume with another one would retrain the cells)."""
    from d2m2n.checkpoints import choose_memory
    from d2m2n.experiments import RunSettings
    from d2m2n.experiments.reproduce import plan_experiment, resume_command

    default = choose_memory("default")
    cmd = resume_command(tmp_path, False, None, default, False, 300.0, 30_000)
    assert cmd == f"d2m2n reproduce --out {tmp_path} --e1-steps 30000"
    assert resume_command(tmp_path, False, None, default, False, 120.0) == (
        f"d2m2n reproduce --out {tmp_path} --e1-budget 120"
    )
    assert resume_command(tmp_path, True, 3, default, True, 120.0, 30_000) == (
        f"d2m2n reproduce --out {tmp_path} --quick --episodes 3 --skip-e8"
    )
    settings = RunSettings(False, 500, cmd, e1_budget=300.0, e1_steps=30_000)
    for name in ("e1", "e1-windows"):
        trained = [t for t in plan_experiment(name, tmp_path, settings).tasks if t.writes]
        assert trained and all(t.kwargs["steps"] == 30_000 for t in trained)
        assert not any("budget" in t.kwargs for t in trained)


def test_held_out_filter_drops_exactly_the_training_maps(tmp_path):
    """The one filter between training and evaluation maps: a map is dropped when (and only
    when) a checkpoint trained on it, whether its hashes were kept beside it or are remade from
    its card; every shipped E2 checkpoint's kept hashes are its training maps."""
    from d2m2n.checkpoints import read_card, shipped_checkpoint
    from d2m2n.experiments.e2 import _drop_seen, _regenerated_hashes, maps_file, training_hashes
    from d2m2n.maps.generate import generate_scenarios
    from d2m2n.maps.labels import load_map_hashes, map_hashes, save_map_hashes, unseen
    from d2m2n.train.vin import TrainVINConfig, training_data

    cfg = TrainVINConfig(dataset="simple", size=12, states=3000, seed=5)
    train_grids = training_data(cfg)[0].grids
    sc = generate_scenarios("simple", 12, 40, seed=77)
    mixed = np.concatenate([train_grids[:7], sc.grids])  # 7 seen maps among 40 unseen ones
    assert unseen(mixed, train_grids).tolist() == [False] * 7 + [True] * 40
    save_map_hashes(tmp_path / "vin.maps.npy", train_grids)
    kept = load_map_hashes(tmp_path / "vin.maps.npy")
    assert kept == frozenset(map_hashes(train_grids))
    card = {
        "model": "vin",
        "training": {"dataset": "simple", "size": 12, "states": 3000, "seed": 5},
    }
    assert training_hashes(card) == kept  # remade from the card: the same maps
    assert training_hashes(card, tmp_path / "vin.safetensors") == kept  # read from beside it
    leak = type(sc)(
        mixed,
        np.concatenate([sc.starts[:7], sc.starts]),
        np.concatenate([sc.goals[:7], sc.goals]),
        sc.meta,
    )
    held, dropped = _drop_seen(leak, kept)
    assert dropped == 7 and held.episodes == 40
    path = shipped_checkpoint("vin", "simple", 16)
    assert maps_file(path).is_file()
    assert load_map_hashes(maps_file(path)) == frozenset(_regenerated_hashes(read_card(path)))


def test_full_report_sets_each_retrained_model_beside_its_shipped_twin(tmp_path):
    from d2m2n.checkpoints import read_card, shipped_checkpoint
    from d2m2n.experiments.reproduce import trainings_section

    vin = {"model": "vin", "metrics": {"test_asa": 0.5, "train_seconds": 12.0, "steps": 7}}
    (tmp_path / "models/vin").mkdir(parents=True)
    (tmp_path / "models/vin/vin.json").write_text(json.dumps(vin))
    magat = {
        "model": "magat",
        "training": {"dagger_every": 400},
        "metrics": {
            "val_success_rate": 0.25,
            "val_spl": 0.2,
            "val_asa": 0.75,
            "train_seconds": 100.0,
            "collect_seconds": 50.0,
            "steps": 1000,
            "rounds": 4,
        },
    }
    d = tmp_path / "magat/magat-full-complex-24"
    d.mkdir(parents=True)
    (d / "magat.json").write_text(json.dumps(magat))
    lines = trainings_section(tmp_path)
    rows = {r.split(" | ")[0].lstrip("| "): r for r in lines if r.startswith("| ")}
    shipped = read_card(shipped_checkpoint("vin", "complex", 16))["metrics"]
    assert f"test ASA 0.500 / {shipped['test_asa']:.3f}" in rows["vin"]
    assert f"| 7 / {shipped['steps']} | 12 |" in rows["vin"]
    twin = read_card(shipped_checkpoint("magat-full", "complex", 24))["metrics"]
    row = rows["magat-full-complex-24"]
    assert f"success 0.250 / {twin['val_success_rate']:.3f}" in row and "| 150 |" in row
    assert "| 4 (3) |" in row  # rounds at 0, 400, 800 uninterrupted: one more means a resume
    assert "not trained" in rows["mm"] and "not trained" in rows["magat-ego-f5-complex-16"]


def test_the_full_run_finds_the_benchmark_maps_from_any_folder(tmp_path, monkeypatch):
    """A reproduction started outside the checkout still runs E8 on the benchmark's maps (it
    used to fall back to COMPLEX alone, silently)."""
    from d2m2n.experiments import RunSettings
    from d2m2n.experiments.reproduce import plan_experiment

    monkeypatch.chdir(tmp_path)
    settings = RunSettings(True, 2)
    tasks = plan_experiment("e8", tmp_path / "e8", settings).tasks
    assert {t.kwargs["family"] for t in tasks} == {"complex", "mapf"}
    assert all((t.kwargs["maps_dir"] / "room-64-64-8.map").is_file() for t in tasks)


def test_the_experiments_find_the_benchmark_maps_from_any_folder(tmp_path, monkeypatch):
    """``experiment e8`` and ``e2`` with their default ``--maps`` read the checkout's benchmark
    maps from any working folder (E8 used to refuse, E2 to leave its MovingAI row out)."""
    from d2m2n.experiments import e2, e8

    monkeypatch.chdir(tmp_path)
    e8.E8Config().check()
    tasks = e8.plan_e8(tmp_path / "e8", 1, (64,), (4,), ("mapf",)).tasks
    assert tasks and all((t.kwargs["maps_dir"] / "room-64-64-8.map").is_file() for t in tasks)
    seen = {}

    def run_e2(out, quick, maps_dir=None, **kw):
        seen["maps"] = maps_dir
        raise SystemExit

    monkeypatch.setattr(e2, "run_e2", run_e2)
    with pytest.raises(SystemExit):
        e2.command(e2.E2Config(), tmp_path / "e2")
    assert (seen["maps"] / "random-64-64-10.map").is_file()


def test_e2_seed_training_resumes_from_its_state(tmp_path, monkeypatch):
    """An extra training seed of E2 stopped part way resumes from its ``state.pt`` (it used to
    train again from the start: the COMPLEX 24 recipe is 1.5 h of one core)."""
    from d2m2n.experiments import e2
    from d2m2n.train import vin

    calls = []
    monkeypatch.setattr(vin, "train_vin", lambda cfg, out, progress, resume: calls.append(resume))
    monkeypatch.setattr(e2, "evaluate_checkpoint", lambda *a, **k: {})
    e2._seed_cell(tmp_path / "a", 16, 1, 1, 1, "cpu")
    (tmp_path / "b").mkdir()
    (tmp_path / "b" / "state.pt").write_bytes(b"")
    e2._seed_cell(tmp_path / "b", 16, 1, 1, 1, "cpu")
    assert calls == [False, True]


def test_the_full_run_fills_its_trainings_sweep_with_the_experiments_that_need_none(
    tmp_path, monkeypatch
):
    """The full run's first sweep holds every training, the dearest first, and after them the
    tasks of E8, the MAPF sweep, POGEMA and E1, which use no retrained model: they fill the workers
    the last trainings leave idle, and the experiments' sweep finds them kept."""
    from d2m2n.experiments import reproduce
    from d2m2n.sweep import Sweep

    sweeps = []

    def run_tasks(tasks, *a, **k):
        sweeps.append(tasks)
        return Sweep({}, [])

    monkeypatch.setattr(reproduce, "run_tasks", run_tasks)
    reproduce.run_reproduce(tmp_path, episodes=2, e1_steps=5, progress=False, workers=2)
    first, second = ([t.key.split("/")[0] for t in s] for s in sweeps)
    trains = first.count("train") + first.count("magat")
    assert trains == 3 + 14 and set(first[:trains]) == {"train", "magat"}
    assert set(first[trains:]) == {"e8", "mapf", "pogema", "e1", "e1-windows"}
    assert max(t.cost for t in sweeps[0][trains:]) < min(t.cost for t in sweeps[0][:trains])
    assert {"e2", "e3", "e6"} <= set(second) and set(first[trains:]) <= set(second)
    kept = {t.key: t.result for t in sweeps[1]}
    assert all(kept[t.key] == t.result for t in sweeps[0][trains:])


def test_e8_and_the_shared_episodes_agree_on_the_families_and_seeds():
    """E8 writes its families out for ``--help``; the shared episodes' seeds follow the same
    order, and the message-size experiment reads E3's and E8's files through them."""
    from d2m2n.experiments import e8, episodes, messages

    assert e8.FAMILIES == episodes.E8_FAMILIES
    assert e8.point_seed("mapf", 64, 16) == 8_000_029 + 100_000 + 64_000 + 16
    assert messages.seed_of(64) == e8.point_seed("mapf", 64, 16)
    assert messages.seed_of(16) == 9_000_017 + 100 * 3  # E3's robots sweep at its 4 robots
