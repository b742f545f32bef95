import numpy as np
import pytest

from d2m2n import metrics
from d2m2n.errors import D2M2NError
from d2m2n.evaluation import evaluate
from d2m2n.maps.generate import generate_scenarios
from d2m2n.world.rollout import rollout_full_observability
from d2m2n.world.scenarios import Scenarios

KEYS = {"asa", "spl", "success_rate", "episodes", "robots", "decisions", "wall_seconds"}


def test_metric_functions():
    assert metrics.asa([True, False, True, True]) == 0.75
    assert metrics.spl([True, True, False], [4, 5, 3], [4, 10, 3]) == pytest.approx((1 + 0.5) / 3)
    assert metrics.success_rate([True, False]) == 0.5
    assert metrics.obstacle_iou([1, 1, 0], [1, 0, 0]) == 0.5
    assert metrics.cell_accuracy([1, 0], [1, 1]) == 0.5


@pytest.mark.parametrize("dataset", ["simple", "complex"])
@pytest.mark.parametrize("robots, goals", [(1, 1), (4, 3)])
def test_expert_is_perfect(dataset, robots, goals):
    sc = generate_scenarios(dataset, 16, 40, robots=robots, goals=goals, seed=1)
    res = evaluate(sc, "expert", full_observability=True)
    assert KEYS <= set(res)
    assert res["asa"] == 1.0 and res["spl"] == 1.0 and res["success_rate"] == 1.0
    assert res["episodes"] == 40 and res["robots"] == robots
    if goals > 1:
        assert res["spl_per_goal"] == [1.0] * goals


class Scripted:
    """Always plays the same action: to check failures and deadlocks are scored."""

    def __init__(self, a):
        self.a = a

    def act(self, grids, pos, goals):
        return np.full(len(pos), self.a)


def test_rollout_rules_obstacle_deadlock_timeout():
    g = np.zeros((1, 5, 5), np.uint8)
    g[0, 0, :] = 1
    sc = Scenarios(g, np.array([[[2, 0]]]), np.array([[[[2, 4]]]]))
    # N reaches the wall row on its second step: a failure with P = 2
    res = rollout_full_observability(sc, Scripted(0))
    assert not res.success.any() and res.steps[0, 0, 0] == 2 and res.shortest[0, 0, 0] == 4
    # E reaches the goal in 4 steps: SPL 1
    res = rollout_full_observability(sc, Scripted(2))
    assert res.success.all() and res.steps[0, 0, 0] == 4 and res.correct.all()


class Oscillate:
    def __init__(self):
        self.t = 0

    def act(self, grids, pos, goals):
        self.t += 1
        return np.full(len(pos), 2 if self.t % 2 else 3)  # E, W, E, W ...


def test_revisit_is_a_deadlock_only_under_full_observability():
    g = np.zeros((1, 3, 8), np.uint8)
    sc = Scenarios(g, np.array([[[1, 0]]]), np.array([[[[1, 7]]]]))
    res = rollout_full_observability(sc, Oscillate(), deadlock=True)
    assert not res.success.any() and res.steps[0, 0, 0] == 2
    res = rollout_full_observability(sc, Oscillate(), deadlock=False)
    assert not res.success.any() and res.steps[0, 0, 0] == 21  # ran out of 3 x L steps


def test_failed_leg_fails_the_rest():
    g = np.zeros((1, 5, 5), np.uint8)
    sc = Scenarios(g, np.array([[[0, 0]]]), np.array([[[[0, 2], [4, 4]]]]))
    res = rollout_full_observability(sc, Scripted(1))  # S: never reaches (0, 2)
    assert not res.success.any() and res.steps[0, 0, 1] == 0


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"fov": 6}, "odd"),
        ({"fov": -3}, "odd"),
        ({"noise": 1.5}, "noise"),
        ({"comm_range": -1}, "range"),
        ({"agent": "nobody"}, "unknown agent"),
    ],
)
def test_bad_options(kwargs, message):
    sc = generate_scenarios("simple", 12, 2, seed=0)
    with pytest.raises(D2M2NError, match=message):
        evaluate(sc, **kwargs)


def test_corner_rule_change_is_checked():
    g = np.array([[[0, 1], [1, 0]]], np.uint8)
    sc = Scenarios(g, np.array([[[0, 0]]]), np.array([[[[1, 1]]]]), {"corner_cutting": True})
    assert evaluate(sc, "expert", full_observability=True)["spl"] == 1.0
    with pytest.raises(D2M2NError, match="unreachable"):
        evaluate(sc, "expert", full_observability=True, corner_cutting=False)


def test_python_api_mirrors_the_cli():
    import d2m2n

    sc = d2m2n.generate_scenarios("complex", 12, 3, robots=2, seed=1)
    assert d2m2n.evaluate(sc, "expert")["spl"] == 1.0
    assert issubclass(d2m2n.D2M2NError, ValueError)
    with pytest.raises(AttributeError):
        d2m2n.no_such_name  # noqa: B018
