"""The configs of the data commands: ``d2m2n generate`` and ``d2m2n labels``."""

from __future__ import annotations

from dataclasses import dataclass

from d2m2n.configs import check_choice, flag, option
from d2m2n.errors import D2M2NError

GENERATORS = ("simple", "complex")
"""The paper's two map generators: tetrominoes (SIMPLE) and floorplans (COMPLEX)."""
STYLES = ("project", "authors")
"""COMPLEX floorplan styles: this project's generator, or the authors' (d2m2n.maps.generators)."""
PAIR_RULES = ("simple", "complex", "any")
"""The (start, goal) rules: a BFS length under 1.5 × the Manhattan distance (SIMPLE), at least
twice it (COMPLEX), or any reachable pair."""
PROTOCOLS = ("walks", "windows", "subsets")
"""How partial views are made: what robots see along walks (the views the memory meets in an
episode), random rectangular windows of the map, or random subsets of its cells (the paper's E1:
"random subsets or windows from the COMPLEX dataset")."""
DATASETS = ("simple", "complex", "movingai", "mapf", "pogema")
"""What ``d2m2n generate`` makes: the paper's two generators, crops of a .map, a whole .map,
POGEMA's instances."""


def check_dataset(dataset: str) -> None:
    """A map generator's name (:data:`GENERATORS`); a clear error otherwise."""
    check_choice(dataset, GENERATORS, "dataset")


def check_protocol(protocol: str) -> None:
    """One line naming the protocols when ``protocol`` is not one of them."""
    check_choice(protocol, PROTOCOLS, flag("protocol"))


@dataclass(frozen=True)
class GenerateConfig:
    """Generate a scenario file: maps, starts and goal chains obeying the dataset's rule."""

    dataset: str = option(
        "complex",
        "simple (tetrominoes), complex (floorplans), movingai (crops of --map), mapf (the whole "
        "--map: one --robots episode per --scen file, its first tasks, as the MAPF benchmark "
        "does; without --scen, --episodes episodes of random tasks) or pogema (one --agents "
        "episode per scenario of a POGEMA MAPF config, its first starts and targets; "
        "docs/pogema.md).",
        argument=True,
    )
    size: int = option(
        16,
        "Map side length (12, 16, 20, 24 in the paper; up to 256); the height when --width is "
        "given.",
    )
    width: int | None = option(
        None,
        "simple, complex: the map's width when it differs from its height (--size).",
    )
    episodes: int = option(1000, "Number of episodes (maps).")
    robots: int = option(
        1,
        "Robots per episode (distinct starts); --agents is POGEMA's word.",
        "--robots",
        "--agents",
    )
    goals: int = option(1, "Goals per robot, visited in order.")
    seed: int = option(0, "Seed of every random draw: same seed, same result.")
    map_file: str | None = option(None, "MovingAI .map (movingai, mapf).", "--map")
    scen: tuple[str, ...] = option(
        (),
        "MovingAI .scen file(s) of the .map (repeat the option for several); with --robots K each "
        "gives one K-robot episode from its first K tasks of nonzero length, else every task is a "
        "single-robot episode.",
        repeated=True,
    )
    rule: str = option("any", "movingai's and mapf's pair rule (simple, complex, any).")
    corner_cutting: bool = option(
        True,
        "Diagonals may pass an occupied side (off: both sides free).",
    )
    style: str = option("project", "complex: whose floorplans (project, authors).")
    stats: bool = option(False, "Print occupancy and path spreads.")
    suite: str | None = option(
        None, "pogema: a shipped suite (random, mazes) in place of --maps and --scenarios."
    )
    maps: str | None = option(None, "pogema: the suite's maps.yaml.")
    scenarios: str | None = option(None, "pogema: the MAPF config whose scenarios to read.")
    pad: int = option(
        0,
        "pogema: pad every map with walls to a square of this side (0: to the largest map's "
        "shape); 24 fits the shipped 24x24 memory and VIN.",
    )

    def check(self) -> None:
        check_choice(self.dataset, DATASETS, "dataset")
        check_choice(self.rule, PAIR_RULES, "pair rule")
        check_choice(self.style, STYLES, "style")
        if self.scen and self.dataset != "mapf":
            raise D2M2NError("--scen is for mapf")
        if self.width is not None and self.dataset in ("movingai", "mapf"):
            raise D2M2NError("--width is for simple and complex")
        if self.dataset in ("movingai", "mapf") and not str(self.map_file or "").lower().endswith(
            ".map"
        ):
            raise D2M2NError(f"{self.dataset} needs --map FILE.map")
        files = self.maps is not None and self.scenarios is not None
        if self.dataset == "pogema" and (self.suite is None) == (not files):
            raise D2M2NError("pogema needs --suite NAME, or --maps FILE and --scenarios FILE")
        if self.dataset != "pogema" and (self.suite or self.maps or self.scenarios):
            raise D2M2NError("--suite, --maps and --scenarios are for pogema")
        if self.pad < 0 or (self.pad and self.dataset != "pogema"):
            raise D2M2NError("--pad is for pogema, a side >= 0")


@dataclass(frozen=True)
class LabelsConfig:
    """Dense expert-label dataset: every free cell of each (map, goal), train/test split by map."""

    dataset: str = option("complex", "simple or complex.", argument=True)
    size: int = option(16, "Map side length.")
    states: int = option(1_500_000, "Labelled states (train + test).")
    seed: int = option(0, "Seed of every random draw: same seed, same result.")
    goals_per_map: int = option(2, "Goals labelled per map.")
    test_fraction: float = option(1 / 6, "Share of maps held out (5:1 = 1/6).")
    style: str = option("project", "complex: whose floorplans (project, authors).")
