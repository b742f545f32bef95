"""Full-observability rollouts: every robot plans on the true map, independently of the others.

The single-robot setting of the paper's Table "vin_res" (E2), batched over episodes and robots.
Rules (docs/world.md): a leg succeeds when the robot reaches its goal within ``3 × L`` steps (``L``
= BFS length from where the leg started); moving into an obstacle or off the map fails it; a
revisited cell within a leg is a cyclic deadlock (same input, same action) and fails it at once.
Legs run in order and a failed leg fails the rest. The multi-robot, partially observed world is
:mod:`d2m2n.world.sim`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

from d2m2n.world.expert import expert_labels
from d2m2n.world.grid import ACTIONS, allowed_moves
from d2m2n.world.scenarios import Scenarios, leg_lengths


class FullObservabilityPolicy(Protocol):
    """What a rollout needs from an agent that sees the whole map.

    An agent may also define ``plan(grids, goals) -> (B, H, W)`` actions for every cell; the
    input does not change during a leg, so the rollout then plans once per leg and reads it off.
    """

    def act(self, grids: np.ndarray, pos: np.ndarray, goals: np.ndarray) -> np.ndarray:
        """Actions ``(B,)`` int in 0..7 for maps ``(B, H, W)``, positions and goals ``(B, 2)``."""
        ...


@dataclass(frozen=True)
class RolloutResult:
    """Per-leg outcomes of a batch of episodes."""

    success: np.ndarray  # (N, R, G) bool
    steps: np.ndarray  # (N, R, G) int, steps taken on the leg (0 for legs never started)
    shortest: np.ndarray  # (N, R, G) int, BFS length L of the leg
    correct: np.ndarray  # (D,) bool, one per decision: action in the true optimal set
    paths: list[np.ndarray] | None = None  # per (episode, robot): (T+1, 2) visited cells


def rollout_full_observability(
    sc: Scenarios,
    policy: FullObservabilityPolicy,
    corner_cutting: bool = True,
    deadlock: bool = True,
    record_paths: bool = False,
) -> RolloutResult:
    """Roll ``policy`` out on every (episode, robot) of ``sc``, all at once."""
    n, r, g, _ = sc.goals.shape
    e = n * r
    ep = np.repeat(np.arange(n), r)  # (E,) episode of each entry
    goals = sc.goals.reshape(e, g, 2)
    length = leg_lengths(sc, corner_cutting).reshape(e, g)  # (E, G)
    # Optimal sets of every (entry, leg), for the ASA of each decision.
    optimal = expert_labels(
        np.repeat(sc.grids[ep], g, axis=0), goals.reshape(-1, 2), corner_cutting
    ).optimal.reshape(e, g, *sc.grids.shape[1:])  # (E, G, H, W)
    moves = allowed_moves(sc.grids, corner_cutting)  # (N, H, W, 8)
    pos = sc.starts.reshape(e, 2).copy()
    leg = np.zeros(e, np.int64)
    steps = np.zeros((e, g), np.int64)
    success = np.zeros((e, g), bool)
    active = np.ones(e, bool)
    visited = np.zeros((e,) + sc.grids.shape[1:], bool)  # (E, H, W), cleared at each leg start
    visited[np.arange(e), pos[:, 0], pos[:, 1]] = True
    correct: list[np.ndarray] = []
    trace = [pos.copy()] if record_paths else None
    planner = getattr(policy, "plan", None)
    plans = np.zeros((e,) + sc.grids.shape[1:], np.int64) if planner else None  # (E, H, W)
    stale = np.ones(e, bool)  # entries whose leg changed since their plan was made
    while active.any():
        i = np.flatnonzero(active)
        li = leg[i]
        if plans is not None:
            j = i[stale[i]]
            if j.size:
                plans[j] = planner(sc.grids[ep[j]], goals[j, leg[j]])
                stale[j] = False
            a = plans[i, pos[i, 0], pos[i, 1]]
        else:
            a = np.asarray(policy.act(sc.grids[ep[i]], pos[i], goals[i, li]), dtype=np.int64)
        a = np.clip(a, 0, 7)  # an expert "no action" (-1) can only occur at the goal itself
        pr, pc = pos[i, 0], pos[i, 1]
        correct.append(((optimal[i, li, pr, pc] >> a.astype(np.uint8)) & 1).astype(bool))
        legal = moves[ep[i], pr, pc, a]
        pos[i] = np.where(legal[:, None], pos[i] + ACTIONS[a], pos[i])
        steps[i, li] += 1
        arrived = legal & (pos[i] == goals[i, li]).all(1)
        looped = legal & ~arrived & visited[i, pos[i, 0], pos[i, 1]]
        if not deadlock:
            looped[:] = False
        timeout = ~arrived & (steps[i, li] >= 3 * length[i, li])
        visited[i, pos[i, 0], pos[i, 1]] = True
        failed = ~legal | looped | timeout
        success[i[arrived], li[arrived]] = True
        nxt = i[arrived]
        leg[nxt] += 1
        finished = nxt[leg[nxt] >= g]
        active[finished] = False
        cont = nxt[leg[nxt] < g]
        stale[cont] = True
        visited[cont] = False
        visited[cont, pos[cont, 0], pos[cont, 1]] = True
        active[i[failed]] = False  # later legs stay unsuccessful
        if trace is not None:
            trace.append(pos.copy())
    paths = None
    if trace is not None:
        t = np.stack(trace, 1)  # (E, T+1, 2)
        paths = [_dedupe_tail(t[k]) for k in range(e)]
    return RolloutResult(
        success.reshape(n, r, g),
        steps.reshape(n, r, g),
        length.reshape(n, r, g),
        np.concatenate(correct) if correct else np.zeros(0, bool),
        paths,
    )


def _dedupe_tail(p: np.ndarray) -> np.ndarray:
    """Drop the repeated cells a finished robot leaves at the end of its trace."""
    end = len(p)
    while end > 1 and (p[end - 1] == p[end - 2]).all():
        end -= 1
    return p[:end]
