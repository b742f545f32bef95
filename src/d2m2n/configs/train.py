"""The configs of ``d2m2n train …`` (each stored in its checkpoint's card) and the names their
checks read."""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import ClassVar

from d2m2n.configs import check_choice, check_message_bits, flag, option
from d2m2n.configs.data import check_dataset, check_protocol
from d2m2n.configs.world import check_fov
from d2m2n.errors import D2M2NError

PRESETS = ("project", "paper")
PRESET_DEFAULTS = {
    "project": {"epochs": 12, "batch": 64, "lr": 0.01, "vi_init": True, "augment": True},
    "paper": {"epochs": 30, "batch": 128, "lr": 0.002, "vi_init": False, "augment": False},
}
"""The VIN's two training recipes: the fields each fills when left unset."""
MEMORY_KINDS = ("mlp", "conv", "grid")
"""The memory's encoder/decoder kinds."""
AGGREGATORS = ("mlp", "max")
GRID_CELL = 4
"""Grid memory: the nets work on ``4 × 4`` patches of the map from the first layer on (space to
depth), so their cost is that of a net on a map 16 times smaller."""
MAGAT_VARIANTS = ("F-128", "F-32-P4", "B-32-P4")
"""MAGAT's variants: graph features and attention heads (the paper's names)."""
MAGAT_SETTINGS = ("multi", "full")
"""multi: ego-centric windows, a team (E3-E8); full: the whole map, one robot (E2)."""


def grid_stride_ok(stride: int, size: int) -> bool:
    """Whether a grid memory can lay ``stride × stride`` blocks on ``size × size`` maps: a power
    of 2, at least :data:`GRID_CELL`, dividing the side."""
    return stride >= GRID_CELL and not stride & (stride - 1) and size % stride == 0


@dataclass(frozen=True)
class TrainVINConfig:
    """Train the VIN planner on expert labels of generated maps (writes vin.safetensors, its
    card and history.json into --out)."""

    dataset: str = option("complex", "Map generator of the training data: simple or complex.")
    size: int = option(16, "Map side length.")
    preset: str = option(
        "project",
        "project (dense, set-valued, D4, VI init) or paper (one state per sample, RMSprop).",
    )
    states: int = option(1_500_000, "Labelled states to generate (train + validation + test).")
    seed: int = option(0, "Seed of the data and of the initialisation.")
    epochs: int | None = option(
        None,
        "Passes over the training data (default: 12 project, 30 paper).",
    )
    batch: int | None = option(
        None,
        "(map, goal) pairs per step for project (64); labelled states per step for paper (128).",
    )
    lr: float | None = option(
        None,
        "Learning rate (default: 0.01 project with Adam, 0.002 paper with RMSprop).",
    )
    k: int | None = option(
        None,
        "Value-iteration steps; default: the longest BFS distance in the training labels + 4.",
    )
    l_h: int = option(150, "Hidden channels of the reward network.")
    l_q: int = option(10, "Q channels.")
    vi_init: bool | None = option(
        None,
        "Start q, w and the head as exact value iteration (default: project yes, paper no).",
    )
    augment: bool | None = option(
        None,
        "D4 rotation/reflection augmentation (default: project yes, paper no).",
    )
    clip: float = option(1.0, "Gradient-norm clipping.")
    val_fraction: float = option(
        0.05,
        "Share of the training maps held out for checkpoint selection.",
    )
    mix_simple: float = option(
        0.0,
        "Extra SIMPLE-map training states, as a share of ``states`` (COMPLEX runs): scattered "
        "obstacles with diagonal gaps, which floorplans rarely have. Test metrics stay on "
        "``dataset``.",
    )
    mix_authors: float = option(
        0.0,
        "Extra floorplans of the authors' style, as a share of ``states`` (COMPLEX runs): trees "
        "of rooms, whose paths are longer than this project's floorplans'. Test metrics stay on "
        "``dataset``.",
    )
    time_budget: float | None = option(
        None,
        "Stop after this many seconds of training (evaluation time not counted).",
    )
    eval_every: float | None = option(
        None,
        "Also validate every this many training seconds (for learning curves).",
    )
    device: str = option("cpu", "cpu or cuda.")
    moves: int = option(
        8,
        "8: labels of the eight-move expert; 4: of the four-move one (no diagonal: POGEMA's "
        "actions; shipped as vin4-*, which --moves 4 plans with).",
    )

    QUICK: ClassVar[dict] = {"states": 60_000, "epochs": 2}
    """``--quick``: a tiny run that checks the pipeline."""

    def check(self) -> None:
        check_dataset(self.dataset)
        check_choice(self.preset, PRESETS, "preset")
        if self.moves not in (4, 8):
            raise D2M2NError(f"{flag('moves')} is 8 or 4, got {self.moves}")
        if self.states < 1 or (self.epochs is not None and self.epochs < 1):
            raise D2M2NError(f"{flag('states')} and {flag('epochs')} must be at least 1")

    def resolved(self) -> TrainVINConfig:
        """Fill the unset fields with the preset's recipe."""
        check_choice(self.preset, PRESETS, "preset")
        base = PRESET_DEFAULTS[self.preset]
        return replace(self, **{k: base[k] for k in base if getattr(self, k) is None})


@dataclass(frozen=True)
class TrainMemoryConfig:
    """Train the Memory Maintenance module (encoder, decoder, aggregator) on OR-ed views (writes
    mm.safetensors, its card and history.json into --out)."""

    size: int = option(16, "Map side length (COMPLEX maps).")
    h: int = option(32, "Embedding size H.", "--H")
    kind: str = option(
        "mlp",
        "Encoder/decoder kind: mlp (the paper's flat H-vector), conv, or grid (H values a block).",
    )
    fov: int = option(7, "Field of view of the robots whose views are learned.")
    maps: int = option(20_000, "Training maps (test maps are generated apart and never overlap).")
    mix_authors: float = option(
        0.0,
        "Fraction of the training (and validation) maps drawn in the authors' floorplan style.",
    )
    steps: int = option(6_000, "Optimizer steps.")
    batch: int = option(128, "Examples per step.")
    lr: float = option(1e-3, "Adam learning rate (cosine schedule).")
    max_walk: int = option(60, "Longest walk a pair view is made of.")
    protocol: str = option(
        "walks",
        "Where pair views come from: walks (what robots see along goal-directed walks), windows "
        "(random rectangles of the map) or subsets (random sets of its cells), E1's protocols.",
    )
    unroll: int = option(0, "Longest unrolled sequence (0: pairs only).")
    unroll_every: int = option(2, "Every this many steps, one unrolled batch (when unroll > 0).")
    teams: int = option(
        64,
        "Persistent simulated teams trained beside the pairs every step (0: none; see TeamPool).",
    )
    robots: int = option(6, "Largest team of the team pool.")
    team_length: int = option(
        120,
        "Longest team lifetime in steps (aggregations of the observation alone).",
    )
    team_noise: bool = option(
        True,
        "Teams draw sensor noise from E4's levels (40% of them), beliefs supervised noise-free.",
    )
    team_weight: float = option(1.0, "Weight of the team loss against the pair loss.")
    hidden: int = option(512, "Hidden width of the mlp encoder/decoder.")
    agg_hidden: int = option(256, "Hidden width of the aggregator.")
    blocks: int = option(
        0,
        "Conv and grid kinds: residual blocks per resolution (0: the plain conv autoencoder).",
    )
    channels: int = option(32, "Conv and grid kinds: base channels of the encoder and decoder.")
    stride: int = option(
        4,
        "Grid kind: map cells per embedding cell along each side (a power of 2 dividing the size).",
    )

    init: str | None = option(
        None,
        "Start from this memory checkpoint (a path or a --memory name; the same kind, H, stride "
        "and widths; a grid memory of another size is resized), e.g. to fine-tune it for "
        "--message-bits.",
    )
    message_bits: int | None = option(
        None,
        "Train for messages of this many bits a value: every message a robot receives (the first "
        "view of each pair, the teams' messages) passes through the message quantiser, straight "
        "through; the ranges are measured on the current memory at the start and every "
        "validation.",
    )

    separate_aggregators: bool = option(
        False,
        "Observation and message aggregators with their own weights.",
    )
    aggregator: str = option(
        "mlp",
        "Aggregator kind: mlp (the paper, learned) or max (element-wise maximum, cannot drift).",
    )
    eval_every: int = option(250, "Validate (and save the training state) every this many steps.")
    seed: int = option(0, "Seed of maps, views and initialisation.")
    time_budget: float | None = option(None, "Stop after this many training seconds.")
    anneal_to_budget: bool = option(
        False,
        "The cosine schedule ends at the time budget if that comes before the last step (a run "
        "its budget stops ends annealed, not at a high learning rate); off: it follows the steps.",
    )
    device: str = option("cpu", "cpu or cuda.")

    QUICK: ClassVar[dict] = {"steps": 40, "maps": 500}
    """``--quick``: a tiny run that checks the pipeline."""

    def check(self) -> None:
        check_choice(self.kind, MEMORY_KINDS, "memory kind")
        check_choice(self.aggregator, AGGREGATORS, "aggregator")
        if self.blocks < 0 or (self.blocks and self.kind == "mlp"):
            raise D2M2NError(
                f"{flag('blocks')} must be >= 0 and needs {flag('kind')} conv or grid, got "
                f"{self.blocks} ({self.kind})"
            )
        if self.kind == "grid" and not grid_stride_ok(self.stride, self.size):
            raise D2M2NError(
                f"{flag('stride')} must be a power of 2 >= 4 that divides {flag('size')}, got "
                f"{self.stride} for {self.size}"
            )
        if self.kind == "grid" and self.aggregator != "max":
            raise D2M2NError(f"the grid memory takes the max aggregator ({flag('aggregator')} max)")
        if not 0.0 <= self.mix_authors <= 1.0:
            raise D2M2NError(f"{flag('mix_authors')} must be in [0, 1], got {self.mix_authors}")
        check_protocol(self.protocol)
        if self.protocol != "walks" and self.unroll:
            raise D2M2NError(f"{flag('unroll')} needs walks: it unrolls a robot's views")
        check_message_bits(self.message_bits)
        if self.batch < 1 or self.steps < 1:
            raise D2M2NError(
                f"{flag('batch')} and {flag('steps')} must be >= 1, got {self.batch}, {self.steps}"
            )


@dataclass(frozen=True)
class TrainD2M2NConfig:
    """Fine-tune the memory and the VIN jointly, end to end, on simulated multi-robot teams
    (writes vin.safetensors, mm.safetensors, their cards and history.json into --out)."""

    size: int = option(16, "Map side length (COMPLEX maps).")
    checkpoint: str = option("default", "VIN to start from (default: the shipped COMPLEX one).")
    memory: str = option("default", "Memory module to start from (default: the shipped one).")
    maps: int = option(5_000, "Training maps.")
    teams: int = option(32, "Simulated teams per step.")
    robots: int = option(6, "Largest team.")
    team_length: int = option(120, "Longest team lifetime in steps.")
    steps: int = option(1_500, "Optimizer steps.")
    lr: float = option(1e-4, "Adam learning rate (cosine schedule).")
    memory_weight: float = option(1.0, "Weight of the belief BCE beside the planning loss.")
    labels: str = option(
        "true",
        "Planning labels: BFS optimal actions on the true map (``true``) or on each robot's exact "
        "shared belief, unknown = free (``belief``: imitate the Oracle, which needs no unseen "
        "walls).",
    )
    vin_lr_scale: float = option(
        1.0,
        "The VIN's learning rate as a multiple of ``lr`` (0 freezes the planner: only the memory "
        "learns, from the planning loss through the decoded belief).",
    )
    eval_every: int = option(250, "Validate (D2M2N SPL on held-out teams) every this many steps.")
    val_episodes: int = option(100, "Validation episodes (4 robots, E3 defaults).")
    seed: int = option(0, "Seed of maps, walks and noise.")
    time_budget: float | None = option(None, "Stop after this many training seconds.")
    device: str = option("cpu", "cpu or cuda.")

    QUICK: ClassVar[dict] = {
        "steps": 20,
        "maps": 300,
        "teams": 8,
        "val_episodes": 10,
        "eval_every": 10,
    }
    """``--quick``: a tiny run that checks the pipeline."""

    def check(self) -> None:
        if self.labels not in ("true", "belief"):
            raise D2M2NError(f"{flag('labels')} must be true or belief, got {self.labels!r}")
        if (
            self.steps < 1
            or self.lr <= 0
            or self.eval_every < 1
            or self.vin_lr_scale < 0
            or self.memory_weight < 0
        ):
            raise D2M2NError(
                f"{flag('steps')} and {flag('eval_every')} must be >= 1, {flag('lr')} positive, "
                f"{flag('vin_lr_scale')} and {flag('memory_weight')} >= 0"
            )


@dataclass(frozen=True)
class TrainMAGATConfig:
    """Train the MAGAT baseline by imitation of BFS with on-policy relabelling (DAgger; writes
    magat.safetensors, its card and history.json into --out; under torchrun each process
    collects its own rounds; --resume restores the snapshot buffer saved beside the state)."""

    setting: str = option(
        "multi",
        "multi (ego windows in the multi-robot simulator) or full (one robot, whole map: E2).",
    )
    dataset: str = option("complex", "Map generator: simple or complex.")
    size: int = option(16, "Map side length.")
    fov: int = option(7, "Field of view F of the ego windows (multi).")
    variant: str = option("F-128", "F-128 (1 head), F-32-P4 or B-32-P4.")
    robots: int = option(6, "Largest team (multi: teams of 1..robots robots).")
    comm_ranges: tuple[int, int] = option(
        (4, 14),
        "Communication ranges drawn uniformly from this interval (multi).",
    )
    noisy: float = option(
        0.3,
        "Share of the collection rounds' teams with sensor noise (p up to 0.05; multi).",
    )
    maps: int = option(20_000, "Training map pool.")
    episodes_per_round: int = option(600, "Tasks per collection round (split over team sizes).")
    dagger_every: int = option(400, "Optimizer steps between on-policy collection rounds.")
    buffer: int = option(250_000, "Snapshots kept (ring buffer).")
    steps: int = option(12_000, "Optimizer steps.")
    batch: int = option(64, "Snapshots per step.")
    lr: float = option(1e-3, "Adam learning rate (cosine schedule).")
    weight_decay: float = option(1e-5, "AdamW weight decay.")
    augment: bool = option(True, "D4 rotations/reflections of whole snapshots.")
    eval_every: int = option(1_000, "Validate every this many steps.")
    val_episodes: int = option(200, "Validation tasks (multi: 4 robots, range 8).")
    seed: int = option(0, "Seed of maps, tasks, rounds and initialisation.")
    time_budget: float | None = option(
        None,
        "Stop after this many seconds (training and collection; validation not counted).",
    )
    device: str = option("cpu", "cpu or cuda.")

    QUICK: ClassVar[dict] = {
        "steps": 60,
        "dagger_every": 30,
        "eval_every": 30,
        "val_episodes": 20,
        "episodes_per_round": 60,
        "maps": 300,
    }
    """``--quick``: a tiny run that checks the pipeline."""

    def check(self) -> None:
        check_dataset(self.dataset)
        check_choice(self.variant, MAGAT_VARIANTS, "MAGAT variant")
        check_choice(self.setting, MAGAT_SETTINGS, "setting")
        check_fov(self.fov)
        if self.robots < 1 or self.steps < 1 or self.batch < 1 or self.maps < 1:
            raise D2M2NError("robots, steps, batch and maps must all be at least 1")
        lo, hi = self.comm_ranges
        if not 0 <= lo <= hi:
            raise D2M2NError(f"communication ranges must satisfy 0 <= lo <= hi, got {lo}, {hi}")

    @property
    def mode(self) -> str:
        return "full" if self.setting == "full" else "ego"
