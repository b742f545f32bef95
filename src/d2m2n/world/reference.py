"""The multi-robot world's plain reference: one episode at a time, one robot at a time, one step
at a time, in Python lists, with the rules of :mod:`d2m2n.world.sim` written out robot by robot.
The batched :class:`~d2m2n.world.sim.World` must give the same trajectories (tests/test_sim.py,
tests/test_coordination.py); ``d2m2n bench sim`` measures the one against the other."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from d2m2n.configs.world import WorldConfig
from d2m2n.errors import D2M2NError
from d2m2n.world.coordination import OPTIONS, RECORD_BYTES, WAIT, conflicts, pibt_reference
from d2m2n.world.expert import expert_labels
from d2m2n.world.grid import ACTIONS, move_allowed
from d2m2n.world.scenarios import Scenarios, leg_lengths
from d2m2n.world.sim import (
    ACTIVE,
    FAILED,
    FINISHED,
    TIE_STREAM,
    Agent,
    SimResult,
    StepInput,
    agent_choice,
    check_bodies,
    episode_generators,
)


@dataclass
class _Tally:
    """What the whole run counts, over every episode."""

    correct: list[bool] = field(default_factory=list)
    neighbours: int = 0
    robot_steps: int = 0
    blocked: int = 0
    sent: int = 0
    fallbacks: int = 0


@dataclass
class _Episode:
    """One episode's robots as plain lists, and its rows of the run's outcome arrays."""

    ep: int
    grid: np.ndarray  # (H, W)
    goals: np.ndarray  # (R, G, 2)
    length: np.ndarray  # (R, G) BFS length of each leg
    success: np.ndarray  # (R, G) view into the run's array
    steps: np.ndarray  # (R, G) view
    goal_time: np.ndarray  # (R,) view
    pos: list[tuple[int, int]]
    home: list[tuple[int, int]]
    opt: list[list[np.ndarray]]  # [robot][leg] (H, W) optimal-action bits
    horizon: int
    leg: list[int] = field(default_factory=list)
    status: list[int] = field(default_factory=list)
    away: list[int] = field(default_factory=list)
    t: int = 0

    def moving(self, cfg: WorldConfig) -> list[bool]:
        """Robots that act this step: on a leg, or (coordinating) finished but off their goal."""
        return [
            s == ACTIVE
            or (
                (cfg.coordinating and self.status[i] == FINISHED and self.pos[i] != self.home[i])
                and self.t < self.horizon
            )
            for i, s in enumerate(self.status)
        ]


def simulate_reference(
    sc: Scenarios,
    agent: Agent,
    cfg: WorldConfig = WorldConfig(),
    seed: int = 0,
    record_paths: bool = False,
) -> SimResult:
    """The plain reference of :func:`d2m2n.world.sim.simulate`: same arguments, same result,
    for the SPL rule and the PIBT and freeze coordinations (the search over joint moves and
    the MAPF horizon are tested on their own)."""
    cfg.check()
    if cfg.horizon or cfg.searching or cfg.moves != 8:
        raise D2M2NError(
            "the reference simulator runs the 3 x L budgets, eight moves, with --coordination "
            "pibt, pibt-central or none"
        )
    if cfg.collisions == "block":
        check_bodies(sc)
    n, r, g, _ = sc.goals.shape
    h, w = sc.grids.shape[1:]
    rngs = episode_generators(seed, n)
    tie = np.random.default_rng([seed, TIE_STREAM]).random((n, r))
    length = leg_lengths(sc, cfg.corner_cutting)
    success = np.zeros((n, r, g), bool)
    steps = np.zeros((n, r, g), np.int64)
    on_goal = np.zeros((n, r), bool)
    goal_time = np.full((n, r), -1, np.int64)
    horizon = np.zeros(n, np.int64)
    tally = _Tally()
    agent.reset(n, r, (h, w), cfg)  # agent state is indexed by episode, as in the batched run
    choose = agent_choice(agent, cfg)
    traces, presence = [], []
    for ep in range(n):
        e = _start(sc, ep, length[ep], success[ep], steps[ep], goal_time[ep], cfg)
        horizon[ep] = e.horizon
        trace, here = _run_episode(e, choose, rngs[ep], tie[ep], cfg, tally)
        for i in range(r):
            on_goal[ep, i] = e.status[i] == FINISHED and e.pos[i] == e.home[i]
        traces.append(np.array(trace))  # (T_ep + 1, R, 2)
        presence.append(np.array(here))  # (T_ep + 1, R)
    paths = present = None
    if record_paths:  # padded with each episode's final state, as the batched run leaves them
        tmax = max(len(x) for x in traces)

        def pad(x):
            return np.concatenate([x, np.repeat(x[-1:], tmax - len(x), 0)])

        paths = np.stack([pad(x) for x in traces]).transpose(0, 2, 1, 3)  # (N, R, T+1, 2)
        present = np.stack([pad(x) for x in presence]).transpose(0, 2, 1)  # (N, R, T+1)
    per_step = max(tally.robot_steps, 1)
    return SimResult(
        success,
        steps,
        length,
        np.array(tally.correct, bool),
        tally.neighbours / per_step,
        tally.robot_steps,
        paths,
        tally.blocked,
        on_goal,
        np.where(on_goal, goal_time, -1),
        present,
        tally.sent / per_step,
        tally.fallbacks,
        horizon,
    )


def _start(sc, ep, length, success, steps, goal_time, cfg) -> _Episode:
    """Episode ``ep`` at its first step: robots on their starts, every leg's optimal actions."""
    r, g = sc.goals.shape[1:3]
    grid = sc.grids[ep]
    opt = [
        [
            expert_labels(grid[None], sc.goals[ep, i, k][None], cfg.corner_cutting).optimal[0]
            for k in range(g)
        ]
        for i in range(r)
    ]
    return _Episode(
        ep,
        grid,
        sc.goals[ep],
        length,
        success,
        steps,
        goal_time,
        pos=[tuple(int(x) for x in sc.starts[ep, i]) for i in range(r)],
        home=[tuple(int(x) for x in sc.goals[ep, i, -1]) for i in range(r)],
        opt=opt,
        horizon=max(sum(3 * int(length[i, k]) for k in range(g)) for i in range(r)),
        leg=[0] * r,
        status=[ACTIVE] * r,
        away=[0] * r,
    )


def _run_episode(e: _Episode, choose, rng, tie, cfg: WorldConfig, tally: _Tally):
    """Step ``e`` until no robot acts; its positions and presence at every step."""
    r = len(e.pos)
    g = e.goals.shape[1]
    trace, here = [list(e.pos)], [[True] * r]
    while any(e.moving(cfg)):
        obs, window = _observe(e, rng, cfg)
        adj = _neighbours(e, cfg)
        tally.neighbours += int(adj.sum())
        tally.robot_steps += sum(s != FAILED for s in e.status)
        goal = np.array([[e.goals[i, min(e.leg[i], g - 1)] for i in range(r)]])
        moving = e.moving(cfg)
        alive = np.array([[s != FAILED for s in e.status]])
        step = StepInput(
            e.t,
            np.array([e.ep]),
            obs,
            window,
            np.array([e.pos]),
            goal,
            adj,
            np.array([moving]),
            alive,
        )
        a = np.asarray(choose(step))
        alive_now = [st != FAILED for st in e.status]  # who blocks: alive at the step's start
        start = list(e.pos)
        taken: dict[int, int] = {}
        target: dict[int, tuple[int, int]] = {}
        if cfg.coordinating:
            taken, target = _coordinated(
                a[0], obs[0], window[0], e, start, alive_now, moving, tie, adj[0], cfg, tally
            )
        for i in range(r):
            if e.status[i] == FAILED or (not moving[i] and i not in target):
                continue
            _move(e, i, _top(a[0, i]), start, taken, target, moving[i], alive_now, cfg, tally)
        trace.append(list(e.pos))
        here.append([s != FAILED for s in e.status])
        e.t += 1
    return trace, here


def _observe(e: _Episode, rng, cfg: WorldConfig) -> tuple[np.ndarray, np.ndarray]:
    """Each robot's (noisy) window on the map, cell by cell: ``(1, R, H, W)`` twice."""
    r = len(e.pos)
    h, w = e.grid.shape
    z = cfg.fov // 2
    obs = np.zeros((1, r, h, w), np.uint8)
    window = np.zeros((1, r, h, w), bool)
    draws = rng.random((r, cfg.fov, cfg.fov)) < cfg.noise if cfg.noise > 0 else None
    for i in range(r):
        if e.status[i] == FAILED:
            continue
        for di in range(cfg.fov):
            for dj in range(cfg.fov):
                rr, cc = e.pos[i][0] - z + di, e.pos[i][1] - z + dj
                if 0 <= rr < h and 0 <= cc < w:
                    window[0, i, rr, cc] = True
                    v = int(e.grid[rr, cc])
                    if draws is not None and draws[i, di, dj]:
                        v = 1 - v
                    obs[0, i, rr, cc] = v
    return obs, window


def _neighbours(e: _Episode, cfg: WorldConfig) -> np.ndarray:
    """Who hears whom: ``(1, R, R)``, robots that have not failed within the range."""
    r = len(e.pos)
    adj = np.zeros((1, r, r), bool)
    for i in range(r):
        for j in range(r):
            if i != j and e.status[i] != FAILED and e.status[j] != FAILED:
                d = abs(e.pos[i][0] - e.pos[j][0]) + abs(e.pos[i][1] - e.pos[j][1])
                adj[0, i, j] = d <= cfg.comm_range
    return adj


def _coordinated(a, obs, window, e, start, alive_now, moving, tie, adj, cfg, tally):
    """The joint move robots with bodies agree on: each robot's option, and its target cell."""
    r = len(start)
    taken = _coordinate_reference(a, obs, window, start, alive_now, moving, e.away, tie, adj, cfg)
    stay, undone = _resolve_reference(
        start, taken, alive_now, [e.away[i] + tie[i] for i in range(r)]
    )
    tally.fallbacks += undone
    if cfg.rule == "pibt":
        for i in range(r):
            if alive_now[i]:
                tally.sent += RECORD_BYTES * _component_size(adj, alive_now, i)
    target: dict[int, tuple[int, int]] = {}
    for i in range(r):
        if alive_now[i] and (i in stay or taken[i] == WAIT):
            taken[i] = WAIT
        if alive_now[i] and taken[i] != WAIT:
            dr, dc = (int(x) for x in OPTIONS[taken[i]])
            target[i] = (start[i][0] + dr, start[i][1] + dc)
    return taken, target


def _move(e, i, act, start, taken, target, moving, alive_now, cfg, tally) -> None:
    """Robot ``i``'s move and what it does to its leg: success, failure, or on its way."""
    r = len(start)
    on_leg = e.status[i] == ACTIVE
    k = e.leg[i]
    if on_leg:
        tally.correct.append(bool(e.opt[i][k][start[i]] >> act & 1))
    if cfg.coordinating:
        tally.blocked += moving and taken[i] != act
        step_to = target.get(i)
        legal = step_to is None or move_allowed(
            e.grid, start[i][0], start[i][1], taken[i], cfg.corner_cutting
        )
        moved = legal and step_to is not None
        if not moving:  # resting on its final goal, pushed aside
            if moved:
                e.pos[i] = step_to
                e.away[i] += 1
            else:
                e.status[i] = FAILED
            return
    else:
        dr, dc = (int(x) for x in ACTIONS[act])
        legal = move_allowed(e.grid, start[i][0], start[i][1], act, cfg.corner_cutting)
        step_to = (start[i][0] + dr, start[i][1] + dc)
        moved = legal
        if legal and cfg.collisions == "block":
            moved = not any(
                alive_now[j]
                and (e.pos[j] == step_to or _crossed(start[i], step_to, start[j], e.pos[j]))
                for j in range(r)
                if j != i
            )
            tally.blocked += not moved
    if moved:
        e.pos[i] = step_to
    if not on_leg:  # finished, pushed off its final goal earlier: on its way back
        if not legal:
            e.status[i] = FAILED
        elif e.pos[i] == e.home[i]:
            e.goal_time[i] = e.t + 1
            e.away[i] = 0
        else:
            e.away[i] += 1
        return
    _leg_step(e, i, k, legal)


def _leg_step(e: _Episode, i: int, k: int, legal: bool) -> None:
    """One step of robot ``i``'s leg ``k``: reached (the next leg), failed, or one step further."""
    e.steps[i, k] += 1
    goal_k = tuple(int(x) for x in e.goals[i, k])
    if legal and e.pos[i] == goal_k:
        e.success[i, k] = True
        e.leg[i] += 1
        e.away[i] = 0
        if e.leg[i] == e.goals.shape[1]:
            e.status[i] = FINISHED
            e.goal_time[i] = e.t + 1
    elif not legal or e.steps[i, k] >= 3 * e.length[i, k]:
        e.status[i] = FAILED
    else:
        e.away[i] += 1


def _top(a: np.ndarray) -> int:
    """The action of one robot's choice: its action, or its best-scored move."""
    return int(np.argmax(a[:8])) if np.ndim(a) == 1 else int(np.clip(a, 0, 7))


def _crossed(u, v, uj, vj) -> bool:
    """True when the moves ``u -> v`` and ``uj -> vj`` cross one 2x2 square diagonally."""
    if u[0] == v[0] or u[1] == v[1]:
        return False
    a, b = (u[0], v[1]), (v[0], u[1])
    return (uj == a and vj == b) or (uj == b and vj == a)


def _component_size(adj: np.ndarray, alive: list[bool], i: int) -> int:
    """Robots reachable from ``i`` over communication links (``i`` included), by BFS."""
    seen, todo = {i}, [i]
    while todo:
        j = todo.pop()
        for k in np.flatnonzero(adj[j]).tolist():
            if alive[k] and k not in seen:
                seen.add(k)
                todo.append(k)
    return len(seen)


def _coordinate_reference(a, obs, window, pos, alive, moving, away, tie, adj, cfg) -> dict:
    """The options PIBT gives one episode's robots (plain: robot by robot)."""
    r = len(pos)
    h, w = obs.shape[1:]
    scores = np.full((r, 9), -np.inf)
    group = np.full(r, -1)
    for i in range(r):
        if not alive[i]:
            continue
        if moving[i]:
            if np.ndim(a[i]) == 1:
                scores[i] = a[i]
            else:
                scores[i, int(np.clip(a[i], 0, 7))], scores[i, WAIT] = 1.0, 0.0
        else:  # resting on its final goal: wait, else a cell its view shows free
            scores[i, WAIT] = 1.0
            for k, (dr, dc) in enumerate(ACTIONS.tolist()):
                rr, cc = pos[i][0] + dr, pos[i][1] + dc
                seen_free = 0 <= rr < h and 0 <= cc < w and window[i, rr, cc] and not obs[i, rr, cc]
                if seen_free and not cfg.corner_cutting and dr and dc:
                    seen_free = all(
                        window[i, x, y] and not obs[i, x, y]
                        for x, y in ((rr, pos[i][1]), (pos[i][0], cc))
                    )
                if seen_free:
                    scores[i, k] = -k * 1e-3
        if cfg.central:
            group[i] = 0
        elif group[i] < 0:  # label the robots of its component
            todo = [i]
            group[i] = i
            while todo:
                j = todo.pop()
                for k in range(r):
                    if adj[j, k] and alive[k] and group[k] < 0:
                        group[k] = i
                        todo.append(k)
    prio = np.array([away[i] + tie[i] for i in range(r)])
    choice = pibt_reference(np.array(pos), scores, prio, np.array(alive), group, (h, w))
    return {i: int(choice[i]) for i in range(r)}


def _resolve_reference(pos, taken, alive, priority) -> tuple[set, int]:
    """The robots whose moves the physics undoes (plain pairwise rounds, as
    :func:`d2m2n.world.coordination.resolve_conflicts`), and how many moves that is."""
    r = len(pos)
    stay: set[int] = set()

    def target(i):
        if i in stay or taken.get(i, WAIT) == WAIT:
            return pos[i]
        dr, dc = (int(x) for x in OPTIONS[taken[i]])
        return (pos[i][0] + dr, pos[i][1] + dc)

    while True:
        before = np.array(pos)
        after = np.array([target(i) for i in range(r)])
        found = conflicts(before, after, np.array(alive))
        if not found:
            return stay, len(stay)
        undo = set()
        for kind, i, j in found:
            mi, mj = target(i) != pos[i], target(j) != pos[j]
            lower_i = priority[i] < priority[j]
            if mi and (not mj or lower_i or kind == "swap"):
                undo.add(i)
            if mj and (not mi or not lower_i or kind == "swap"):
                undo.add(j)
        stay |= undo
