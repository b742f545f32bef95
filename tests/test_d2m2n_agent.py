import numpy as np
import pytest

from d2m2n.agents.d2m2n import THRESHOLDS, D2M2NAgent
from d2m2n.checkpoints import save_checkpoint
from d2m2n.cli.app import main
from d2m2n.errors import D2M2NError
from d2m2n.evaluation import evaluate
from d2m2n.maps.generate import generate_scenarios
from d2m2n.models.memory import MemoryConfig, MemoryModule
from d2m2n.world.reference import simulate_reference
from d2m2n.world.sim import World, WorldConfig, simulate


@pytest.fixture(scope="module")
def mm12(tmp_path_factory):
    """An untrained 12×12 memory: its beliefs are noise, which is what the safety tests need."""
    import torch

    torch.manual_seed(0)
    cfg = MemoryConfig(size=12, h=8, hidden=32, agg_hidden=16)
    path = tmp_path_factory.mktemp("mm") / "mm.safetensors"
    save_checkpoint(path, MemoryModule(cfg), {"model": "mm", "config": cfg.to_dict(), "size": 12})
    return path


@pytest.fixture(scope="module")
def sc():
    return generate_scenarios("complex", 12, 30, robots=3, seed=77)


def test_evaluate_reports_messages_of_h_floats(sc, mm12):
    res = evaluate(sc, "d2m2n", memory=str(mm12))
    assert 0 <= res["spl"] <= 1 and 0 <= res["asa"] <= 1
    assert res["message_bytes"] == 4 * 8
    assert res["bytes_received_per_robot_step"] == pytest.approx(32 * res["neighbours_per_step"])
    assert res["memory"] == str(mm12) and res["checkpoint"].endswith("vin-complex-12.safetensors")


def test_trusting_the_own_window_means_no_crash_without_noise(sc, mm12):
    agent = D2M2NAgent(memory=mm12, dataset="complex", size=12)
    world = World(sc, WorldConfig())
    agent.reset(world.n, world.r, (12, 12))
    crashes = 0
    while world.running:
        _, crashed, _ = world.step(agent.act(world.observe()))
        crashes += int(crashed.sum())
    assert crashes == 0


@pytest.mark.slow
def test_batched_equals_reference_loop(mm12):
    sc = generate_scenarios("complex", 12, 5, robots=3, goals=2, seed=5)
    cfg = WorldConfig(noise=0.02)

    def make():
        return D2M2NAgent(memory=mm12, dataset="complex", size=12)

    a = simulate(sc, make(), cfg, seed=3, record_paths=True)
    b = simulate_reference(sc, make(), cfg, seed=3, record_paths=True)
    np.testing.assert_array_equal(a.paths, b.paths)
    np.testing.assert_array_equal(a.success, b.success)


@pytest.mark.slow
def test_vin_on_the_exact_belief_plans_like_the_oracle(mm12):
    sc = generate_scenarios("complex", 12, 60, robots=4, seed=8)
    exact = evaluate(sc, "d2m2n", memory=str(mm12), belief="exact")
    oracle = evaluate(sc, "oracle")
    assert exact["success_rate"] == 1.0
    assert exact["spl"] >= oracle["spl"] - 0.03, (exact["spl"], oracle["spl"])


def test_bad_options(sc, mm12, tmp_path, capsys):
    with pytest.raises(D2M2NError, match="belief"):
        D2M2NAgent(memory=mm12, dataset="complex", size=12, belief="maybe")
    with pytest.raises(D2M2NError, match="12x12"):
        evaluate(generate_scenarios("complex", 16, 2, robots=2, seed=1), "d2m2n", memory=str(mm12))
    f = tmp_path / "s.npz"
    from d2m2n.world.scenarios import save_scenarios

    save_scenarios(f, sc)
    for args in (["--belief", "maybe"], ["--memory", str(tmp_path / "none.safetensors")]):
        assert main(["evaluate", "--agent", "d2m2n", "--scenarios", str(f), *args]) == 2
        err = capsys.readouterr().err.strip()
        assert err.startswith("d2m2n: error:") and len(err.splitlines()) == 1


@pytest.mark.slow
@pytest.mark.parametrize("noise", [0.0, 0.02])
def test_reused_plans_give_the_same_episodes(noise):
    """Reading the last dense logits off when a robot's VIN input is unchanged is exact."""
    sc = generate_scenarios("complex", 16, 8, robots=4, goals=2, seed=12)
    runs = [
        simulate(
            sc,
            D2M2NAgent(dataset="complex", size=16, reuse_plans=reuse),
            WorldConfig(noise=noise),
            seed=4,
            record_paths=True,
        )
        for reuse in (False, True)
    ]
    np.testing.assert_array_equal(runs[0].paths, runs[1].paths)
    np.testing.assert_array_equal(runs[0].correct, runs[1].correct)


def _one_robot_step():
    """One robot at (6, 1) of a free 12×12 map, its goal at (6, 10), seeing its 7×7 window."""
    from d2m2n.world.grid import window_masks
    from d2m2n.world.sim import StepInput

    pos = np.array([[[6, 1]]])
    return StepInput(
        t=0,
        episodes=np.array([0]),
        obs=np.zeros((1, 1, 12, 12), np.uint8),
        window=window_masks(pos, (12, 12), 7),
        pos=pos,
        goal=np.array([[[6, 10]]]),
        neighbours=np.zeros((1, 1, 1), bool),
        acting=np.ones((1, 1), bool),
        alive=np.ones((1, 1), bool),
    )


@pytest.mark.parametrize("wall_p", [0.8, 1.0])
def test_a_belief_that_cuts_the_goal_off_is_repaired(mm12, monkeypatch, wall_p):
    """A decoded wall across the map between robot and goal, outside its window: with repair the
    VIN plans without it (every leg is reachable, so the wall is wrong), whatever its confidence;
    without repair the VIN reads it. A wall with a gap stays: it cuts nothing off."""
    import torch

    step = _one_robot_step()
    for gap, repair, kept in ((False, True, False), (False, False, True), (True, True, True)):
        agent = D2M2NAgent(memory=mm12, size=12, repair=repair, threshold=0.5)
        agent.reset(1, 1, (12, 12))
        prob = torch.full((1, 1, 12, 12), 0.01)
        prob[..., 7] = wall_p
        if gap:
            prob[0, 0, 11, 7] = 0.01
        monkeypatch.setattr(agent, "beliefs", lambda s, p=prob: p)
        seen = {}
        real = agent._dense_logits

        def capture(e, r, belief, g, real=real, seen=seen):
            seen["belief"] = belief.clone()
            return real(e, r, belief, g)

        monkeypatch.setattr(agent, "_dense_logits", capture)
        agent.act(step)
        assert bool(seen["belief"][0, :, 7].any()) == kept, (gap, repair)
        assert not seen["belief"][0, :, :5].any()  # its window shows free cells


def test_no_repair_reaches_the_agent_from_the_cli(sc, mm12, tmp_path):
    import json

    from d2m2n.world.scenarios import save_scenarios

    f, out = tmp_path / "s.npz", tmp_path / "o.json"
    save_scenarios(f, sc)
    for flag, want in (("--no-repair", False), ("--repair", True)):
        args = ["evaluate", "--agent", "d2m2n", "--scenarios", str(f), "--memory", str(mm12)]
        assert main([*args, flag, "--json", str(out)]) == 0
        assert json.loads(out.read_text())["repair"] is want


@pytest.mark.parametrize("readings", [(1, 2), (1, 3), (0, 1)])
def test_own_map_move_mask_reads_a_tie_as_occupied(mm12, monkeypatch, readings):
    """d2m2n-own never steps into a cell its readings call occupied at least half the time (a
    wall read free as often as occupied is a crash if entered); a strict free majority is free."""
    import torch

    from d2m2n.agents.d2m2n import d2m2n_own
    from d2m2n.world.grid import ACTIONS

    east = [tuple(a) for a in ACTIONS.tolist()].index((0, 1))
    agent = d2m2n_own(memory=mm12, dataset="complex", size=12)
    agent.reset(1, 1, (12, 12))
    occupied, seen = readings
    agent.seen[0, 0] = 3
    agent.seen[0, 0, 6, 2], agent.occupied[0, 0, 6, 2] = seen, occupied
    monkeypatch.setattr(agent, "beliefs", lambda s: torch.zeros((1, 1, 12, 12)))
    logits = torch.zeros((1, 8, 12, 12))
    logits[:, east] = 10.0  # the planner wants to go east
    monkeypatch.setattr(agent, "_dense_logits", lambda e, r, b, g: logits)
    action = int(agent.act(_one_robot_step())[0, 0])
    assert (action == east) == (2 * occupied < seen), (readings, action)


def test_thresholds_come_from_the_memory_card_unless_given():
    from d2m2n.agents.d2m2n import d2m2n_own
    from d2m2n.checkpoints import load_memory

    _, card, _ = load_memory("max128", 16)
    tuned = card["planning"]
    paper = D2M2NAgent(size=16, memory="paper")
    assert paper.threshold == THRESHOLDS["threshold"]  # no calibration on the card
    assert d2m2n_own(size=16, memory="paper").threshold == THRESHOLDS["own_threshold"]
    assert D2M2NAgent(size=16).threshold == tuned["threshold"]  # the default: max128's card
    assert D2M2NAgent(size=16, memory="max128").threshold == tuned["threshold"]
    assert d2m2n_own(size=16, memory="max128").threshold == tuned["own_threshold"]
    assert D2M2NAgent(size=16, memory="max128", threshold=0.6).threshold == 0.6


@pytest.mark.parametrize("recent", [1, 3, 16])
def test_own_readings_are_counted_over_the_last_recent_steps(mm12, recent):
    """The counts a D2M2N robot plans on are the readings of its last ``recent`` steps, cell by
    cell (checked against the sums recomputed from the kept steps); d2m2n-own keeps them all."""
    from dataclasses import replace

    from d2m2n.agents.d2m2n import d2m2n_own

    rng = np.random.default_rng(recent)
    agents = [D2M2NAgent(memory=mm12, size=12, recent=recent), d2m2n_own(memory=mm12, size=12)]
    for a in agents:
        a.reset(3, 2, (12, 12))
    history = []
    base = _one_robot_step()
    for t in range(25):
        window = rng.random((3, 2, 12, 12)) < 0.4
        obs = ((rng.random((3, 2, 12, 12)) < 0.3) & window).astype(np.uint8)
        history.append((window, obs))
        step = replace(base, t=t, episodes=np.arange(3), obs=obs, window=window)
        for a in agents:
            a._record_readings(step)
        for a, keep in zip(agents, (history[-recent:], history), strict=True):
            np.testing.assert_array_equal(a.seen, sum(w.astype(int) for w, _ in keep))
            np.testing.assert_array_equal(a.occupied, sum(o.astype(int) for _, o in keep))


def test_a_wall_read_recently_stays_in_the_plan_after_it_leaves_the_window(mm12, monkeypatch):
    """A wall the robot read 5 steps ago, outside its window now and absent from its decoded
    memory: with ``recent`` ≥ 6 it plans around it, with the current view alone it does not."""
    from dataclasses import replace

    import torch

    step = _one_robot_step()
    wall = np.zeros((1, 1, 12, 12), np.uint8)
    wall[0, 0, 4:9, 4] = 1  # column 4 of the robot's window at (6, 1)
    for recent, kept in ((6, True), (16, True), (5, False), (1, False)):
        agent = D2M2NAgent(memory=mm12, size=12, recent=recent, repair=False)
        agent.reset(1, 1, (12, 12))
        agent._record_readings(replace(step, obs=wall))
        far = np.zeros_like(step.window)
        far[0, 0, :, 9:] = True  # then five steps seeing only the far columns (all free)
        for t in range(1, 6):
            agent._record_readings(replace(step, t=t, window=far))
        prob = torch.zeros((1, 12, 12))  # the memory knows no wall
        now = replace(step, t=6, window=far)
        one = (prob, 0.5, now, np.array([0]), np.array([0]))
        belief, masks = agent._planning_map(*one), agent._move_masks(*one)
        assert all(bool(m[0, 6, 4]) == kept for m in masks), recent
        assert bool(belief[0, 6, 4] == 1) == kept, recent


@pytest.mark.slow
def test_recent_and_threshold_reach_the_agent_from_the_cli_and_bad_ones_are_refused(
    sc, mm12, tmp_path
):
    import json

    from d2m2n.world.scenarios import save_scenarios

    f, out = tmp_path / "s.npz", tmp_path / "o.json"
    save_scenarios(f, sc)
    args = ["evaluate", "--scenarios", str(f), "--memory", str(mm12), "--json", str(out)]
    assert main([*args, "--agent", "d2m2n", "--recent", "3"]) == 0
    assert json.loads(out.read_text())["recent"] == 3
    assert main([*args, "--agent", "d2m2n"]) == 0  # and the card has no planning entry
    assert json.loads(out.read_text())["recent"] == 16
    assert json.loads(out.read_text())["threshold"] == THRESHOLDS["threshold"]
    assert main([*args, "--agent", "d2m2n-own", "--threshold", "0.6"]) == 0
    assert json.loads(out.read_text())["threshold"] == 0.6
    assert main([*args, "--agent", "d2m2n", "--recent", "0"]) == 2
    assert main([*args, "--agent", "d2m2n-own", "--recent", "3"]) == 2
    assert main([*args, "--agent", "d2m2n", "--threshold", "1.5"]) == 2
    assert main([*args, "--agent", "oracle", "--threshold", "0.5"]) == 2


@pytest.mark.parametrize("noisy", [True, False])
def test_a_robot_that_knows_its_sensor_is_noisy_asks_for_a_clearer_free_majority(
    mm12, monkeypatch, noisy
):
    """A cell read free twice and occupied once: a robot whose readings disagree more than
    ``NOISY`` of the time does not step into it (while another move is left); one whose readings
    agree otherwise takes the majority's word."""
    import torch

    from d2m2n.world.grid import ACTIONS

    east = [tuple(a) for a in ACTIONS.tolist()].index((0, 1))
    agent = D2M2NAgent(memory=mm12, size=12)
    agent.reset(1, 1, (12, 12))
    agent.seen[0, 0] = 3
    if noisy:  # one wrong reading in every fifth cell: 1 of 15 readings off the majority
        agent.occupied[0, 0].reshape(-1)[::5] = 1
    agent.occupied[0, 0, 6, 2] = 1  # the cell east of the robot at (6, 1): 2 free, 1 occupied
    monkeypatch.setattr(agent, "beliefs", lambda s: torch.zeros((1, 1, 12, 12)))
    logits = torch.zeros((1, 8, 12, 12))
    logits[:, east] = 10.0  # the planner wants to go east
    monkeypatch.setattr(agent, "_dense_logits", lambda e, r, b, g: logits)
    action = int(agent.act(_one_robot_step())[0, 0])
    assert (action == east) == (not noisy)


@pytest.mark.parametrize("wall_p", [0.99, 0.2])
def test_a_cell_read_once_that_the_memory_calls_a_wall_is_not_entered(mm12, monkeypatch, wall_p):
    """At the first step every cell has one reading; one read free that the decoded memory
    calls a wall (above the planning threshold) is not stepped into while another move is left;
    below the threshold the reading's word stands."""
    import torch

    from d2m2n.world.grid import ACTIONS

    east = [tuple(a) for a in ACTIONS.tolist()].index((0, 1))
    agent = D2M2NAgent(memory=mm12, size=12, threshold=0.5)
    agent.reset(1, 1, (12, 12))
    agent.seen[0, 0] = 1
    prob = torch.zeros((1, 1, 12, 12))
    prob[0, 0, 6, 2] = wall_p  # the cell east of the robot at (6, 1), read free once
    monkeypatch.setattr(agent, "beliefs", lambda s: prob)
    logits = torch.zeros((1, 8, 12, 12))
    logits[:, east] = 10.0  # the planner wants to go east
    monkeypatch.setattr(agent, "_dense_logits", lambda e, r, b, g: logits)
    action = int(agent.act(_one_robot_step())[0, 0])
    assert (action == east) == (wall_p < 0.5)


def _capture_plan(agent, monkeypatch):
    """Make ``agent`` see an all-free decoded memory, and keep the belief its VIN plans on."""
    import torch

    monkeypatch.setattr(agent, "beliefs", lambda s: torch.zeros((1, 1, 12, 12)))
    seen = {}
    real = agent._dense_logits

    def capture(e, r, belief, g):
        seen["belief"] = belief.clone()
        return real(e, r, belief, g)

    monkeypatch.setattr(agent, "_dense_logits", capture)
    return seen


@pytest.mark.parametrize("noisy", [True, False])
def test_a_noisy_robot_plans_around_the_cells_its_readings_tie_on(mm12, monkeypatch, noisy):
    """Read once free and once occupied: a robot whose readings disagree more than ``NOISY``
    of the time plans around the cell (its move mask would not enter it anyway); one whose
    readings agree otherwise plans through it (the strict majority)."""
    agent = D2M2NAgent(memory=mm12, size=12)
    agent.reset(1, 1, (12, 12))
    agent.seen[0, 0] = 3
    if noisy:  # one wrong reading in every fifth cell: 1 of 15 readings off the majority
        agent.occupied[0, 0].reshape(-1)[::5] = 1
    agent.seen[0, 0, 3, 3], agent.occupied[0, 0, 3, 3] = 2, 1  # the tie
    seen = _capture_plan(agent, monkeypatch)
    agent.act(_one_robot_step())
    assert float(seen["belief"][0, 3, 3]) == float(noisy)
    assert not seen["belief"][0].reshape(-1)[::5][1:].any()  # 1 of 3 occupied: free


@pytest.mark.parametrize("gap", [False, True])
def test_ties_that_cut_a_noisy_robot_off_give_way_to_the_strict_majority(mm12, monkeypatch, gap):
    """A column of tied cells between the robot at (6, 1) and its goal at (6, 10): planned as
    walls it cuts the goal off, so the last repair rung drops the ties (every leg is
    reachable); with a gap in the column the ties stay in the plan."""
    agent = D2M2NAgent(memory=mm12, size=12)
    agent.reset(1, 1, (12, 12))
    agent.seen[0, 0] = 3
    agent.occupied[0, 0].reshape(-1)[::5] = 1  # noisy
    agent.seen[0, 0, :, 7], agent.occupied[0, 0, :, 7] = 2, 1
    if gap:
        agent.occupied[0, 0, 11, 7] = 0
    seen = _capture_plan(agent, monkeypatch)
    agent.act(_one_robot_step())
    assert bool(seen["belief"][0, :, 7].any()) == gap
    assert int(seen["belief"][0, :, 7].sum()) == (11 if gap else 0)


def test_message_codec_rounds_each_value_to_its_levels_within_its_range():
    import torch

    from d2m2n.models.memory import MessageCodec

    lo, hi = torch.tensor([-1.0, 0.0]), torch.tensor([1.0, 4.0])
    codec = MessageCodec(3, lo, hi)
    m = torch.tensor([[-5.0, 2.0], [0.1, 4.5], [0.99, 0.3]])
    codes = codec.codes(m)
    assert codes.min() >= 0 and codes.max() <= 7 and (codes == codes.round()).all()
    got = codec(m)
    assert got[0, 0] == -1.0 and got[1, 1] == 4.0  # clipped to the range
    inside = torch.tensor([[0.1, 2.0], [0.99, 0.3]])
    step = (hi - lo) / 7
    assert ((codec(inside) - inside).abs() <= step / 2 + 1e-6).all()
    assert codec.message_bytes(32) == 12 and MessageCodec(8, lo, hi).message_bytes(32) == 32
    with pytest.raises(ValueError, match="1..16"):
        MessageCodec(0, lo, hi)


@pytest.mark.slow
def test_quantised_messages_reach_the_neighbours_and_are_counted(sc, mm12, tmp_path):
    fine = evaluate(sc, "d2m2n", memory=str(mm12), message_bits=16)
    plain = evaluate(sc, "d2m2n", memory=str(mm12))
    assert fine["message_bytes"] == 16 and fine["message_bits"] == 16  # 8 values x 2 bytes
    assert plain["message_bits"] is None and plain["message_bytes"] == 32
    assert abs(fine["spl"] - plain["spl"]) <= 0.05
    one = evaluate(sc, "d2m2n-own", memory=str(mm12), message_bits=1)
    assert one["message_bytes"] == 1 and 0 <= one["spl"] <= 1
    with pytest.raises(D2M2NError, match="message-bits is for d2m2n"):
        evaluate(sc, "oracle", message_bits=8)
    from d2m2n.world.scenarios import save_scenarios

    f = tmp_path / "s.npz"
    save_scenarios(f, sc)
    args = ["evaluate", "--agent", "d2m2n", "--scenarios", str(f), "--memory", str(mm12)]
    assert main([*args, "--message-bits", "4", "--json", str(tmp_path / "o.json")]) == 0
    import json

    assert json.loads((tmp_path / "o.json").read_text())["message_bytes"] == 4
    assert main([*args, "--message-bits", "0"]) == 2


@pytest.mark.slow
def test_bfs_planner_plans_on_the_same_belief_without_the_vin():
    """``d2m2n-bfs`` (``--planner bfs``): the memory and the belief pipeline of D2M2N, BFS for
    the VIN; with the Oracle's exact belief it is the Oracle, step for step."""
    sc16 = generate_scenarios("complex", 16, 12, robots=3, seed=5)
    res = evaluate(sc16, "d2m2n-bfs")
    assert res["checkpoint"] == "bfs" and res["message_bytes"] == 128
    same = evaluate(sc16, "d2m2n", checkpoint="bfs")
    assert same["spl"] == res["spl"]
    exact = evaluate(sc16, "d2m2n", checkpoint="bfs", belief="exact", repair=False)
    oracle = evaluate(sc16, "oracle")
    assert exact["spl"] == oracle["spl"] and exact["success_rate"] == oracle["success_rate"]
    bodies = evaluate(sc16, "d2m2n-bfs", collisions="block")
    assert bodies["csr"] >= 0.9  # 11 of 12, as the Oracle: it ranks its options as the Oracle does


def test_the_default_memory_sends_at_most_the_papers_message_and_paper_names_h32():
    """At 16x16 the default memory is the best whose whole message is at most the paper's H=32
    float32 one (128 bytes): H=128 at 8 bits a value; ``--memory paper`` is the paper's."""
    from d2m2n.checkpoints import default_message_bits, load_memory

    default = D2M2NAgent(memory="default", dataset="complex", size=16)
    paper = D2M2NAgent(memory="paper", dataset="complex", size=16)
    assert default.message_bytes() <= 128 == paper.message_bytes()
    assert default.mm.embedding_size == 128 and default.message_bits == 8
    assert paper.mm.embedding_size == 32 and paper.message_bits is None  # float32
    assert load_memory("paper", 16)[2].name == "mm-complex-16.safetensors"
    assert default_message_bits("default", 32) is None  # the grid memory: float32
    sc16 = generate_scenarios("complex", 16, 4, robots=3, seed=8)
    assert evaluate(sc16, "d2m2n-paper")["memory"].endswith("mm-complex-16.safetensors")
