"""``d2m2n experiment pogema``, ``generate pogema --pad`` and the pushed-off trigger of the search."""

import json

import numpy as np
import pytest

from d2m2n.cli.app import main
from d2m2n.maps.pogema import pogema_scenarios, suite_files
from d2m2n.world.scenarios import load_scenarios


def test_pad_squares_every_map_keeping_its_shape_and_refuses_a_side_too_small(tmp_path, capsys):
    out = tmp_path / "m.npz"
    args = ["generate", "pogema", "--suite", "mazes", "--agents", "4", "--out", str(out)]
    assert main([*args, "--pad", "24"]) == 0
    sc, plain = load_scenarios(out), pogema_scenarios(*suite_files("mazes"), 4)
    assert sc.grids.shape == (128, 24, 24) and sc.meta["shapes"] == plain.meta["shapes"]
    h, w = plain.grids.shape[1:]
    assert (sc.grids[:, :h, :w] == plain.grids).all() and sc.grids[:, h:].all()
    assert (sc.starts == plain.starts).all()
    assert main([*args, "--pad", "20"]) == 2
    assert "smaller than the largest map, 21x21" in capsys.readouterr().err
    assert main(["generate", "complex", "--pad", "24", "--out", str(out)]) == 2


def test_two_robots_trading_a_corridor_that_holds_both_goals_search_and_are_solved(monkeypatch):
    """Mazes, instance 8, eight agents: robots 0 and 7 have their goals in one corridor and enter
    it in the wrong order; PIBT pushes them off their goals by turns until the horizon, and
    neither gives way six steps in a row. Being pushed off three times starts the search, and
    so does swinging among three cells for twelve steps: either alone solves it."""
    from d2m2n.evaluation import evaluate
    from d2m2n.world import component_search

    sc = pogema_scenarios(*suite_files("mazes"), 8, first=9)
    one = type(sc)(sc.grids[8:], sc.starts[8:], sc.goals[8:], sc.meta)
    rule = {"collisions": "block", "moves": 4, "horizon": 128}
    assert evaluate(one, **rule)["csr"] == 1.0
    monkeypatch.setattr(component_search, "PUSHED_OFF", 10**9)
    assert evaluate(one, **rule)["csr"] == 1.0
    monkeypatch.setattr(component_search, "LOOP_CELLS", 0)
    assert evaluate(one, **rule)["csr"] == 0.0
    monkeypatch.setattr(component_search, "PUSHED_OFF", 3)
    assert evaluate(one, **rule)["csr"] == 1.0


def test_the_interval_is_the_normal_one():
    from d2m2n.experiments.pogema import mean_ci

    mu, half = mean_ci([0, 1, 1, 1])
    assert mu == 0.75 and half == pytest.approx(1.96 * 0.5 / 2)
    assert mean_ci([3]) == (3.0, 0.0)


@pytest.mark.slow
def test_experiment_pogema_runs_refereed_beside_astar_and_the_published(tmp_path):
    """A tiny run: the expert and the Oracle on the first three 4-agent Mazes instances, each
    episode replayed by POGEMA, POGEMA's A* on the same, the published means of those three."""
    out = tmp_path / "pg"
    args = ["experiment", "pogema", "--out", str(out), "--suites", "mazes", "--teams", "4"]
    args += ["--instances", "3", "--agents", "expert,oracle", "--fovs", "11", "--ranges", "8"]
    assert main([*args, "--workers", "1"]) == 0
    res = json.loads((out / "pogema.json").read_text())
    keys = [p["key"] for p in res["points"]]
    assert keys == ["expert", "oracle-f11-r8", "astar-f11"]
    for p in res["points"]:
        assert len(p["per_episode"]["csr"]) == 3 and 0 <= p["isr"] <= 1
        assert np.mean(p["per_episode"]["sum_of_costs"]) == pytest.approx(p["sum_of_costs"])
    for p in res["points"][:2]:
        assert p["referee"]["mismatches"] == 0
        assert p["referee"]["pogema"]["CSR"] == pytest.approx(p["csr"], abs=1e-4)
    lacam = res["published"]["mazes"]["LaCAM"]
    assert set(lacam) == {"8", "16", "24", "32", "48", "64"} and len(lacam["8"]["csr"]) == 3
    assert "| mazes | 4 |" in (out / "pogema.md").read_text()
    assert (out / "pogema.png").stat().st_size > 10_000


def test_four_move_labels_have_no_diagonal_and_name_the_vin4_checkpoints(tmp_path):
    from d2m2n.checkpoints import shipped_name
    from d2m2n.maps.labels import make_labels
    from d2m2n.world.grid import DIAGONAL, NO_DIAGONALS

    train, _ = make_labels("complex", 12, 2000, 0, corner_cutting=NO_DIAGONALS)
    bits = (train.optimal[..., None] >> np.arange(8)) & 1  # (N, 8): each action optimal or not
    assert bits[..., DIAGONAL].sum() == 0 and bits[..., ~DIAGONAL].sum() > 0
    assert shipped_name("vin", "complex", 24, moves=4).startswith("vin4-complex-")
    assert shipped_name("vin", "complex", 24) == "vin-complex-24"
    assert main(["train", "vin", "--moves", "6", "--out", str(tmp_path / "v")]) == 2


def test_four_moves_plan_with_the_shipped_four_move_vin():
    from d2m2n.agents.vin import VINAgent
    from d2m2n.world.grid import NO_DIAGONALS

    agent = VINAgent("default", "complex", 24, corner_cutting=NO_DIAGONALS)
    assert agent.path.stem == "vin4-complex-24" and agent.card["training"]["moves"] == 4
    assert agent.card["metrics"]["test_asa"] >= 0.99
    assert VINAgent("default", "complex", 24).path.stem == "vin-complex-24"
    assert VINAgent("default", "complex", 20, corner_cutting=NO_DIAGONALS).path.stem.startswith(
        "vin4"
    )


def test_a_searching_d2m2n_component_trusts_its_readings_over_the_decoded_walls():
    """Mazes, instance 7, eight agents, map unknown: robots 1 and 2 end in one corridor, each
    beyond the other's goal. The memory decodes most of that corridor as walls although both
    see it free, and a search on those walls found no plan to the horizon (CSR 0); with each
    robot's own readings where it has them, the component's search brings both home."""
    from d2m2n.evaluation import evaluate
    from d2m2n.experiments.pogema import MEMORY, SEED

    sc = pogema_scenarios(*suite_files("mazes"), 8, side=24, first=8)
    one = type(sc)(sc.grids[7:], sc.starts[7:], sc.goals[7:], sc.meta)
    r = evaluate(
        one, "d2m2n-bfs", seed=SEED + 8, collisions="block", moves=4, horizon=128, fov=11,
        comm_range=8, memory=MEMORY, dataset="complex",
    )  # fmt: skip
    assert r["csr"] == 1.0


@pytest.mark.slow
def test_a_component_plans_on_what_its_members_saw_not_on_a_partner_s_guess():
    """Mazes, instance 10, eight agents, map unknown, ``d2m2n-own``: robot 0 has seen the
    wall between it and its goal; alone with one partner whose memory decodes that wall free,
    a majority of their walls let the pair's search plan through it, and with the larger
    component it returned, swinging between the two plans to the horizon. Members that read a
    cell decide it: the episode is solved."""
    from d2m2n.evaluation import evaluate
    from d2m2n.experiments.pogema import MEMORY, SEED

    sc = pogema_scenarios(*suite_files("mazes"), 8, side=24, first=11)  # the ties of instance 10
    r = evaluate(
        sc, "d2m2n-own", seed=SEED + 8, collisions="block", moves=4, horizon=128, fov=11,
        comm_range=8, memory=MEMORY, dataset="complex",
    )  # fmt: skip
    assert r["per_episode"]["csr"][10] == 1.0
