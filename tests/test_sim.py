import numpy as np
import pytest

from d2m2n import metrics
from d2m2n.agents.expert import TeamExpertAgent
from d2m2n.agents.oracle import OracleAgent, plan_on_beliefs
from d2m2n.errors import D2M2NError
from d2m2n.evaluation import evaluate
from d2m2n.maps.generate import generate_scenarios
from d2m2n.world.reference import simulate_reference
from d2m2n.world.scenarios import Scenarios
from d2m2n.world.sim import StepInput, WorldConfig, simulate


@pytest.fixture(scope="module")
def sc():
    return generate_scenarios("complex", 12, 24, robots=3, goals=2, seed=21)


def _same(a, b):
    np.testing.assert_array_equal(a.success, b.success)
    np.testing.assert_array_equal(a.steps, b.steps)
    np.testing.assert_array_equal(a.paths, b.paths)
    assert len(a.correct) == len(b.correct) and a.correct.sum() == b.correct.sum()
    assert a.neighbours == pytest.approx(b.neighbours) and a.robot_steps == b.robot_steps
    assert a.blocked == b.blocked


@pytest.mark.slow
@pytest.mark.parametrize(
    "cfg",
    [
        WorldConfig(),
        WorldConfig(noise=0.05),
        WorldConfig(collisions="block", coordination="pibt"),
        WorldConfig(fov=5, comm_range=4, noise=0.02, collisions="block", coordination="pibt"),
        WorldConfig(fov=15),
    ],
)
@pytest.mark.parametrize("agent", ["oracle", "expert"])
def test_batched_simulator_equals_the_plain_reference(sc, cfg, agent):
    make = (lambda: OracleAgent()) if agent == "oracle" else (lambda: TeamExpertAgent(sc.grids))
    a = simulate(sc, make(), cfg, seed=5, record_paths=True)
    b = simulate_reference(sc, make(), cfg, seed=5, record_paths=True)
    _same(a, b)


def test_results_do_not_depend_on_the_batch(sc):
    cfg = WorldConfig(noise=0.03)
    whole = simulate(sc, OracleAgent(), cfg, seed=9)
    half = Scenarios(sc.grids[:12], sc.starts[:12], sc.goals[:12])
    part = simulate(half, OracleAgent(), cfg, seed=9)
    np.testing.assert_array_equal(whole.success[:12], part.success)
    np.testing.assert_array_equal(whole.steps[:12], part.steps)


def test_expert_is_perfect_and_oracle_never_crashes_without_noise():
    sc = generate_scenarios("complex", 16, 40, robots=4, seed=3)
    res = evaluate(sc, "expert")
    assert res["spl"] == 1.0 and res["asa"] == 1.0
    res = evaluate(sc, "oracle")
    assert res["success_rate"] == 1.0  # it always sees its neighbours' cells before moving
    assert 0.8 < res["spl"] < 1.0
    assert res["message_bytes"] == 32 and res["neighbours_per_step"] > 0
    assert {"asa", "spl", "success_rate", "episodes", "robots", "decisions", "wall_seconds"} <= set(
        res
    )


def test_more_view_and_range_help_the_oracle():
    sc = generate_scenarios("complex", 16, 60, robots=4, seed=4)

    def spl(**kw):
        r = simulate(sc, OracleAgent(), WorldConfig(**kw), seed=0)
        return metrics.spl(r.success, r.shortest, r.steps)

    assert spl(fov=5) < spl(fov=9) < spl(fov=31) == 1.0
    assert spl(comm_range=0) <= spl(comm_range=14)


class Recorder:
    """Records what the simulator shows an agent; always moves east."""

    def reset(self, n, robots, shape, world):
        self.steps = []

    def message_bytes(self):
        return 0

    def act(self, step: StepInput):
        self.steps.append(step)
        return np.full(step.acting.shape, 2)


def test_observation_window_noise_free_and_neighbours():
    g = np.zeros((1, 9, 9), np.uint8)
    g[0, 0, :] = 1
    g[0, 4, 8] = 1
    sc = Scenarios(
        g, np.array([[[4, 1], [4, 6], [8, 3]]]), np.array([[[[4, 3]], [[4, 7]], [[8, 8]]]])
    )
    rec = Recorder()
    simulate(sc, rec, WorldConfig(fov=3, comm_range=5), seed=0)
    s0 = rec.steps[0]
    assert s0.window[0, 0].sum() == 9 and s0.window[0, 0, 3:6, 0:3].all()
    assert s0.obs[0, 0].sum() == 0  # nothing occupied in robot 0's 3x3 window
    assert s0.obs[0, 1, 4, 8] == 0  # (4, 8) is outside robot 1's 3x3 window
    assert s0.neighbours[0].tolist() == [
        [False, True, False],
        [True, False, False],
        [False, False, False],
    ]  # |4-4|+|1-6| = 5 <= 5
    s1 = rec.steps[1]  # robot 1 moved to (4, 7): now the obstacle at (4, 8) is in view
    assert s1.obs[0, 1, 4, 8] == 1
    assert not s1.acting[0, 1]  # robot 1 reached its goal and stays, still alive
    assert s1.alive[0, 1]


def test_oracle_fallback_without_a_path():
    beliefs = np.zeros((1, 5, 5), bool)
    beliefs[0, :, 2] = True  # believed wall between robot and goal
    a = plan_on_beliefs(beliefs, np.array([[2, 0]]), np.array([[2, 4]]))
    assert a[0] == 2  # east: the believed-free move that most reduces Chebyshev distance


def test_bad_world_options():
    with pytest.raises(D2M2NError, match="collisions"):
        WorldConfig(collisions="bounce").check()
    with pytest.raises(D2M2NError, match="odd"):
        WorldConfig(fov=4).check()
    sc = generate_scenarios("simple", 12, 2, seed=0)
    with pytest.raises(D2M2NError, match="only with"):
        evaluate(sc, "vin")
    with pytest.raises(D2M2NError, match="only without"):
        evaluate(sc, "oracle", full_observability=True)


class Scripted:
    """Plays a fixed action per robot, every step."""

    def __init__(self, actions):
        self.actions = np.array(actions)

    def reset(self, n, robots, shape, world):
        pass

    def message_bytes(self):
        return 0

    def act(self, step: StepInput):
        return np.broadcast_to(self.actions, step.acting.shape).copy()


@pytest.mark.parametrize("sim", [simulate, simulate_reference])
def test_blocking_stops_swaps_and_shared_cells_and_counts_the_waits(sim):
    """Blocked under the freeze rule: two robots never swap cells or move into one cell; each
    wait is counted; with collisions ignored they pass through each other."""
    g = np.zeros((1, 3, 6), np.uint8)
    east, west = 2, 3
    # swap: robots at (1, 2) and (1, 3) head for each other's cell
    swap = Scenarios(g, np.array([[[1, 2], [1, 3]]]), np.array([[[[1, 5]], [[1, 0]]]]))
    freeze = WorldConfig(collisions="block", coordination="none")
    res = sim(swap, Scripted([east, west]), freeze, record_paths=True)
    assert (res.paths[0, :, -1] == [[1, 2], [1, 3]]).all()  # neither ever moved
    assert not res.success.any() and res.blocked == res.correct.size == 2 * 3 * 3
    free = sim(swap, Scripted([east, west]), WorldConfig(), record_paths=True)
    assert free.success.all() and free.blocked == 0
    # vertex conflict: both step into (1, 2); robot 0 moves first, robot 1 waits
    meet = Scenarios(g, np.array([[[1, 1], [1, 3]]]), np.array([[[[1, 2]], [[1, 0]]]]))
    res = sim(meet, Scripted([east, west]), freeze, record_paths=True)
    assert res.paths[0, :, 1].tolist() == [[1, 2], [1, 3]]
    assert res.success[0, 0, 0] and res.blocked >= 1


def test_oracle_avoiding_robots_plans_around_an_adjacent_one():
    """With avoid_robots the robot next to it is an obstacle of that step's plan: robot 0 steps
    around robot 1 (NE, the lowest optimal action) instead of east into it; a robot two cells
    away is not avoided, and no robot ever enters the belief."""

    def step(other):
        return StepInput(
            0,
            np.array([0]),
            np.zeros((1, 2, 3, 6), np.uint8),
            np.ones((1, 2, 3, 6), bool),
            np.array([[[1, 0], other]]),
            np.array([[[1, 5], [0, 0]]]),
            np.zeros((1, 2, 2), bool),
            np.array([[True, False]]),
            np.array([[True, True]]),
        )

    for avoid, other, want in ((True, [1, 1], 4), (False, [1, 1], 2), (True, [1, 2], 2)):
        agent = OracleAgent(avoid_robots=avoid)
        agent.reset(1, 2, (3, 6), WorldConfig(collisions="block"))
        assert agent.act(step(other))[0, 0] == want
        assert not agent.belief.any()
    default = OracleAgent()
    default.reset(1, 2, (3, 6), WorldConfig(collisions="block", coordination="none"))
    assert default.avoiding  # the freeze rule: plan around them
    default.reset(1, 2, (3, 6), WorldConfig(collisions="block"))
    assert not default.avoiding  # PIBT ranks the cells robots stand on, to push through
    default.reset(1, 2, (3, 6), WorldConfig())
    assert not default.avoiding


@pytest.mark.parametrize(
    "cfg",
    [WorldConfig(noise=0.03), WorldConfig(collisions="block", comm_range=4, coordination="pibt")],
)
def test_reused_plans_give_the_same_episodes(sc, cfg):
    """The expert's plan cache recomputes BFS only where a goal changed: the outcomes and every
    decision's correctness are those of planning afresh every step."""
    a = simulate(sc, TeamExpertAgent(sc.grids), cfg, seed=3, record_paths=True)
    b = simulate(sc, TeamExpertAgent(sc.grids, reuse_plans=False), cfg, seed=3, record_paths=True)
    _same(a, b)
    assert np.array_equal(a.correct, b.correct)
