"""Paths files: every robot's position at every step, replayed without the simulator.

A paths file is an ``.npz`` with

- ``positions`` int ``(episodes, robots, steps + 1, 2)``: ``(row, col)`` at each step (step 0 is the
  start; after an episode ends, its last positions repeat);
- ``present`` bool ``(episodes, robots, steps + 1)``: whether the robot stands on the map then (a
  robot that moved into an obstacle or ran out of steps leaves it);
- ``meta``: a JSON string (agent, world rules, seed, version).

:func:`check_paths` replays such a file against its scenarios and the world's rules alone — moves
of at most one cell in the eight directions (or a wait), never onto an obstacle or off the map,
no robot appearing, and with bodies no two robots in one cell, no swap, no two crossing one 2×2
square diagonally — and recomputes the metrics from the positions: the multi-robot path-finding
benchmark's CSR (every robot of an episode on its final goal at the end), ISR (the share of
robots on their final goals at the end, having visited their goals in order), sum of costs and
makespan (over the episodes every robot solved: a robot's cost is the step it last arrived on its
final goal), and SPL (a leg succeeds when its goal is reached within 3 × its BFS length).
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from d2m2n import metrics
from d2m2n.configs.evaluate import CheckPathsConfig
from d2m2n.errors import D2M2NError, Failed
from d2m2n.io import atomic_save, atomic_write_json
from d2m2n.world.coordination import conflicts
from d2m2n.world.grid import NO_DIAGONALS, move_allowed
from d2m2n.world.scenarios import Scenarios, leg_lengths, load_scenarios


def save_paths(path: str | Path, positions: np.ndarray, present: np.ndarray, meta: dict) -> None:
    """Write a paths file atomically."""
    arrays = {
        "positions": np.asarray(positions, np.int32),
        "present": np.asarray(present, bool),
        "meta": np.array(json.dumps(meta)),
    }
    atomic_save(path, lambda f: np.savez_compressed(f, **arrays))


def load_paths(path: str | Path) -> tuple[np.ndarray, np.ndarray, dict]:
    """Read and check a paths file: ``positions``, ``present``, ``meta``."""
    p = Path(path)
    if not p.is_file():
        raise D2M2NError(f"{p}: no such paths file")
    try:
        with np.load(p, allow_pickle=False) as z:
            pos, present = z["positions"], z["present"]
            meta = json.loads(str(z["meta"])) if "meta" in z else {}
    except (OSError, ValueError, KeyError) as exc:
        raise D2M2NError(f"{p}: not a paths file ({exc})") from None
    if pos.ndim != 4 or pos.shape[-1] != 2 or present.shape != pos.shape[:3]:
        raise D2M2NError(
            f"{p}: 'positions' must be (episodes, robots, steps + 1, 2) and 'present' "
            f"(episodes, robots, steps + 1), got {pos.shape} and {present.shape}"
        )
    return pos.astype(np.int64), present.astype(bool), meta


@dataclass
class PathsReport:
    """What :func:`check_paths` found."""

    conflicts: list[tuple] = field(default_factory=list)  # (episode, step, kind, i, j)
    violations: list[tuple] = field(default_factory=list)  # (episode, step, kind, robot)
    metrics: dict = field(default_factory=dict)

    @property
    def ok(self) -> bool:
        return not self.conflicts and not self.violations


def report_lines(rep: PathsReport) -> str:
    """What ``d2m2n check-paths`` prints: every conflict and violation, then the metrics."""
    lines = [
        f"episode {e} step {t}: {k} conflict, robots {i} and {j}" for e, t, k, i, j in rep.conflicts
    ]
    lines += [f"episode {e} step {t}: robot {i} {k}" for e, t, k, i in rep.violations]
    m = rep.metrics
    lines.append(
        f"{len(rep.conflicts)} conflicts, {len(rep.violations)} rule violations; csr {m['csr']:.4f}"
        f"  isr {m['isr']:.4f}  spl {m['spl']:.4f}  sum of costs {m['sum_of_costs']}  makespan "
        f"{m['makespan']} ({m['solved_episodes']} solved episodes)"
    )
    return "\n".join(lines)


def check_paths(
    positions: np.ndarray,
    present: np.ndarray,
    sc: Scenarios,
    bodies: bool = True,
    corner_cutting: bool = True,
    horizon: int = 0,
) -> PathsReport:
    """Replay ``positions`` / ``present`` against ``sc`` (plain loops, independent of the
    simulator); with ``bodies`` robots may not collide. See the module docstring."""
    n, r, t1, _ = positions.shape
    if (n, r) != sc.starts.shape[:2]:
        raise D2M2NError(
            f"the paths hold {n} episodes x {r} robots, the scenarios {sc.episodes} x {sc.robots}"
        )
    if t1 < 1:
        raise D2M2NError("the paths hold no step")
    rep = PathsReport()
    h, w = sc.grids.shape[1:]
    for e in range(n):
        grid = sc.grids[e]
        for i in range(r):
            if not present[e, i, 0] or tuple(positions[e, i, 0]) != tuple(sc.starts[e, i]):
                rep.violations.append((e, 0, "not at its start", i))
        for t in range(t1 - 1):
            for i in range(r):
                if not present[e, i, t + 1]:
                    continue
                if not present[e, i, t]:
                    rep.violations.append((e, t + 1, "appears", i))
                    continue
                (r0, c0), (r1, c1) = positions[e, i, t], positions[e, i, t + 1]
                dr, dc = int(r1 - r0), int(c1 - c0)
                if not (0 <= r1 < h and 0 <= c1 < w) or grid[r1, c1]:
                    rep.violations.append((e, t + 1, "on an obstacle or off the map", i))
                elif max(abs(dr), abs(dc)) > 1:
                    rep.violations.append((e, t + 1, "jumps", i))
                elif corner_cutting == NO_DIAGONALS and dr and dc:
                    rep.violations.append((e, t + 1, "moves diagonally (four moves)", i))
                elif (dr, dc) != (0, 0) and not move_allowed(
                    grid, int(r0), int(c0), _action(dr, dc), corner_cutting
                ):
                    rep.violations.append((e, t + 1, "cuts a corner", i))
            if bodies:
                both = present[e, :, t] & present[e, :, t + 1]
                for kind, i, j in conflicts(positions[e, :, t], positions[e, :, t + 1], both):
                    rep.conflicts.append((e, t + 1, kind, i, j))
    rep.metrics = path_metrics(positions, present, sc, corner_cutting, horizon)
    return rep


def _action(dr: int, dc: int) -> int:
    from d2m2n.world.grid import ACTIONS

    return int(np.flatnonzero((ACTIONS == (dr, dc)).all(1))[0])


def path_metrics(
    positions: np.ndarray,
    present: np.ndarray,
    sc: Scenarios,
    corner_cutting: bool = True,
    horizon: int = 0,
) -> dict:
    """CSR, ISR, sum of costs, makespan, SPL and success rate from positions alone (``horizon``
    N > 0: the MAPF rule, where no leg runs out of steps; the metrics of :func:`team_metrics`)."""
    n, r, t1, _ = positions.shape
    g = sc.goals_per_robot
    length = leg_lengths(sc, corner_cutting)  # (N, R, G)
    success = np.zeros((n, r, g), bool)
    taken = np.zeros((n, r, g), np.int64)
    on_goal = np.zeros((n, r), bool)
    cost = np.full((n, r), -1, np.int64)
    for e in range(n):
        for i in range(r):
            leg, start, failed = 0, 0, False
            for t in range(1, t1):
                if leg == g or failed:
                    break
                if not present[e, i, t]:
                    failed = True
                    taken[e, i, leg] = t - start
                    break
                if tuple(positions[e, i, t]) == tuple(sc.goals[e, i, leg]):
                    taken[e, i, leg] = t - start
                    success[e, i, leg] = horizon > 0 or t - start <= 3 * length[e, i, leg]
                    failed = not success[e, i, leg]
                    leg, start = leg + 1, t
            if leg < g and not failed:
                taken[e, i, leg] = t1 - 1 - start
            home = tuple(sc.goals[e, i, -1])
            if not success[e, i].all() or not present[e, i, -1]:
                continue
            on_goal[e, i] = tuple(positions[e, i, -1]) == home
            t = t1 - 1 if on_goal[e, i] else t1 - 2  # pushed off at the last step: POGEMA's cost
            if on_goal[e, i] or (t >= start and tuple(positions[e, i, t]) == home):
                while t > start and tuple(positions[e, i, t - 1]) == home:
                    t -= 1
                cost[e, i] = t
    return team_metrics(on_goal, cost, horizon) | {
        "spl": metrics.spl(success, length, taken),
        "success_rate": metrics.success_rate(success),
    }


def team_metrics(on_goal: np.ndarray, goal_time: np.ndarray, horizon: int = 0) -> dict:
    """The simulator's CSR, ISR, sum of costs and makespan (the same rules as
    :func:`path_metrics`) from each robot's end state ``(N, R)`` and last arrival step.

    CSR: the share of episodes with every robot on its goal at the end; ISR: the share of robots
    on their goals at the end. Under the budgets (``horizon`` 0) the sum of costs and makespan
    are means over the solved episodes. Under a horizon they are POGEMA's: a robot's cost is its
    last arrival step (``goal_time``, kept too for a robot pushed off at the very last step, as
    POGEMA's wrapper keeps it), else the horizon, and the means run over every episode; the
    per-episode values are under ``per_episode``."""
    solved = on_goal.all(1)
    out = {"csr": float(solved.mean()), "isr": float(on_goal.mean())}
    if horizon:
        cost = np.where(goal_time >= 0, goal_time, horizon)
        soc, span = cost.sum(1), cost.max(1)
        each = {"csr": solved.astype(float), "isr": on_goal.mean(1), "sum_of_costs": soc}
        return out | {
            "sum_of_costs": float(soc.mean()),
            "makespan": float(span.mean()),
            "solved_episodes": int(solved.sum()),
            "per_episode": {k: v.tolist() for k, v in (each | {"makespan": span}).items()},
        }
    return out | {
        "sum_of_costs": float(goal_time[solved].sum(1).mean()) if solved.any() else None,
        "makespan": float(goal_time[solved].max(1).mean()) if solved.any() else None,
        "solved_episodes": int(solved.sum()),
    }


def command(scenarios: Path, cfg: CheckPathsConfig, json_out: Path | None) -> str:
    """``d2m2n check-paths``: replay ``cfg.paths`` against ``scenarios`` (the corner rule: the
    file's, unless ``cfg.corner_cutting`` is off); writes the metrics and counts to ``json_out``
    (if given); returns the report's lines, or raises :class:`Failed` with them when a rule was
    broken."""
    pos, present, meta = load_paths(Path(cfg.paths))
    world = meta.get("world", {})
    rule = NO_DIAGONALS if world.get("moves", 8) == 4 else world.get("corner_cutting", True)
    cc = rule if rule == NO_DIAGONALS else cfg.corner_cutting and rule
    rep = check_paths(
        pos, present, load_scenarios(scenarios), cfg.bodies, cc, world.get("horizon", 0)
    )
    counts = {"conflicts": len(rep.conflicts), "violations": len(rep.violations)}
    if json_out is not None:
        atomic_write_json(json_out, rep.metrics | counts)
    if not rep.ok:
        raise Failed(report_lines(rep))
    return report_lines(rep)
