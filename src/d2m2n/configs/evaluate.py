"""The configs of ``d2m2n evaluate`` (beside the world's, :mod:`d2m2n.configs.world`) and
``d2m2n evaluate-memory``."""

from __future__ import annotations

from dataclasses import dataclass

from d2m2n.configs import check_choice, check_message_bits, flag, option
from d2m2n.configs.data import check_protocol
from d2m2n.configs.world import check_fov
from d2m2n.errors import D2M2NError

BELIEFS = ("prob", "threshold", "exact")
"""What D2M2N's VIN reads: the decoded probabilities, the thresholded belief, or (a diagnostic)
the Oracle's exact belief."""
VIN_SCOPES = ("auto", "full", "local")
"""How a VIN agent plans: the whole map, a window around the robot, or ``auto`` (the window on
maps above 32 a side)."""
MESSAGES = ("full", "delta")
"""``full``: the whole message every step; ``delta``: the blocks changed since the last one."""
DRIFT = 100
"""Aggregations of the memory's drift curve unless asked otherwise (E1's)."""


@dataclass(frozen=True)
class EvaluateConfig:
    """Roll an agent out on scenarios and report ASA, SPL and success rate."""

    agent: str = option(
        "expert",
        "expert (BFS on the true map), vin (with --full-observability), d2m2n (memory + VIN, "
        "decentralized), d2m2n-own (also planning on its own map of what it saw), d2m2n-bfs (BFS "
        "on its decoded belief), d2m2n-paper (on the paper's H=32 memory), magat (also with "
        "--full-observability), oracle (exact shared beliefs + BFS; --comm-range 0: without "
        "communication), oracle-bayes (a Bayesian occupancy grid under noise).",
    )
    full_observability: bool = option(
        False,
        "Every robot sees the whole map (the single-robot table E2).",
    )
    checkpoint: str = option(
        "default",
        "The planner: a VIN or MAGAT checkpoint, a path or default (the shipped one of the map "
        "size).",
        "--planner",
    )
    vin_scope: str = option(
        "auto",
        "vin, d2m2n, d2m2n-own: full (the VIN over the whole map), local (the VIN in a 17x17 "
        "window around the robot toward a sub-goal on a BFS shortest path of the planning map) or "
        "auto (local on maps with a side above 32, full otherwise); see docs/planner.md.",
    )
    memory: str = option(
        "default",
        "d2m2n, d2m2n-own: memory checkpoint, 'default' for the shipped one of the map size "
        "(16x16: H=128 at 8 bits a value, 128-byte messages; 32x32 and 64x64: the grid memory), "
        "'paper' (the paper's H=32, float32), 'max' (the max aggregator, no drift), 'max128' (the "
        "max aggregator at H=128), 'grid' (an embedding laid out on the map, any size divisible "
        "by 4), or a path; see docs/memory.md.",
    )
    belief: str | None = option(
        None,
        "d2m2n, d2m2n-own: the VIN reads the decoded probabilities (prob) or the thresholded "
        "belief (threshold, the default); exact is a diagnostic: the Oracle's exact belief.",
    )
    repair: bool = option(
        True,
        "d2m2n, d2m2n-own: when the belief cuts the goal off, plan on the more confident decoded "
        "walls only until a path opens (--no-repair: plan on it as it is).",
    )
    recent: int | None = option(
        None,
        "d2m2n: steps of its own readings a robot plans on beside its decoded memory (1: what it "
        "sees now; default 16; d2m2n-own keeps all).",
    )
    message_bits: int | None = option(
        None,
        "d2m2n, d2m2n-own: send each of the H memory values as a code of this many bits (1-16; "
        "default: float32), ranges fixed per memory.",
    )
    messages: str = option(
        "full",
        "full: every message whole, every step; delta: only the blocks changed since the sender "
        "last reached that neighbour (d2m2n, d2m2n-own, oracle; the receiver patches its copy, so "
        "the agent acts the same and only the bytes differ).",
    )
    threshold: float | None = option(
        None,
        "d2m2n, d2m2n-own: a decoded cell is planned as a wall above this probability (default: "
        "the memory card's 'planning' entry, else 0.95).",
    )
    sample: bool = option(False, "magat: sample its softmax.")
    avoid_robots: bool | None = option(
        None,
        "oracle: plan around the adjacent robots (default: with --collisions block --coordination "
        "none; PIBT needs their cells in the ranking); --ignore-robots plans through them.",
        "--avoid-robots/--ignore-robots",
    )
    seed: int = option(0, "Seed of every random draw: same seed, same result.")
    dataset: str | None = option(
        None,
        "Which shipped checkpoint 'default' means where the file does not say (simple or complex; "
        "MovingAI maps, your own files).",
    )
    device: str = option("cpu", "cpu or cuda (cuda:N).")
    paths: str | None = option(None, "Write every robot's position at every step here (.npz).")
    crop: int | None = option(None, "A .map: cut random windows of this side.")
    episodes: int = option(200, "A .map with --crop: how many windows.")
    scen: tuple[str, ...] = option(
        (),
        "A .map without --crop: MovingAI .scen file(s) (repeat the option for several); with "
        "--robots K each gives one K-robot episode from its first K tasks of nonzero length, else "
        "every task is a single-robot episode.",
        repeated=True,
    )
    robots: int | None = option(
        None,
        "A .map: robots per episode (with --scen: the first K tasks).",
    )

    def check(self) -> None:
        check_choice(self.vin_scope, VIN_SCOPES, "VIN scope")
        if self.belief is not None:
            check_choice(self.belief, BELIEFS, "belief")
        if self.threshold is not None and not 0.0 < self.threshold < 1.0:
            raise D2M2NError(
                f"{flag('threshold')} is a probability in (0, 1), got {self.threshold}"
            )
        check_message_bits(self.message_bits)
        check_choice(self.messages, MESSAGES, flag("messages"))


@dataclass(frozen=True)
class EvaluateMemoryConfig:
    """Reconstruction of OR-ed views (accuracy, obstacle IoU); with walks the drift curve too."""

    checkpoint: str = option(
        "default",
        "The memory: a path, default (the shipped one for the maps' size; with --protocol windows "
        "or subsets the one trained on those views), max, max128, windows or grid.",
        "--memory",
    )
    seed: int = option(0, "Seed of every random draw: same seed, same result.")
    fov: int = option(7, "Receptive field F = 2Z+1 (odd) of the walks' views.")
    protocol: str = option(
        "walks",
        "Views: walks (what robots see along walks, plus the drift curve), windows (random "
        "rectangles of the map) or subsets (random cells): the paper's E1.",
    )
    drift: int = option(
        DRIFT,
        "walks: aggregations of the drift curve (100: E1's; 300: an episode on a 32x32 or 64x64 "
        "map).",
    )

    def check(self) -> None:
        check_fov(self.fov)
        check_protocol(self.protocol)
        if self.drift < 1:
            raise D2M2NError(f"{flag('drift')} must be at least 1 aggregation, got {self.drift}")


@dataclass(frozen=True)
class CheckPathsConfig:
    """Replay a paths file against its scenarios and the world's rules, without the simulator:
    list every conflict and rule broken (exit 1 if any) and recompute the metrics."""

    paths: str = option("", "A paths file (d2m2n evaluate --paths).", argument=True)
    bodies: bool = option(True, "Robots may not collide.")
    corner_cutting: bool = option(
        True, "The paths file's corner rule (off: every diagonal needs both sides free)."
    )


@dataclass(frozen=True)
class RenderConfig:
    """Draw an episode of a paths file as an animated SVG: robots as bodies, their goals, waits
    marked, robots that fail fading out (open it in a browser)."""

    paths: str = option("", "A paths file (d2m2n evaluate --paths).", argument=True)
    episode: int = option(0, "Which episode of the file.")
    fps: float = option(4.0, "Steps per second of the animation.")

    def check(self) -> None:
        if self.episode < 0 or self.fps <= 0:
            raise D2M2NError(f"{flag('episode')} must be >= 0 and {flag('fps')} positive")
