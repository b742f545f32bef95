"""The multi-robot world (docs/world.md, docs/bodies.md), batched over episodes and robots (no
torch, no Python objects per robot), with a plain per-episode, per-robot, per-step reference beside
it.

Each step ``t``, for every robot ``i`` that is still in its episode:

1. it observes a ``F × F`` window around itself (``F = 2Z + 1``); the observation is a full map
   with every cell outside the window free, and each in-window cell is flipped with probability
   ``noise`` (independently, every step);
2. robots ``i != j`` within Manhattan distance ``comm_range`` are neighbours; what ``j`` sends at
   ``t`` is what it held after step ``t - 1`` (the agents keep that state; the simulator tells them
   who hears whom);
3. the agent picks an action for every robot still travelling; the move is deterministic; moving
   into an obstacle or off the map fails the robot; reaching the current goal within ``3 × L``
   steps (``L`` = BFS length from where the leg started) succeeds the leg and starts the next one;
   running out of steps fails it, and a failed leg fails the legs after it.

Robots that have reached their last goal stay where they are and keep observing and
communicating; robots that failed drop out (no more messages). Inter-robot collisions are ignored
(as in the paper); ``collisions="block"`` gives robots bodies (no two in one cell, no swap, no two
crossing one 2×2 square diagonally): with ``coordination="pibt"`` the agents' ranked options
(``scores``) become one joint move by PIBT among the robots that can communicate
(:mod:`d2m2n.world.coordination`), and a robot resting on its final goal may be pushed aside and plans
its way back; with ``coordination="none"`` (the freeze rule) robots move one after another in
ascending id and a move into a held cell, or across a diagonal just crossed, waits. A wait is a
step of the leg; moves that waited or gave way are counted (``blocked``). Noise is drawn from one
``numpy`` Generator per episode (spawned from the seed), so results do not depend on how episodes
are batched.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from d2m2n.configs.world import WorldConfig
from d2m2n.errors import D2M2NError
from d2m2n.world.component_search import GOAL_BYTES, ComponentSearch
from d2m2n.world.coordination import (
    OPTIONS,
    RECORD_BYTES,
    WAIT,
    components,
    freeze_rule,
    pibt,
    resolve_conflicts,
    resting_scores,
)
from d2m2n.world.expert import expert_labels
from d2m2n.world.grid import ACTIONS, allowed_moves, window_masks
from d2m2n.world.scenarios import Scenarios, leg_lengths
from d2m2n.world.search import NODE_BUDGET

ACTIVE, FINISHED, FAILED = 0, 1, 2
TIE_STREAM = 0x5EED  # the seed stream of the coordination's tie-breaks, apart from the noise's
TEAM = 4
"""The paper's default team size; :class:`WorldConfig` holds its default view (7×7) and range (8)."""


@dataclass(frozen=True)
class StepInput:
    """What the agents get at one step, for the episodes ``episodes`` of the batch."""

    t: int
    episodes: np.ndarray  # (B,) indices into the batch given to reset
    obs: np.ndarray  # (B, R, H, W) uint8, the (noisy) observation, 0 outside the window
    window: np.ndarray  # (B, R, H, W) bool, the cells each robot's field covers
    pos: np.ndarray  # (B, R, 2)
    goal: np.ndarray  # (B, R, 2), each robot's current goal
    neighbours: np.ndarray  # (B, R, R) bool, neighbours[b, i, j]: i hears j's last message
    acting: np.ndarray  # (B, R) bool, robots that must act this step
    alive: np.ndarray  # (B, R) bool, robots that observe and communicate (acting or finished)


class Agent(Protocol):
    """The protocol every multi-robot agent implements. An agent may also define
    ``scores(step) -> (B, R, 9)``: its ranking of the eight moves and "wait" (higher first,
    ``-inf`` never), which robots with bodies coordinate on; without it, its action comes first
    and "wait" second."""

    def reset(self, n: int, robots: int, shape: tuple[int, int], world: WorldConfig) -> None:
        """Start ``n`` episodes of ``robots`` robots on maps of ``shape`` under the rules
        ``world`` (its field of view, range, noise: agents read them here, not re-derive them)."""
        ...

    def act(self, step: StepInput) -> np.ndarray:
        """Update the robots' states from ``step`` and return actions ``(B, R)`` in 0..7."""
        ...

    def message_bytes(self) -> int:
        """Size of one message (what a robot sends a neighbour per step), in bytes."""
        ...


@dataclass(frozen=True)
class SimResult:
    """Outcomes of a batch of multi-robot episodes."""

    success: np.ndarray  # (N, R, G) bool
    steps: np.ndarray  # (N, R, G) int
    shortest: np.ndarray  # (N, R, G) int
    correct: np.ndarray  # (D,) bool, per decision: action in the true optimal set
    neighbours: float  # mean number of neighbours of an alive robot per step
    robot_steps: int  # alive robot-steps simulated
    paths: np.ndarray | None = None  # (N, R, T+1, 2) positions per step, if recorded
    blocked: int = 0  # moves that waited or gave way to another robot (collisions="block")
    on_goal: np.ndarray | None = None  # (N, R) bool: finished and on its final goal at the end
    goal_time: np.ndarray | None = None  # (N, R): step of its last arrival there, also if pushed
    # off at the last step (POGEMA's cost); -1: not there at the end nor just before
    present: np.ndarray | None = None  # (N, R, T+1) bool: on the map (not failed), if recorded
    coordination_bytes: float = 0.0  # coordination records a robot sends per robot-step
    fallbacks: int = 0  # moves the physics undid after the coordination (robots out of range)
    horizon: np.ndarray | None = None  # (N,) longest leg budget sum of an episode's robots
    wall_moves: int = 0  # under a horizon: moves into a wall or off the map, the robot stayed


def episode_generators(seed: int, n: int) -> list[np.random.Generator]:
    """One noise Generator per episode, independent of the batching."""
    return [np.random.default_rng(s) for s in np.random.SeedSequence(seed).spawn(n)]


def _noise_flips(rngs, episodes, pos, h, w, fov, p) -> np.ndarray:
    """Flip masks ``(B, R, H, W)``: one ``(R, F, F)`` draw per episode, mapped onto the window."""
    b, r, _ = pos.shape
    draws = np.stack([rngs[e].random((r, fov, fov)) for e in episodes]) < p  # (B, R, F, F)
    z = fov // 2
    off = np.arange(fov) - z
    rr = pos[..., 0, None] + off  # (B, R, F)
    cc = pos[..., 1, None] + off
    ok = ((rr >= 0) & (rr < h))[..., :, None] & ((cc >= 0) & (cc < w))[..., None, :]  # (B,R,F,F)
    flips = np.zeros((b, r, h, w), bool)
    bi, ri, i, j = np.nonzero(draws & ok)
    flips[bi, ri, rr[bi, ri, i], cc[bi, ri, j]] = True
    return flips


class World:
    """The batched state of ``N`` episodes: call :meth:`observe`, then :meth:`step`, while
    :attr:`running`. :func:`simulate` drives it with an agent; :mod:`d2m2n.envs` wraps it."""

    def __init__(
        self,
        sc: Scenarios,
        cfg: WorldConfig = WorldConfig(),
        seed: int = 0,
        record_paths: bool = False,
    ) -> None:
        cfg.check()
        if cfg.collisions == "block":
            check_bodies(sc)
        self.sc, self.cfg = sc, cfg
        n, r, g, _ = sc.goals.shape
        h, w = sc.grids.shape[1:]
        self.n, self.r, self.g, self.h, self.w = n, r, g, h, w
        self.rngs = episode_generators(seed, n)
        self.length = leg_lengths(sc, cfg.move_rule)  # (N, R, G)
        self.optimal = expert_labels(
            np.repeat(sc.grids, r * g, axis=0), sc.goals.reshape(-1, 2), cfg.move_rule
        ).optimal.reshape(n, r, g, h, w)
        self.moves = allowed_moves(sc.grids, cfg.move_rule)  # (N, H, W, 8)
        self.pos = sc.starts.copy()  # (N, R, 2)
        self.home = sc.goals[:, :, -1].copy()  # (N, R, 2) final goals
        self.leg = np.zeros((n, r), np.int64)
        self.steps = np.zeros((n, r, g), np.int64)
        self.success = np.zeros((n, r, g), bool)
        self.status = np.full((n, r), ACTIVE)
        self.eye = np.eye(r, dtype=bool)
        self.correct: list[np.ndarray] = []
        self.trace = [self.pos.copy()] if record_paths else None
        self.present_trace = [np.ones((n, r), bool)] if record_paths else None
        self.neighbour_sum = 0
        self.robot_steps = 0
        self.blocked = self.wall_moves = 0
        self.t = 0
        # bodies: every robot's horizon (its legs' 3 x L budgets), its last arrival on its
        # final goal, and the coordination's priorities (steps away from the current goal plus
        # a fixed seeded tie-break)
        self.horizon = (
            np.full(n, cfg.horizon, np.int64) if cfg.horizon else (3 * self.length).sum(-1).max(-1)
        )  # (N,)
        self.home_at = np.full((n, r), -1, np.int64)
        self.was_home = np.zeros((n, r), bool)  # on its final goal before the last step
        self.away = np.zeros((n, r), np.int64)
        self.tie = np.random.default_rng([seed, TIE_STREAM]).random((n, r))
        self.coordination_bytes = 0
        self.fallbacks = 0
        self.coordination_seconds = 0.0  # wall time of the coordination (d2m2n bench coordination)
        self.coordination_log: list | None = None  # a list: every PIBT call's inputs go there
        self.search = (
            ComponentSearch(n, r, (h, w), cfg.move_rule, NODE_BUDGET, cfg.search == "start")
            if cfg.searching
            else None
        )
        self._last: StepInput | None = None

    def _displaced(self) -> np.ndarray:
        """``(N, R)``: finished robots pushed off their final goal (they plan their way back)."""
        if not self.cfg.coordinating:
            return np.zeros((self.n, self.r), bool)
        return (self.status == FINISHED) & (self.pos != self.home).any(-1)

    def _moving(self) -> np.ndarray:
        """``(N, R)``: robots that must act: on a leg, or pushed off their final goal within
        the episode's horizon."""
        late = self.t >= self.horizon[:, None]
        if self.cfg.horizon:
            return ((self.status == ACTIVE) | self._displaced()) & ~late
        return (self.status == ACTIVE) | (self._displaced() & ~late)

    @property
    def running(self) -> bool:
        """True while some robot is still travelling."""
        return bool(self._moving().any())

    def observe(self) -> StepInput:
        """Observations, neighbours and current goals of the running episodes (draws the noise)."""
        cfg, g = self.cfg, self.g
        moving = self._moving()
        e = np.flatnonzero(moving.any(1))  # running episodes
        p = self.pos[e]
        acting = moving[e]
        alive = self.status[e] != FAILED
        window = window_masks(p, (self.h, self.w), cfg.fov) & alive[..., None, None]  # (B,R,H,W)
        obs = self.sc.grids[e][:, None].astype(bool) & window
        if cfg.noise > 0:
            obs ^= _noise_flips(self.rngs, e, p, self.h, self.w, cfg.fov, cfg.noise) & window
        manh = np.abs(p[:, :, None, :] - p[:, None, :, :]).sum(-1)  # (B, R, R)
        adj = (manh <= cfg.comm_range) & ~self.eye & alive[:, :, None] & alive[:, None, :]
        self.neighbour_sum += int(adj.sum())
        self.robot_steps += int(alive.sum())
        li = np.minimum(self.leg[e], g - 1)
        goal = np.take_along_axis(self.sc.goals[e], li[:, :, None, None], 2)[:, :, 0]  # (B, R, 2)
        self._last = StepInput(
            self.t, e, obs.astype(np.uint8), window, p.copy(), goal, adj, acting, alive
        )
        return self._last

    def step(
        self,
        actions: np.ndarray,
        walls: np.ndarray | None = None,
        walls_sent: bool = True,
        read: np.ndarray | None = None,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Apply the agents' choice for the episodes of the last :meth:`observe`: actions
        ``(B, R)`` in 0..7, or option scores ``(B, R, 9)`` (the eight moves and wait, higher
        first; see :mod:`d2m2n.world.coordination`), whose best move is the action when robots do
        not coordinate. ``walls`` ``(B, R, H, W)`` bool: the cells each robot believes walls,
        which a stalled component searches on (without them it keeps PIBT); ``walls_sent``:
        whether the robots must send them (not when every robot knows the map); ``read``
        ``(B, R, H, W)`` bool: the cells whose wall or not comes from the robot's own readings
        (estimated walls: a component trusts readings over decoded guesses).

        Returns ``(arrived, crashed, timed_out)``, each ``(B, R)`` bool: on this step a robot
        reached its current goal / moved into an obstacle / ran out of steps on its leg.
        """
        inp, self._last = self._last, None
        if inp is None:
            raise RuntimeError("World.step() before World.observe()")
        e, p, goal, alive = inp.episodes, inp.pos, inp.goal, inp.alive
        self.was_home[e] = (self.status[e] == FINISHED) & (p == self.home[e]).all(-1)
        a = np.asarray(actions)
        scores = a.astype(np.float64) if a.ndim == 3 else None
        top = scores[..., :8].argmax(-1) if scores is not None else np.clip(a, 0, 7)
        top = top.astype(np.int64)
        on_leg = self.status[e] == ACTIVE
        li = np.minimum(self.leg[e], self.g - 1)
        bi, ri = np.nonzero(inp.acting)
        ei = e[bi]
        pr, pc = p[bi, ri, 0], p[bi, ri, 1]
        leg = on_leg[bi, ri]
        lk = li[bi, ri]
        ai = top[bi, ri]
        self.correct.append(
            self._optimal_taken(ei[leg], ri[leg], lk[leg], pr[leg], pc[leg], ai[leg])
        )
        if self.cfg.coordinating:
            moved_to, legal_all, taken = self._coordinate(inp, top, scores, walls, walls_sent, read)
            opt = taken[bi, ri]
            legal = legal_all[bi, ri]
            legal_move = legal & (opt != WAIT)
            self.blocked += int((opt != ai).sum())
            newp = moved_to[bi, ri]
            # robots resting on their goals that were pushed aside
            rest_b, rest_r = np.nonzero(alive & ~inp.acting & (taken != WAIT))
            self._move_resting(e, inp, rest_b, rest_r, moved_to, legal_all)
        else:
            legal = self.moves[ei, pr, pc, ai]
            target = p[bi, ri] + ACTIONS[ai]
            if self.cfg.collisions == "block":
                legal_move = freeze_rule(p, bi, ri, target, legal, alive)
                self.blocked += int((legal & ~legal_move).sum())
            else:
                legal_move = legal
            newp = np.where(legal_move[:, None], target, p[bi, ri])
        bump = ~legal & bool(self.cfg.horizon)  # POGEMA's rule: into a wall, the robot stays
        self.wall_moves += int(bump.sum())
        legal = legal | bump
        self.pos[ei, ri] = newp
        li_leg = lk[leg]
        self.steps[ei[leg], ri[leg], li_leg] += 1
        arrived = legal & (newp == goal[bi, ri]).all(1) & leg
        home = legal & ~leg & (newp == self.home[ei, ri]).all(1)  # back on its final goal
        timeout = leg & ~arrived & (self.steps[ei, ri, lk] >= 3 * self.length[ei, ri, lk])
        timeout &= not self.cfg.horizon
        failed = ~legal | timeout
        self.success[ei[arrived], ri[arrived], lk[arrived]] = True
        self.leg[ei[arrived], ri[arrived]] += 1
        done = arrived & (self.leg[ei, ri] >= self.g)
        self.status[ei[done], ri[done]] = FINISHED
        self.status[ei[failed], ri[failed]] = FAILED
        back = done | home
        self.home_at[ei[back], ri[back]] = self.t + 1
        if self.cfg.coordinating:  # priorities: reset on reaching a goal, else one step more
            self.away[ei, ri] += 1
            self.away[ei[arrived | home], ri[arrived | home]] = 0
        if self.trace is not None:
            self.trace.append(self.pos.copy())
            self.present_trace.append(self.status != FAILED)
        self.t += 1
        out = np.zeros((3,) + inp.acting.shape, bool)
        out[:, bi, ri] = arrived, ~legal, timeout & legal
        return out[0], out[1], out[2]

    def _optimal_taken(self, ei, ri, lk, pr, pc, ai) -> np.ndarray:
        """Whether each chosen action ``ai`` is optimal for its robot's leg at its cell (ASA)."""
        return ((self.optimal[ei, ri, lk, pr, pc] >> ai.astype(np.uint8)) & 1).astype(bool)

    def _coordinate(
        self, inp: StepInput, top: np.ndarray, scores: np.ndarray | None, walls, walls_sent, read
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """One joint move by PIBT (and the search, in stalled components): the robots' new
        cells ``(B, R, 2)``, whether each move is legal on the true map ``(B, R)`` (waits are),
        and the option each robot took."""
        t0 = time.perf_counter()
        e, p, alive, acting = inp.episodes, inp.pos, inp.alive, inp.acting
        b, r = acting.shape
        prefs = np.full((b, r, 9), -np.inf)
        if scores is None:  # plain actions: the action first, then wait
            prefs[np.arange(b)[:, None], np.arange(r)[None], top] = 1.0
            prefs[..., WAIT] = 0.0
        else:
            prefs[:] = scores
        prefs[~acting] = resting_scores(inp.obs, inp.window, p, self.cfg.move_rule)[~acting]
        priority = self.away[e] + self.tie[e]
        if self.cfg.central:
            group = np.where(alive, np.arange(b)[:, None], -1)
        else:
            group = components(inp.neighbours, alive)
            size = np.bincount(group[alive])[group[alive]]  # the records each robot floods
            self.coordination_bytes += int(size.sum()) * RECORD_BYTES
        taken = pibt(p, prefs, priority, alive, group, (self.h, self.w))
        if self.coordination_log is not None:
            self.coordination_log.append((p, prefs, priority, alive, group, taken))
        if self.search is not None and walls is not None:
            seen = inp.obs.astype(bool)
            taken, sizes = self.search.moves(
                e, p, inp.goal, alive, group, priority, walls, seen, taken, read
            )
            if not self.cfg.central:  # a searching member also floods its goal and its walls
                bits = walls_sent * (1 + (read is not None))  # a cell: wall, and read or guessed
                extra = GOAL_BYTES + (self.h * self.w * bits + 7) // 8
                self.coordination_bytes += sum(k * k for k in sizes) * extra
            self.search.record(e, alive, taken, prefs.argmax(-1), p, inp.goal)
        opt = np.where(alive, taken, WAIT)
        new = p + OPTIONS[opt]
        new, undone = resolve_conflicts(p, new, alive, priority)
        self.fallbacks += undone
        stayed = (new == p).all(-1)
        opt = np.where(stayed, WAIT, opt)
        bb, rr = np.nonzero(alive & ~stayed)
        legal = np.ones((b, r), bool)
        legal[bb, rr] = self.moves[e[bb], p[bb, rr, 0], p[bb, rr, 1], opt[bb, rr]]
        new = np.where(legal[..., None], new, p)
        if self.cfg.horizon and not legal.all():  # it stays (POGEMA): who followed it stays too
            new, _ = resolve_conflicts(p, new, alive, priority)
            opt = np.where((new == p).all(-1), WAIT, opt)
        self.coordination_seconds += time.perf_counter() - t0
        return new, legal, opt

    def _move_resting(self, e, inp, rb, rr, moved_to, legal) -> None:
        """Robots resting on their final goals that were pushed aside: they move (or, into a
        cell their noisy view showed free but is not, fail — under a horizon, stay); they plan
        their way back."""
        ok = legal[rb, rr]
        self.pos[e[rb[ok]], rr[ok]] = moved_to[rb[ok], rr[ok]]
        if self.cfg.horizon:  # POGEMA's rule: into a wall, the robot stays
            self.wall_moves += int((~ok).sum())
        else:
            self.status[e[rb[~ok]], rr[~ok]] = FAILED
        self.away[e[rb], rr] += 1

    def result(self) -> SimResult:
        """Outcomes so far."""
        on_home = (self.status == FINISHED) & (self.pos == self.home).all(-1)
        return SimResult(
            self.success,
            self.steps,
            self.length,
            np.concatenate(self.correct) if self.correct else np.zeros(0, bool),
            self.neighbour_sum / max(self.robot_steps, 1),
            self.robot_steps,
            np.stack(self.trace, 2) if self.trace is not None else None,
            self.blocked,
            on_home,
            np.where(on_home | self.was_home, self.home_at, -1),
            np.stack(self.present_trace, 2) if self.present_trace is not None else None,
            self.coordination_bytes / max(self.robot_steps, 1),
            self.fallbacks,
            self.horizon,
            self.wall_moves,
        )


def check_bodies(sc: Scenarios) -> None:
    """Robots with bodies cannot share a start cell or a final goal: a clear error otherwise."""
    for what, pts in (("start cell", sc.starts), ("final goal", sc.goals[:, :, -1])):
        key = pts[..., 0] * (1 << 20) + pts[..., 1]  # (N, R)
        srt = np.sort(key, 1)
        dup = (srt[:, 1:] == srt[:, :-1]).any(1)
        if dup.any():
            ep = int(np.flatnonzero(dup)[0])
            k = srt[ep, 1:][srt[ep, 1:] == srt[ep, :-1]][0]
            cell = (int(k >> 20), int(k & ((1 << 20) - 1)))
            raise D2M2NError(
                f"episode {ep}: two robots share the {what} {cell}; with collisions blocked "
                "robots have bodies and need their own"
            )


def simulate(
    sc: Scenarios,
    agent: Agent,
    cfg: WorldConfig = WorldConfig(),
    seed: int = 0,
    record_paths: bool = False,
) -> SimResult:
    """Run every episode of ``sc`` with ``agent``, all episodes in one batch."""
    world = World(sc, cfg, seed, record_paths)
    run_world(world, agent)
    return world.result()


def run_world(world: World, agent: Agent) -> None:
    """Step ``world`` with ``agent`` until no robot travels: its choice each step, and the
    walls it believes in where stalled components search (see :meth:`World.step`)."""
    cfg = world.cfg
    agent.reset(world.n, world.r, (world.h, world.w), cfg)
    choose = agent_choice(agent, cfg)
    walls = getattr(agent, "walls", None) if cfg.searching else None
    read = getattr(agent, "read", None) if cfg.searching else None
    sent = not getattr(agent, "knows_map", False)
    if world.search is not None:
        world.search.vote = bool(getattr(agent, "walls_vote", False))
    while world.running:
        step = world.observe()
        choice = choose(step)
        world.step(
            choice,
            walls(step) if walls is not None else None,
            sent,
            read(step) if read is not None else None,
        )


def agent_choice(agent: Agent, cfg: WorldConfig):
    """What the world asks of ``agent`` each step: its option scores when robots coordinate
    and the agent ranks its options (``scores``), else its actions."""
    if cfg.coordinating and hasattr(agent, "scores"):
        return agent.scores
    return agent.act
