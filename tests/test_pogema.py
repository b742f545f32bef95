"""POGEMA's instances: the shipped suites read whole and exact, bad files refused in one line."""

import numpy as np
import pytest
import yaml

from d2m2n.cli.app import main
from d2m2n.errors import D2M2NError
from d2m2n.maps.pogema import pogema_scenarios, read_maps, suite_files
from d2m2n.world.scenarios import load_scenarios


@pytest.mark.parametrize("suite", ["random", "mazes"])
def test_a_shipped_suite_is_every_scenario_with_its_first_agents_and_its_own_map(suite):
    maps_file, config_file = suite_files(suite)
    sc = pogema_scenarios(maps_file, config_file, 16)
    raw = yaml.load(config_file.read_text(), Loader=yaml.CSafeLoader)["scenarios"]
    maps = read_maps(maps_file)
    assert sc.episodes == 128 and sc.robots == 16 and sc.goals_per_robot == 1
    assert sc.grids.shape[1:] == (21, 21)  # the largest map; the smallest are 17 a side
    assert {tuple(s) for s in sc.meta["shapes"]} >= {(17, 17), (21, 21), (19, 21)}
    for i, name in enumerate(sc.meta["scenarios"]):
        h, w = sc.meta["shapes"][i]
        own = maps[raw[name]["map_name"]]
        assert (sc.grids[i, :h, :w] == own).all()
        assert sc.grids[i, h:].all() and sc.grids[i, :, w:].all()  # padding is wall
        assert (sc.starts[i] == np.array(raw[name]["agents_xy"][:16])).all()
        assert (sc.goals[i, :, 0] == np.array(raw[name]["targets_xy"][:16])).all()


def test_the_first_k_agents_of_64_are_the_k_agent_instance():
    files = suite_files("mazes")
    small, large = pogema_scenarios(*files, 8), pogema_scenarios(*files, 64)
    assert (large.starts[:, :8] == small.starts).all() and (large.goals[:, :8] == small.goals).all()


def _write(tmp_path, maps: str, config: str):
    m, c = tmp_path / "maps.yaml", tmp_path / "mapf.yaml"
    m.write_text(maps)
    c.write_text(config)
    return m, c


MAPS = "a: |-\n  ...\n  .#.\n  ...\n"


@pytest.mark.parametrize(
    "config, message",
    [
        (
            "scenarios:\n  s0: {map_name: b, agents_xy: [[0, 0]], targets_xy: [[2, 2]]}\n",
            "names map 'b'",
        ),
        (
            "scenarios:\n  s0: {map_name: a, agents_xy: [[1, 1]], targets_xy: [[2, 2]]}\n",
            "on a wall",
        ),
        (
            "scenarios:\n  s0: {map_name: a, agents_xy: [[0, 0]], targets_xy: [[5, 2]]}\n",
            "off the map",
        ),
        (
            "scenarios:\n  s0: {map_name: a, agents_xy: [[0, 0]], targets_xy: [[2, 2]]}\n",
            "fewer than 2",
        ),
        ("scenarios: [1,\n", "not valid YAML"),
        ("environment: {}\n", "no 'scenarios'"),
    ],
)
def test_a_bad_instance_file_is_one_line(tmp_path, config, message):
    files = _write(tmp_path, MAPS, config)
    agents = 2 if "fewer" in message else 1
    with pytest.raises(D2M2NError, match=message):
        pogema_scenarios(*files, agents)


def test_generate_pogema_writes_the_instances_and_refuses_a_half_given_suite(tmp_path, capsys):
    out = tmp_path / "m.npz"
    assert (
        main(["generate", "pogema", "--suite", "random", "--agents", "8", "--out", str(out)]) == 0
    )
    sc = load_scenarios(out)
    assert sc.starts.shape == (128, 8, 2) and sc.meta["generator"] == "pogema"
    assert main(["generate", "pogema", "--maps", "m.yaml", "--out", str(out)]) == 2
    assert "pogema needs --suite NAME" in capsys.readouterr().err


def _pogema_metrics(pos: np.ndarray, goals: np.ndarray, horizon: int) -> dict:
    """POGEMA's definitions (its metrics wrappers with agents that stay on their targets),
    written again from positions ``(R, T+1, 2)``: the episode ends when all stand on their
    targets or at the horizon; a robot's cost is one more than the last step index at which
    it came to its target and stayed, else the episode's length."""
    r, t1, _ = pos.shape
    solve = [None] * r
    for step in range(t1 - 1):  # step 0: after the first move
        on = [tuple(pos[i, step + 1]) == tuple(goals[i]) for i in range(r)]
        finished = all(on) or step == horizon - 1
        for i in range(r):
            if solve[i] is None and (on[i] or finished):
                solve[i] = step
            if not on[i] and not finished:
                solve[i] = None
        if finished:
            break
    return {
        "csr": float(all(on)),
        "isr": sum(on) / r,
        "sum_of_costs": sum(solve) + r,
        "makespan": max(solve) + 1,
    }


@pytest.mark.slow
def test_the_horizon_metrics_are_pogemas_in_the_simulator_and_in_check_paths(tmp_path):
    from dataclasses import replace

    from d2m2n.evaluation import evaluate
    from d2m2n.world.paths import check_paths, load_paths

    sc = pogema_scenarios(*suite_files("mazes"), 24)
    sc = replace(sc, grids=sc.grids[:6], starts=sc.starts[:6], goals=sc.goals[:6])
    horizon, paths = 24, tmp_path / "p.npz"  # short enough that some robots are not home
    res = evaluate(sc, agent="expert", collisions="block", horizon=horizon, paths=str(paths))
    pos, present, _ = load_paths(paths)
    want = [_pogema_metrics(pos[e], sc.goals[e, :, 0], horizon) for e in range(sc.episodes)]
    for key in ("csr", "isr", "sum_of_costs", "makespan"):
        assert res["per_episode"][key] == pytest.approx([w[key] for w in want]), key
        assert res[key] == pytest.approx(np.mean([w[key] for w in want])), key
    assert 0 < res["isr"] < 1  # robots on and off their goals: the horizon cost is exercised
    rep = check_paths(pos, present, sc, horizon=horizon)
    assert rep.ok and rep.metrics["per_episode"] == res["per_episode"]


def test_four_moves_through_the_world_the_expert_and_check_paths(tmp_path):
    from dataclasses import replace

    from d2m2n.evaluation import evaluate
    from d2m2n.world.paths import check_paths, load_paths

    sc = pogema_scenarios(*suite_files("random"), 8)
    sc = replace(sc, grids=sc.grids[:3], starts=sc.starts[:3], goals=sc.goals[:3])
    paths = tmp_path / "p.npz"
    res = evaluate(sc, collisions="block", horizon=128, moves=4, paths=str(paths))
    pos, present, meta = load_paths(paths)
    steps = np.abs(np.diff(pos, axis=2)).sum(-1)
    assert steps.max() == 1 and meta["world"]["moves"] == 4  # never a diagonal
    assert res["csr"] == 1.0 and res["wall_moves"] == 0
    assert check_paths(pos, present, sc, corner_cutting="no-diagonals", horizon=128).ok
    cut, h, w = pos.copy(), *sc.grids.shape[1:]
    for t in np.flatnonzero(steps[0, 0]):  # robot 0's moves: make one diagonal into a free cell
        move = pos[0, 0, t + 1] - pos[0, 0, t]
        r, c = pos[0, 0, t] + move + move[::-1]
        if 0 <= r < h and 0 <= c < w and not sc.grids[0, r, c]:
            cut[0, 0, t + 1] = r, c
            break
    rep = check_paths(cut, present, sc, corner_cutting="no-diagonals", horizon=128)
    assert (0, t + 1, "moves diagonally (four moves)", 0) in rep.violations


def _subset(sc, n: int):
    from dataclasses import replace

    meta = {k: (v[:n] if k in ("scenarios", "maps", "shapes") else v) for k, v in sc.meta.items()}
    return replace(sc, grids=sc.grids[:n], starts=sc.starts[:n], goals=sc.goals[:n], meta=meta)


@pytest.mark.slow
def test_pogema_itself_replays_our_runs_and_agrees_and_catches_a_wrong_one(tmp_path):
    """scripts/pogema-referee.sh: POGEMA 1.4.0, in its own environment, replays every episode
    step by step (positions) and recomputes CSR, ISR, SoC and makespan; a tampered file fails."""
    import subprocess
    from pathlib import Path

    from d2m2n.evaluation import evaluate
    from d2m2n.world.paths import load_paths, save_paths
    from d2m2n.world.scenarios import save_scenarios

    root = Path(__file__).resolve().parents[1]
    sc = _subset(pogema_scenarios(*suite_files("mazes"), 24), 6)
    scen, paths = tmp_path / "s.npz", tmp_path / "p.npz"
    save_scenarios(scen, sc)
    evaluate(sc, collisions="block", horizon=48, moves=4, paths=str(paths))
    referee = ["bash", str(root / "scripts" / "pogema-referee.sh")]
    run = subprocess.run([*referee, str(paths), str(scen), "48"], capture_output=True, text=True)
    assert run.returncode == 0 and "mismatches 0" in run.stdout, run.stdout + run.stderr
    pos, present, meta = load_paths(paths)
    moved = np.flatnonzero((pos[0, 0, 1:] != pos[0, 0, :-1]).any(-1))[0] + 1  # robot 0's 1st move
    pos[0, 0, moved:] = pos[0, 0, moved - 1]  # it waits instead: POGEMA moves it, we did not
    save_paths(tmp_path / "bad.npz", pos, present, meta)
    bad = subprocess.run(
        [*referee, str(tmp_path / "bad.npz"), str(scen), "48"], capture_output=True, text=True
    )
    assert bad.returncode == 1 and "episode 0: step" in bad.stdout, bad.stdout
