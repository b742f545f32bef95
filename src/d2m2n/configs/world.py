"""The world's rules an evaluation runs under: :class:`WorldConfig`, read by the simulator
(:mod:`d2m2n.world.sim`) and by every command that rolls robots out."""

from __future__ import annotations

import math
from dataclasses import dataclass

from d2m2n.configs import option
from d2m2n.errors import D2M2NError


def check_fov(fov: int) -> None:
    """A field of view is a positive odd side ``F = 2Z + 1``; a clear error otherwise."""
    if fov < 1 or fov % 2 == 0:
        raise D2M2NError(f"field of view must be a positive odd number (2Z+1), got {fov}")


COORDINATION = ("auto", "lacam", "lacam-central", "pibt", "pibt-central", "none")
"""The coordination rules under blocking (see :attr:`WorldConfig.coordination`)."""

SEARCH = ("stall", "start")
"""When a component searches under the lacam rules (see :attr:`WorldConfig.search`)."""


@dataclass(frozen=True)
class WorldConfig:
    """Observation, communication and interaction rules of an evaluation."""

    fov: int = option(7, "Receptive field F = 2Z+1 (odd).")
    comm_range: int = option(8, "Manhattan distance within which two robots are neighbours.")
    noise: float = option(0.0, "Per-step flip probability of each observed cell.")
    collisions: str = option(
        "ignore",
        "ignore (robots may share a cell, as in the paper) or block (robots have bodies).",
    )
    corner_cutting: bool = option(
        True,
        "Diagonal moves between two occupied orthogonal cells (see d2m2n.world.grid).",
    )
    coordination: str = option(
        "auto",
        "Under blocking: pibt (priority inheritance with backtracking among the robots that can "
        "communicate), lacam (the same, and a search over joint moves in a component that "
        "stalls), pibt-central / lacam-central (the same rules over the whole team, references "
        "that ignore range), none (the freeze rule: a move into a held cell waits) or auto (lacam "
        "under a --horizon, pibt under the 3 x L budgets: where each brings more teams home).",
    )
    search: str = option(
        "stall",
        "Under the lacam rules, when a component searches its joint moves: stall (once a member "
        "stalls; PIBT alone until then) or start (from the first step: every component follows "
        "a joint plan; a lower sum of costs, more CPU a step).",
    )

    moves: int = option(
        8,
        "8: eight moves and wait; 4: four moves and wait, no diagonal (POGEMA's actions; the "
        "expert, the Oracles and the BFS agents plan them, a VIN or MAGAT choosing a diagonal "
        "moves into a wall).",
    )
    horizon: int = option(
        0,
        "0: each leg has 3 × L steps (the SPL rule; a robot out of steps fails). N > 0: the MAPF "
        "rule: no leg runs out of steps, every robot stays on the map until step N, and an "
        "episode ends when every robot stands on its final goal.",
    )

    def check(self) -> None:
        check_fov(self.fov)
        if self.moves not in (4, 8):
            raise D2M2NError(f"moves must be 4 or 8, got {self.moves}")
        if self.horizon < 0:
            raise D2M2NError(f"horizon must be >= 0 (0: the 3 x L budgets), got {self.horizon}")
        if self.comm_range < 0:
            raise D2M2NError(f"communication range must be >= 0, got {self.comm_range}")
        if not (0.0 <= self.noise <= 1.0) or not math.isfinite(self.noise):
            raise D2M2NError(f"noise must lie in [0, 1], got {self.noise}")
        if self.collisions not in ("ignore", "block"):
            raise D2M2NError(f"collisions must be 'ignore' or 'block', got {self.collisions!r}")
        if self.coordination not in COORDINATION:
            raise D2M2NError(
                f"coordination must be one of {', '.join(COORDINATION)}, got {self.coordination!r}"
            )
        if self.search not in SEARCH:
            raise D2M2NError(f"search must be one of {', '.join(SEARCH)}, got {self.search!r}")

    @property
    def move_rule(self) -> bool | str:
        """The corner rule every move, BFS and check follows: ``corner_cutting``, or with four
        moves ``"no-diagonals"`` (:data:`d2m2n.world.grid.NO_DIAGONALS`)."""
        return "no-diagonals" if self.moves == 4 else self.corner_cutting

    @property
    def coordinating(self) -> bool:
        """True when the robots coordinate their moves (blocking, any rule but the freeze)."""
        return self.collisions == "block" and self.rule != "none"

    @property
    def rule(self) -> str:
        """The coordination, ``auto`` resolved."""
        if self.coordination == "auto":
            return "lacam" if self.horizon else "pibt"
        return self.coordination

    @property
    def searching(self) -> bool:
        """True when stalled components search over joint moves (the lacam rules)."""
        return self.coordinating and self.rule.startswith("lacam")

    @property
    def central(self) -> bool:
        """True when the rule runs over the whole team, ignoring range."""
        return self.rule.endswith("-central")
