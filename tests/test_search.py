"""Dense traffic: the search over joint moves, the lacam coordination and the MAPF horizon."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from d2m2n.agents.expert import TeamExpertAgent
from d2m2n.maps.generate import generate_scenarios
from d2m2n.world.component_search import _cells, _option_of
from d2m2n.world.coordination import OPTIONS, conflicts
from d2m2n.world.grid import allowed_moves
from d2m2n.world.paths import check_paths
from d2m2n.world.scenarios import Scenarios
from d2m2n.world.search import Problem, search
from d2m2n.world.sim import WorldConfig, simulate


def _grid(*rows: str) -> np.ndarray:
    return np.array([[c == "#" for c in r] for r in rows], np.uint8)[None]


def _run(sc: Scenarios, rule: str, horizon: int = 0, **world):
    cfg = WorldConfig(collisions="block", coordination=rule, horizon=horizon, **world)
    return simulate(sc, TeamExpertAgent(sc.grids), cfg, seed=3, record_paths=True)


DEAD_END = Scenarios(  # robot 0 arrives first on the shallow goal; robot 1's lies behind it
    _grid(".......", "#####.#", "#####.#", "#####.#", "#######"),
    np.array([[[0, 6], [0, 0]]]),
    np.array([[[[2, 5]], [[3, 5]]]]),
)
TUNNEL = Scenarios(  # head-on in a one-cell tunnel; the only pocket is at the left end
    _grid("#.#######", ".........", "#########"),
    np.array([[[1, 1], [1, 7]]]),
    np.array([[[[1, 8]], [[1, 0]]]]),
)
LOOP = Scenarios(  # four robots half way round a corridor loop
    _grid("#####", "#...#", "#.#.#", "#...#", "#####"),
    np.array([[[1, 1], [1, 3], [3, 3], [3, 1]]]),
    np.array([[[[3, 3]], [[3, 1]], [[1, 1]], [[1, 3]]]]),
)


@pytest.mark.parametrize("horizon", [0, 60])
@pytest.mark.parametrize("case", [DEAD_END, TUNNEL], ids=["dead-end", "tunnel"])
def test_the_search_reorders_robots_where_pibt_alone_cannot(case, horizon):
    """PIBT alone pushes the robots back and forth until the horizon; the search backs one
    out and lets the other through. Under both rules, and the checker finds no conflict."""
    alone = _run(case, "pibt", horizon)
    assert not alone.on_goal.all()
    res = _run(case, "lacam", horizon)
    assert res.on_goal.all() and res.success.all()
    assert check_paths(res.paths, res.present, case).ok
    assert res.paths.shape[2] <= 25  # within the leg budgets (3 x 7 steps for the longest)


def test_a_corridor_loop_is_solved_and_conflict_free():
    res = _run(LOOP, "lacam")
    assert res.on_goal.all() and check_paths(res.paths, res.present, LOOP).ok


def _random_instance(seed: int, robots: int, side: int):
    rng = np.random.default_rng(seed)
    g = (rng.random((side, side)) < 0.2).astype(np.uint8)
    free = np.flatnonzero(g.reshape(-1) == 0)
    cells = rng.choice(free, 2 * robots, replace=False)
    rc = np.stack([cells // side, cells % side], 1)
    return g, rc[:robots], rc[robots:], rng.random(robots)


@given(st.integers(0, 10_000), st.integers(1, 10), st.booleans())
@settings(max_examples=40, deadline=None)
def test_every_plan_is_legal_and_free_of_conflicts(seed, robots, cc):
    """Each step of a plan moves every robot by one legal option of the map, with no vertex
    conflict, swap or diagonal crossing; a plan said to reach the goals ends on them; the
    same records give the same plan."""
    g, starts, goals, prio = _random_instance(seed, robots, 7)
    pb = Problem(g, starts, goals, prio, cc)
    if not pb.solvable():
        return
    plan, ok = search(pb, 2000)
    moves = allowed_moves(g[None], cc)[0]
    present = np.ones(robots, bool)
    for a, b in zip(plan[:-1], plan[1:], strict=True):
        u, v = _cells(a, 7), _cells(b, 7)
        assert conflicts(u, v, present) == []
        d = v - u
        assert (np.abs(d) <= 1).all()
        k = np.flatnonzero(d.any(1))
        assert all(moves[u[i, 0], u[i, 1], _option_of(d[i : i + 1])[0]] for i in k)
    assert plan[0] == pb.start
    assert (plan[-1] == pb.goal) == ok
    assert search(Problem(g, starts, goals, prio, cc), 2000) == (plan, ok)


def _crowd(robots: int = 16, seed: int = 11) -> Scenarios:
    return generate_scenarios("complex", 16, episodes=2, robots=robots, seed=seed)


def test_with_the_whole_team_in_range_the_component_rule_is_the_central_one():
    """Range 40 on 16×16: one component, so the decentralized search is the central one; a
    fixed seed gives the same paths twice."""
    sc = _crowd()
    a = _run(sc, "lacam", comm_range=40)
    b = _run(sc, "lacam-central", comm_range=40)
    np.testing.assert_array_equal(a.paths, b.paths)
    np.testing.assert_array_equal(a.paths, _run(sc, "lacam", comm_range=40).paths)
    assert check_paths(a.paths, a.present, sc).ok


def test_the_mapf_horizon_keeps_robots_on_the_map_and_ends_when_all_are_home():
    """Under the MAPF rule no robot runs out of steps (the freeze rule's blocked robot stays
    to the horizon instead of failing), and a solved episode ends at once."""
    frozen = _run(DEAD_END, "none", 40)
    assert frozen.present[:, :, -1].all() and frozen.paths.shape[2] == 41
    assert not _run(DEAD_END, "none").present[:, :, -1].all()
    solved = _run(LOOP, "lacam", 100)
    assert solved.on_goal.all() and solved.paths.shape[2] < 20


@pytest.mark.slow
@pytest.mark.parametrize("name", ["empty-32-32", "room-32-32-4"])
def test_64_robots_on_open_benchmark_maps_are_all_solved(name):
    from d2m2n.maps.generate import load_any_scenarios
    from d2m2n.maps.mapf_suite import benchmark_files

    path, files = benchmark_files(name, 2)
    sc = load_any_scenarios(path, scen=files, robots=64)
    res = _run(sc, "lacam")
    assert res.on_goal.all()
    assert check_paths(res.paths, res.present, sc).ok


def test_the_default_rule_searches_under_the_mapf_horizon_only():
    assert WorldConfig(collisions="block").rule == "pibt"
    assert WorldConfig(collisions="block", horizon=64).rule == "lacam"
    assert WorldConfig(collisions="block", horizon=64).searching
    assert not WorldConfig(horizon=64).coordinating  # no bodies, nothing to coordinate
    res = _run(DEAD_END, "auto", 60)
    assert res.on_goal.all()


class _Stubborn:
    """Robot 0 pushes north (into the wall above it) every step; the others go west after it."""

    def reset(self, n, robots, shape, world):
        pass

    def message_bytes(self):
        return 0

    def act(self, step):
        out = np.full(step.acting.shape, 3)  # W
        out[:, 0] = 0  # N
        return out


@pytest.mark.parametrize("rule", ["pibt", "lacam", "none"])
def test_under_the_horizon_a_move_into_a_wall_stays_and_who_follows_it_waits(rule):
    """POGEMA's rule: a robot that moves into a wall stays where it is (counted), not out of the
    episode; a robot that meant to take its cell waits, so no two share one."""
    sc = Scenarios(
        _grid("#####", "#...#", "#####"),
        np.array([[[1, 1], [1, 2]]]),
        np.array([[[[1, 3]], [[1, 1]]]]),
    )
    cfg = WorldConfig(collisions="block", coordination=rule, horizon=6)
    res = simulate(sc, _Stubborn(), cfg, seed=0, record_paths=True)
    assert res.present[:, :, -1].all() and res.wall_moves == 6
    assert (res.paths[0, 0] == [1, 1]).all() and (res.paths[0, 1] == [1, 2]).all()
    assert check_paths(res.paths, res.present, sc).ok
    budget = simulate(sc, _Stubborn(), WorldConfig(collisions="block", coordination=rule), seed=0)
    assert budget.wall_moves == 0 and not budget.success[0, 0, 0]


def test_a_64_agent_maze_is_solved_by_the_first_descent_with_the_clearing_swap():
    """POGEMA's first Mazes instance at 64 agents (four moves): PIBT's swap with its clearing
    case makes the search's first successors a plan within the 128-step horizon; without
    it 64 000 successors found none. Every step legal and free of conflicts."""
    from d2m2n.maps.pogema import pogema_scenarios, suite_files
    from d2m2n.world.grid import NO_DIAGONALS

    sc = pogema_scenarios(*suite_files("mazes"), 64, source="mazes", side=24, first=1)
    pb = Problem(sc.grids[0], sc.starts[0], sc.goals[0, :, 0], np.zeros(64), NO_DIAGONALS)
    plan, ok = search(pb, budget=500, refine=0)
    assert ok and len(plan) - 1 <= 128
    cells = np.array([_cells(q, pb.w) for q in plan])  # (T, M, 2)
    assert not sc.grids[0][cells[..., 0], cells[..., 1]].any()
    assert (np.abs(np.diff(cells, axis=0)).sum(-1) <= 1).all()  # four moves and wait
    present = np.ones(64, bool)
    assert not any(conflicts(a, b, present) for a, b in zip(cells[:-1], cells[1:], strict=True))


def test_refining_the_first_plan_makes_it_cheaper_and_keeps_it_legal():
    """LaCAM*: the successors spent after the first plan give a plan of lower summed loss
    (robots off their goals a step) on POGEMA's first Mazes instance at 32 agents, the same
    on every run, every step legal and free of conflicts."""
    from d2m2n.maps.pogema import pogema_scenarios, suite_files
    from d2m2n.world.grid import NO_DIAGONALS

    sc = pogema_scenarios(*suite_files("mazes"), 32, source="mazes", side=24, first=1)
    pb = Problem(sc.grids[0], sc.starts[0], sc.goals[0, :, 0], np.zeros(32), NO_DIAGONALS)

    def cost(plan):
        return sum(
            sum(not (a == g == b) for a, b, g in zip(q, r, pb.goal, strict=True))
            for q, r in zip(plan[:-1], plan[1:], strict=True)
        )

    first, ok_first = search(pb, budget=4000, refine=0, lns=0)
    refined, ok = search(pb, budget=4000, refine=2000, lns=0)
    assert ok_first and ok and refined[0] == first[0] and refined[-1] == first[-1]
    assert cost(refined) < cost(first)
    assert search(pb, budget=4000, refine=2000, lns=0) == (refined, True)
    cells = np.array([_cells(q, pb.w) for q in refined])
    assert not sc.grids[0][cells[..., 0], cells[..., 1]].any()
    assert (np.abs(np.diff(cells, axis=0)).sum(-1) <= 1).all()  # four moves and wait
    present = np.ones(32, bool)
    assert not any(conflicts(a, b, present) for a, b in zip(cells[:-1], cells[1:], strict=True))


@pytest.mark.parametrize(
    ("suite", "team", "moves"), [("mazes", 32, 4), ("mazes", 64, 4), ("random", 48, 8)]
)
def test_large_neighbourhoods_shorten_the_plan_and_keep_it_legal(suite, team, moves):
    """MAPF-LNS on the search's plan: the summed arrival steps drop, never below the summed
    distances, the same on every run; every step legal on the map and free of conflicts."""
    from d2m2n.maps.pogema import pogema_scenarios, suite_files
    from d2m2n.world.grid import NO_DIAGONALS
    from d2m2n.world.lns import arrival, improve

    sc = pogema_scenarios(*suite_files(suite), team, source=suite, side=24, first=1)
    cc = NO_DIAGONALS if moves == 4 else True
    pb = Problem(sc.grids[0], sc.starts[0], sc.goals[0, :, 0], np.zeros(team), cc)

    def soc(plan):
        return sum(arrival([q[i] for q in plan], pb.goal[i]) for i in range(team))

    plan, ok = search(pb, budget=4000, refine=0, lns=0)
    better = improve(pb, plan, 32)
    assert ok and better[0] == plan[0] and better[-1] == pb.goal
    assert pb.h_value(pb.start) <= soc(better) < soc(plan)
    assert improve(pb, plan, 32) == better
    cells = np.array([_cells(q, pb.w) for q in better])
    assert not sc.grids[0][cells[..., 0], cells[..., 1]].any()
    steps = np.abs(np.diff(cells, axis=0))
    assert (steps.max(-1) <= 1).all() and (moves == 8 or (steps.sum(-1) <= 1).all())
    legal = allowed_moves(sc.grids[0][None], cc)[0]
    present = np.ones(team, bool)
    for a, b in zip(cells[:-1], cells[1:], strict=True):
        assert not conflicts(a, b, present)
        for u, v in zip(a, b, strict=True):
            if (u != v).any():
                k = [tuple(o) for o in OPTIONS[:8].tolist()].index(tuple((v - u).tolist()))
                assert legal[u[0], u[1], k]


def test_the_robots_that_pushed_one_off_its_goal_are_replanned_with_it_first():
    """A neighbourhood around a delayed robot takes first those that stood on its goal after
    it got there, then the ones that came near it."""
    from d2m2n.world.lns import _encounters

    w = 10
    a = [0, 1, 2, 2, 12, 2]  # on its goal (2) at step 2, pushed off to 12 and back
    near = [20, 21, 22, 22, 22, 22]  # two rows below, all along: many encounters
    pusher = [5, 4, 3, 2, 3, 4]  # on the goal at step 3
    far = [99] * 6
    assert _encounters([a, near, pusher, far], 0, w, 2) == [2, 1]


def test_searching_from_the_first_step_lowers_the_sum_of_costs():
    """``search="start"``: every component follows a joint plan from the first step, where the
    default waits for a member to stall; on POGEMA's first two Mazes instances at 24 agents
    (four moves, 128 steps) both solve them, the plan from the start with a lower sum of
    costs, the same paths on every run and no conflict."""
    from d2m2n.evaluation import evaluate
    from d2m2n.maps.pogema import pogema_scenarios, suite_files

    sc = pogema_scenarios(*suite_files("mazes"), 24, source="mazes", side=24, first=2)
    opts = {"collisions": "block", "moves": 4, "horizon": 128, "fov": 11, "seed": 5}
    stall = evaluate(sc, "expert", **opts)
    start = evaluate(sc, "expert", search="start", **opts)
    assert stall["csr"] == start["csr"] == 1.0
    assert start["sum_of_costs"] < stall["sum_of_costs"]
    cfg = WorldConfig(collisions="block", moves=4, horizon=128, fov=11, search="start")
    a = simulate(sc, TeamExpertAgent(sc.grids), cfg, seed=5, record_paths=True)
    b = simulate(sc, TeamExpertAgent(sc.grids), cfg, seed=5, record_paths=True)
    np.testing.assert_array_equal(a.paths, b.paths)
    assert check_paths(a.paths, a.present, sc, corner_cutting="no-diagonals").ok


def test_a_robot_swinging_between_plans_at_the_edge_of_the_range_gets_home():
    """POGEMA's Mazes instances 20 and 28 at 8 agents, ``search="start"``, range 8: one robot
    swung between the plans of the components it stepped in and out of until the horizon;
    PIBT's steps between brings it home."""
    from d2m2n.evaluation import evaluate
    from d2m2n.maps.pogema import pogema_scenarios, suite_files

    sc = pogema_scenarios(*suite_files("mazes"), 8, source="mazes", side=24, first=29)
    sc = Scenarios(sc.grids[[20, 28]], sc.starts[[20, 28]], sc.goals[[20, 28]], sc.meta)
    opts = {"collisions": "block", "moves": 4, "horizon": 128, "fov": 11, "comm_range": 8}
    assert evaluate(sc, "expert", search="start", seed=8_600_009, **opts)["csr"] == 1.0


def test_a_component_trusts_the_members_that_looked_over_the_decoded_guesses():
    """Estimated walls: where some members read a cell themselves, they alone vote on it."""
    from d2m2n.world.component_search import ComponentSearch

    cs = ComponentSearch(1, 5, (1, 3), True, 100)
    cs.vote = True
    # cell 0: one member read it a wall, one guessed it free (two members: a tie among guesses)
    # cell 1: one member read it free, four guessed it a wall; cell 2: nobody read, 3 of 5 wall
    walls = np.array([[1, 1, 1], [0, 1, 1], [0, 1, 1], [0, 1, 0], [0, 0, 0]], bool)[:, None]
    read = np.array([[1, 0, 0], [0, 0, 0], [0, 0, 0], [0, 0, 0], [0, 1, 0]], bool)[:, None]
    seen = np.zeros_like(walls)
    assert cs._agreed(walls, seen, read)[0].tolist() == [True, False, True]
    assert cs._agreed(walls[:2], seen[:2], read[:2])[0].tolist() == [True, True, True]
    assert cs._agreed(walls[:2], seen[:2])[0].tolist() == [False, True, True]
    assert cs._agreed(walls, seen)[0].tolist() == [False, True, True]  # guesses alone
