"""The multi-robot world of SPEC §1, batched over episodes and robots (no torch, no Python objects
per robot), with a plain per-episode, per-robot, per-step reference beside it.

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
(as in the paper); ``collisions="block"`` makes a robot wait when its target cell holds another
robot that has not failed (robots move one after another in ascending id, so two robots never
share a cell — a vertex conflict — and never swap cells: each would find the other still in
place). A blocked move counts as a step of the leg and is counted (``blocked``). Noise is drawn
from one ``numpy`` Generator per episode (spawned from the seed), so results do not depend on how
episodes are batched.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

from d2m2n.errors import D2M2NError
from d2m2n.expert import expert_labels
from d2m2n.maps.scenarios import Scenarios, leg_lengths
from d2m2n.world import ACTIONS, allowed_moves, check_fov, move_allowed, window_masks

ACTIVE, FINISHED, FAILED = 0, 1, 2


@dataclass(frozen=True)
class WorldConfig:
    """Observation, communication and interaction rules of an evaluation."""

    fov: int = 7
    """Receptive field F = 2Z+1 (odd)."""
    comm_range: int = 8
    """Manhattan distance within which two robots are neighbours."""
    noise: float = 0.0
    """Per-step flip probability of each observed cell."""
    collisions: str = "ignore"
    """ignore (robots may share a cell, as in the paper) or block (wait when the target is taken)."""
    corner_cutting: bool = True
    """Diagonal moves between two occupied orthogonal cells (see d2m2n.world)."""

    def check(self) -> None:
        check_fov(self.fov)
        if self.comm_range < 0:
            raise D2M2NError(f"communication range must be >= 0, got {self.comm_range}")
        if not (0.0 <= self.noise <= 1.0) or not np.isfinite(self.noise):
            raise D2M2NError(f"noise must lie in [0, 1], got {self.noise}")
        if self.collisions not in ("ignore", "block"):
            raise D2M2NError(f"collisions must be 'ignore' or 'block', got {self.collisions!r}")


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
    """The protocol every multi-robot agent implements."""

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
    blocked: int = 0  # legal moves that waited for another robot (collisions="block")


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
        self.sc, self.cfg = sc, cfg
        n, r, g, _ = sc.goals.shape
        h, w = sc.grids.shape[1:]
        self.n, self.r, self.g, self.h, self.w = n, r, g, h, w
        self.rngs = episode_generators(seed, n)
        self.length = leg_lengths(sc, cfg.corner_cutting)  # (N, R, G)
        self.optimal = expert_labels(
            np.repeat(sc.grids, r * g, axis=0), sc.goals.reshape(-1, 2), cfg.corner_cutting
        ).optimal.reshape(n, r, g, h, w)
        self.moves = allowed_moves(sc.grids, cfg.corner_cutting)  # (N, H, W, 8)
        self.pos = sc.starts.copy()  # (N, R, 2)
        self.leg = np.zeros((n, r), np.int64)
        self.steps = np.zeros((n, r, g), np.int64)
        self.success = np.zeros((n, r, g), bool)
        self.status = np.full((n, r), ACTIVE)
        self.eye = np.eye(r, dtype=bool)
        self.correct: list[np.ndarray] = []
        self.trace = [self.pos.copy()] if record_paths else None
        self.neighbour_sum = 0
        self.robot_steps = 0
        self.blocked = 0
        self.t = 0
        self._last: StepInput | None = None

    @property
    def running(self) -> bool:
        """True while some robot is still travelling."""
        return bool((self.status == ACTIVE).any())

    def observe(self) -> StepInput:
        """Observations, neighbours and current goals of the running episodes (draws the noise)."""
        cfg, g = self.cfg, self.g
        e = np.flatnonzero((self.status == ACTIVE).any(1))  # running episodes
        p = self.pos[e]
        acting = self.status[e] == ACTIVE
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

    def step(self, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Apply actions ``(B, R)`` for the episodes of the last :meth:`observe`.

        Returns ``(arrived, crashed, timed_out)``, each ``(B, R)`` bool: on this step a robot
        reached its current goal / moved into an obstacle / ran out of steps on its leg.
        """
        inp = self._last
        if inp is None:
            raise RuntimeError("World.step() before World.observe()")
        self._last = None
        e, p, goal, acting, alive = inp.episodes, inp.pos, inp.goal, inp.acting, inp.alive
        li = np.minimum(self.leg[e], self.g - 1)
        a = np.asarray(actions, dtype=np.int64)  # (B, R)
        bi, ri = np.nonzero(acting)
        ai = np.clip(a[bi, ri], 0, 7)
        ei = e[bi]
        lk = li[bi, ri]
        pr, pc = p[bi, ri, 0], p[bi, ri, 1]
        self.correct.append(
            ((self.optimal[ei, ri, lk, pr, pc] >> ai.astype(np.uint8)) & 1).astype(bool)
        )
        legal = self.moves[ei, pr, pc, ai]
        target = p[bi, ri] + ACTIONS[ai]
        if self.cfg.collisions == "block":
            legal_move = _block(p, bi, ri, target, legal, alive)
            self.blocked += int((legal & ~legal_move).sum())
        else:
            legal_move = legal
        newp = np.where(legal_move[:, None], target, p[bi, ri])
        self.pos[ei, ri] = newp
        self.steps[ei, ri, lk] += 1
        arrived = legal & (newp == goal[bi, ri]).all(1)
        timeout = ~arrived & (self.steps[ei, ri, lk] >= 3 * self.length[ei, ri, lk])
        failed = ~legal | timeout
        self.success[ei[arrived], ri[arrived], lk[arrived]] = True
        self.leg[ei[arrived], ri[arrived]] += 1
        done = arrived & (self.leg[ei, ri] >= self.g)
        self.status[ei[done], ri[done]] = FINISHED
        self.status[ei[failed], ri[failed]] = FAILED
        if self.trace is not None:
            self.trace.append(self.pos.copy())
        self.t += 1
        out = np.zeros((3,) + acting.shape, bool)
        out[0, bi, ri] = arrived
        out[1, bi, ri] = ~legal
        out[2, bi, ri] = timeout & legal
        return out[0], out[1], out[2]

    def result(self) -> SimResult:
        """Outcomes so far."""
        return SimResult(
            self.success,
            self.steps,
            self.length,
            np.concatenate(self.correct) if self.correct else np.zeros(0, bool),
            self.neighbour_sum / max(self.robot_steps, 1),
            self.robot_steps,
            np.stack(self.trace, 2) if self.trace is not None else None,
            self.blocked,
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
    agent.reset(world.n, world.r, (world.h, world.w), cfg)
    while world.running:
        world.step(agent.act(world.observe()))
    return world.result()


def _block(p, bi, ri, target, legal, alive) -> np.ndarray:
    """With blocking: robots move in ascending id; a target cell held by another robot that has
    not failed waits. One pass per robot id, batched over the episodes (a robot appears once per
    episode, so this is the one-robot-at-a-time rule of :func:`simulate_reference`)."""
    ok = legal.copy()
    cur = p.copy()  # (B, R, 2) positions as they are updated, robot by robot
    for i in np.unique(ri):  # ascending
        k = np.flatnonzero((ri == i) & ok)  # robot i's legal moves, one per episode
        b = bi[k]
        hit = (cur[b] == target[k][:, None, :]).all(-1) & alive[b]  # (m, R)
        hit[:, i] = False
        wait = hit.any(1)
        ok[k[wait]] = False
        go = k[~wait]
        cur[bi[go], i] = target[go]
    return ok


def simulate_reference(
    sc: Scenarios,
    agent: Agent,
    cfg: WorldConfig = WorldConfig(),
    seed: int = 0,
    record_paths: bool = False,
) -> SimResult:
    """The plain reference: one episode at a time, one robot at a time, one step at a time."""
    cfg.check()
    n, r, g, _ = sc.goals.shape
    h, w = sc.grids.shape[1:]
    z = cfg.fov // 2
    rngs = episode_generators(seed, n)
    length = leg_lengths(sc, cfg.corner_cutting)
    success = np.zeros((n, r, g), bool)
    steps = np.zeros((n, r, g), np.int64)
    correct: list[bool] = []
    neighbour_sum = robot_steps = blocked = 0
    agent.reset(n, r, (h, w), cfg)  # agent state is indexed by episode, as in the batched run
    traces = []
    for ep in range(n):
        grid = sc.grids[ep]
        pos = [tuple(int(x) for x in sc.starts[ep, i]) for i in range(r)]
        leg = [0] * r
        status = [ACTIVE] * r
        opt = [
            [
                expert_labels(grid[None], sc.goals[ep, i, k][None], cfg.corner_cutting).optimal[0]
                for k in range(g)
            ]
            for i in range(r)
        ]
        t = 0
        trace = [list(pos)]
        while ACTIVE in status:
            obs = np.zeros((1, r, h, w), np.uint8)
            window = np.zeros((1, r, h, w), bool)
            draws = rngs[ep].random((r, cfg.fov, cfg.fov)) < cfg.noise if cfg.noise > 0 else None
            for i in range(r):
                if status[i] == FAILED:
                    continue
                for di in range(cfg.fov):
                    for dj in range(cfg.fov):
                        rr, cc = pos[i][0] - z + di, pos[i][1] - z + dj
                        if 0 <= rr < h and 0 <= cc < w:
                            window[0, i, rr, cc] = True
                            v = int(grid[rr, cc])
                            if draws is not None and draws[i, di, dj]:
                                v = 1 - v
                            obs[0, i, rr, cc] = v
            adj = np.zeros((1, r, r), bool)
            for i in range(r):
                for j in range(r):
                    if i != j and status[i] != FAILED and status[j] != FAILED:
                        d = abs(pos[i][0] - pos[j][0]) + abs(pos[i][1] - pos[j][1])
                        adj[0, i, j] = d <= cfg.comm_range
            neighbour_sum += int(adj.sum())
            robot_steps += sum(s != FAILED for s in status)
            goal = np.array([[sc.goals[ep, i, min(leg[i], g - 1)] for i in range(r)]])
            acting = np.array([[s == ACTIVE for s in status]])
            alive = np.array([[s != FAILED for s in status]])
            a = agent.act(
                StepInput(t, np.array([ep]), obs, window, np.array([pos]), goal, adj, acting, alive)
            )
            alive_now = [st != FAILED for st in status]  # who blocks: alive at the step's start
            for i in range(r):
                if status[i] != ACTIVE:
                    continue
                act = int(a[0, i])
                k = leg[i]
                correct.append(bool(opt[i][k][pos[i]] >> act & 1))
                dr, dc = (int(x) for x in ACTIONS[act])
                legal = move_allowed(grid, pos[i][0], pos[i][1], act, cfg.corner_cutting)
                target = (pos[i][0] + dr, pos[i][1] + dc)
                moved = legal
                if legal and cfg.collisions == "block":
                    moved = not any(pos[j] == target and alive_now[j] for j in range(r) if j != i)
                    blocked += not moved
                if moved:
                    pos[i] = target
                steps[ep, i, k] += 1
                goal_k = tuple(int(x) for x in sc.goals[ep, i, k])
                if legal and pos[i] == goal_k:
                    success[ep, i, k] = True
                    leg[i] += 1
                    if leg[i] == g:
                        status[i] = FINISHED
                elif not legal or steps[ep, i, k] >= 3 * length[ep, i, k]:
                    status[i] = FAILED
            trace.append(list(pos))
            t += 1
        traces.append(np.array(trace))  # (T_ep + 1, R, 2)
    paths = None
    if record_paths:  # padded with each episode's final positions, as the batched run leaves them
        tmax = max(len(x) for x in traces)
        paths = np.stack([np.concatenate([x, np.repeat(x[-1:], tmax - len(x), 0)]) for x in traces])
        paths = paths.transpose(0, 2, 1, 3)  # (N, R, T+1, 2)
    return SimResult(
        success,
        steps,
        length,
        np.array(correct, bool),
        neighbour_sum / max(robot_steps, 1),
        robot_steps,
        paths,
        blocked,
    )
