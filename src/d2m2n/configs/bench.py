"""The configs of ``d2m2n bench …``: each benchmark's options, ours against a reference measured
in the same run."""

from __future__ import annotations

from dataclasses import dataclass

from d2m2n.configs import option
from d2m2n.errors import D2M2NError


@dataclass(frozen=True)
class BenchExpertConfig:
    """Batched BFS expert labels vs scipy.sparse.csgraph BFS per map, same maps, same run."""

    quick: bool = option(False, "500 maps instead of 4000.")

    seed: int = option(0, "Seed of every random draw: same seed, same result.")

    size: int = option(16, "Map side (COMPLEX).")


@dataclass(frozen=True)
class BenchSimConfig:
    """Batched multi-robot simulator vs the plain per-robot reference loop, same run."""

    quick: bool = option(False, "40 episodes instead of 200.")

    agent: str = option("d2m2n", "d2m2n (the default; 16x16 only), oracle or expert.")

    seed: int = option(0, "Seed of every random draw: same seed, same result.")

    repeat: int = option(1, "Rounds of both loops, alternately; medians.")

    size: int = option(16, "Map side (COMPLEX); d2m2n needs 16.")

    robots: int = option(4, "Robots per episode.")


@dataclass(frozen=True)
class BenchCoordinationConfig:
    """The coordination's (and the search's) share of a run's time, and batched PIBT vs the
    plain rule, same run."""

    quick: bool = option(False, "2 episodes instead of 8.")

    agent: str = option("d2m2n", "d2m2n, d2m2n-own, oracle, expert or magat.")

    size: int = option(64, "Map side (COMPLEX).")

    robots: int = option(64, "Robots per episode.")

    seed: int = option(0, "Seed of every random draw: same seed, same result.")

    map: str = option(
        "",
        "A MAPF-benchmark map (e.g. maze-32-32-2): its first .scen files instead of COMPLEX maps "
        "(--size is then the map's).",
    )

    coordination: str = option(
        "lacam",
        "The rule timed: lacam (PIBT, and the search where a component stalls) or pibt.",
    )


@dataclass(frozen=True)
class BenchPlanConfig:
    """Planning per robot-step: the local planner against the full-map VIN, and both SPLs."""

    quick: bool = option(False, "1 episode instead of 2.")

    size: int = option(256, "Map side (COMPLEX).")

    robots: int = option(32, "Robots per episode.")

    full_steps: int = option(2, "Steps the full-map VIN is timed on.")

    seed: int = option(0, "Seed of every random draw: same seed, same result.")


@dataclass(frozen=True)
class BenchVINConfig:
    """VIN inference FLOP rate at 16/32/64 against the measured dense-matmul peak, same run."""

    quick: bool = option(False, "A quarter of the maps per size.")

    seed: int = option(0, "Seed of every random draw: same seed, same result.")

    repeat: int = option(3, "Timed passes per size (the best counts).")

    def check(self) -> None:
        if self.repeat < 1:
            raise D2M2NError(f"repeat must be at least 1, got {self.repeat}")


@dataclass(frozen=True)
class BenchTrainConfig:
    """VIN training: project recipe vs the paper's, same data, same wall-clock budget."""

    quick: bool = option(False, "3 minutes per recipe, not 30.")

    budget_minutes: float | None = option(
        None, "Minutes per recipe (overrides --quick).", "--budget"
    )

    seed: int = option(0, "Seed of every random draw: same seed, same result.")
