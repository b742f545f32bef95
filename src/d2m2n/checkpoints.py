"""Checkpoints: safetensors weights plus a JSON card; loading never runs code from a file.

``X.safetensors`` holds the tensors, ``X.json`` the card: ``model`` (a name in :data:`MODELS`),
``config`` (the model's dataclass), the training config, data seed, the exact command, package
version and test metrics. :func:`load_checkpoint` rebuilds the model from the card alone.
"""

from __future__ import annotations

import json
import os
import sys
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from safetensors import SafetensorError
from safetensors.torch import load as st_load
from safetensors.torch import save as st_save
from torch import nn

from d2m2n.errors import D2M2NError
from d2m2n.io import atomic_write_bytes, atomic_write_json

SHIPPED = Path(__file__).parent / "checkpoints"


def _builders() -> dict[str, Callable[[dict], nn.Module]]:
    from d2m2n.models.magat import MAGAT, MAGATConfig
    from d2m2n.models.memory import MemoryConfig, MemoryModule
    from d2m2n.models.vin import VIN, VINConfig

    return {
        "vin": lambda cfg: VIN(VINConfig(**cfg)),
        "mm": lambda cfg: MemoryModule(MemoryConfig(**cfg)),
        "magat": lambda cfg: MAGAT(MAGATConfig(**cfg)),
    }


def running_command() -> str:
    """The command that is running, with the console script's path shortened to ``d2m2n``."""
    argv = list(sys.argv)
    if argv and Path(argv[0]).name in ("d2m2n", "__main__.py"):
        argv[0] = "d2m2n"
    return " ".join(argv)


def card_path(path: str | os.PathLike) -> Path:
    """The JSON card beside a ``.safetensors`` file."""
    return Path(path).with_suffix(".json")


def save_checkpoint(path: str | os.PathLike, model: nn.Module, card: dict) -> None:
    """Write ``model``'s weights to ``path`` (.safetensors) and ``card`` beside it, atomically."""
    path = Path(path)
    tensors = {k: v.detach().cpu().contiguous() for k, v in model.state_dict().items()}
    card = {"command": running_command(), **card, "machine": machine()}  # this run's machine
    atomic_write_bytes(path, st_save(tensors, metadata={"model": str(card.get("model", ""))}))
    atomic_write_json(card_path(path), card)


def machine() -> dict:
    """What a checkpoint was trained on, for its card: a run's floats depend on the kernels
    (the CPU's instruction set) and the thread count as well as on the code and seeds, and a
    retraining that takes another course than its twin is traced from here."""
    import platform

    import torch

    return {
        "torch": torch.__version__,
        "cpu_capability": torch.backends.cpu.get_cpu_capability(),
        "threads": torch.get_num_threads(),
        "platform": platform.platform(),
    }


def read_card(path: str | os.PathLike) -> dict:
    """The JSON card of a checkpoint (checked to be an object with ``model`` and ``config``)."""
    cp = card_path(path)
    if not cp.is_file():
        raise D2M2NError(f"{path}: no card {cp.name} beside it")
    try:
        card = json.loads(cp.read_text())
    except (ValueError, UnicodeDecodeError):
        raise D2M2NError(f"{cp}: card is not valid JSON") from None
    if (
        not isinstance(card, dict)
        or "model" not in card
        or not isinstance(card.get("config"), dict)
    ):
        raise D2M2NError(f"{cp}: card lacks 'model' or 'config'")
    return card


def training_done(card: str | os.PathLike) -> bool:
    """True when the card ``card`` is there with its final metrics (a finished training run;
    an interrupted one has no card yet, or one without metrics)."""
    p = Path(card)
    return p.is_file() and bool(json.loads(p.read_text()).get("metrics"))


def load_checkpoint(path: str | os.PathLike, device: str = "cpu") -> tuple[nn.Module, dict]:
    """Rebuild the model named by the card and load its safetensors weights.

    Raises :class:`D2M2NError` for a missing, truncated or corrupted file, an unknown model or a
    card/weights mismatch.
    """
    path = Path(path)
    if not path.is_file():
        raise D2M2NError(f"{path}: no such checkpoint")
    card = read_card(path)
    builders = _builders()
    if card["model"] not in builders:
        raise D2M2NError(f"{path}: unknown model {card['model']!r} in its card")
    try:
        model = builders[card["model"]](card["config"])
    except (TypeError, ValueError) as e:
        raise D2M2NError(f"{path}: card config does not build a {card['model']}: {e}") from None
    try:
        tensors = st_load(path.read_bytes())
    except (SafetensorError, ValueError, OSError, RuntimeError) as e:
        raise D2M2NError(f"{path}: not a readable safetensors file ({type(e).__name__})") from None
    expected = model.state_dict()
    if set(tensors) != set(expected):
        raise D2M2NError(
            f"{path}: weights do not match the {card['model']} architecture of its card"
        )
    for k, v in tensors.items():
        if v.shape != expected[k].shape:
            raise D2M2NError(
                f"{path}: weight {k} has shape {tuple(v.shape)}, the card's architecture needs "
                f"{tuple(expected[k].shape)}"
            )
    model.load_state_dict(tensors)
    return model.to(device).eval(), card


NAMED_MEMORIES = {
    "paper": "mm",
    "max": "mm-max",
    "max128": "mm-max128",
    "windows": "mm-windows",
    "subsets": "mm-subsets",
    "grid": "mm-grid",
}
"""Memories by ``--memory`` name: ``paper``, the paper's setting (H = 32, the mean aggregator,
float32 messages: 128 bytes), the max aggregator at H = 32 and at H = 128 (docs/memory.md), E1's memories trained on the paper's views, random windows of the
map (shipped at 16×16 and 24×24, H = 32) or random subsets of its cells (none shipped), and the
grid memory (its embedding laid out on the map, one file for every size its stride divides)."""

GRID_MEMORY = "mm-grid-complex-32"
"""The shipped grid memory (trained on 32×32 maps); ``--memory grid`` at any size it divides,
and the default memory from :data:`GRID_DEFAULT_FROM` a side up."""
GRID_DEFAULT_FROM = 32
DEFAULT_MEMORY = {16: ("max128", 8)}
"""The default memory where it is not the grid memory: at 16×16 the best whose whole message is
at most the paper's (H = 32 float32 values, 128 bytes): the H = 128 max-aggregator memory with
8-bit values (128 bytes; docs/memory.md). Other sizes: the ``mm-complex-{size}`` file."""


def default_message_bits(memory: str, size: int) -> int | None:
    """Bits a value of the memory ``memory`` is sent at by default: the default memory's at its
    size (:data:`DEFAULT_MEMORY`), else ``None`` (float32)."""
    if str(memory) != "default" or size not in DEFAULT_MEMORY:
        return None
    return DEFAULT_MEMORY[size][1]


KINDS = ("vin", "mm", "magat-ego", "magat-full")
"""What a shipped checkpoint can be: the VIN, a memory, MAGAT on ego windows or on whole maps."""


def shipped_name(
    kind: str,
    dataset: str = "complex",
    size: int = 16,
    fov: int = 7,
    memory: str = "default",
    moves: int = 8,
) -> str:
    """The file stem of the checkpoint shipped for ``kind``: ``vin-{dataset}-{size}`` (``vin4-…``:
    trained on four moves, for ``moves`` 4),
    ``mm-complex-{size}`` (``memory``: ``mm-max-…`` / ``mm-max128-…`` for the named ones; the
    grid memory :data:`GRID_MEMORY` for ``grid`` and the default at 32 and 64),
    ``magat-full-{dataset}-{size}``, or ``magat-ego-f{fov}-complex-16`` (ego windows fit any map
    size; those models learnt on COMPLEX 16×16)."""
    if kind == "vin":
        stem = "vin4" if moves == 4 else "vin"
        return f"{stem}-{dataset}-{vin_size(dataset, size, stem)}"
    if kind == "mm":
        if memory == "grid" or (memory == "default" and size >= GRID_DEFAULT_FROM):
            return GRID_MEMORY
        if memory == "default" and size in DEFAULT_MEMORY:
            memory = DEFAULT_MEMORY[size][0]
        return f"{NAMED_MEMORIES.get(memory, 'mm')}-complex-{size}"
    if kind == "magat-full":
        return f"magat-full-{dataset}-{size}"
    if kind == "magat-ego":
        return f"magat-ego-f{fov}-complex-16"
    raise ValueError(f"unknown checkpoint kind {kind!r}; one of {', '.join(KINDS)}")


def vin_size(dataset: str, size: int, stem: str = "vin") -> int:
    """The map side of the VIN shipped for ``size``: ``size`` itself where one is shipped, else
    the largest shipped side below it (the smallest if none is below). The VIN is fully
    convolutional and plans with per-map K on maps of another size (docs/planner.md)."""
    have = sorted(
        int(p.stem.rsplit("-", 1)[1]) for p in SHIPPED.glob(f"{stem}-{dataset}-*.safetensors")
    )
    if not have or size in have:
        return size
    below = [s for s in have if s < size]
    return below[-1] if below else have[0]


def shipped_checkpoint(
    kind: str,
    dataset: str = "complex",
    size: int = 16,
    fov: int = 7,
    memory: str = "default",
    option: str = "--planner",
    moves: int = 8,
) -> Path:
    """Path of the checkpoint shipped for ``kind`` (see :func:`shipped_name`); the error for one
    that is not shipped names ``option`` as the way to pass a file instead."""
    name = shipped_name(kind, dataset, size, fov, memory, moves)
    p = SHIPPED / f"{name}.safetensors"
    if not p.is_file():
        label = NAMED_MEMORIES.get(memory, kind) if kind == "mm" else name.split("-")[0]
        have = sorted(x.stem for x in SHIPPED.glob(f"{label}-*.safetensors"))
        what = f"{dataset} {size}x{size} maps" if kind != "magat-ego" else f"field of view {fov}"
        raise D2M2NError(
            f"no shipped {label} checkpoint for {what} "
            f"(shipped: {', '.join(have) or 'none'}); pass {option} PATH"
        )
    return p


def resolve(
    value: str | os.PathLike,
    kind: str,
    dataset: str | None = "complex",
    size: int = 16,
    fov: int = 7,
    option: str = "--planner",
    moves: int = 8,
) -> Path:
    """The file a ``--planner`` / ``--memory`` value means: ``default`` (or, for a memory, a
    name of :data:`NAMED_MEMORIES`) is the shipped one for (``dataset``, ``size``, ``moves``);
    anything else is a path. ``option`` names the option in error messages."""
    value = str(value)
    if kind == "mm" and value in NAMED_MEMORIES:
        return shipped_checkpoint("mm", "complex", size, memory=value, option=option)
    if value != "default":
        return Path(value)
    if dataset not in ("simple", "complex"):
        raise D2M2NError(
            f"{option} default needs to know the map generator; pass --dataset simple|complex"
        )
    return shipped_checkpoint(kind, dataset, size, fov, option=option, moves=moves)


def load_typed(path: Path, model: str, device: str = "cpu") -> tuple[nn.Module, dict]:
    """:func:`load_checkpoint`, checked to hold a ``model`` (``vin``, ``mm`` or ``magat``)."""
    net, card = load_checkpoint(path, device)
    if card.get("model") != model:
        what = {"vin": "a VIN", "mm": "a memory module", "magat": "MAGAT"}[model]
        raise D2M2NError(f"{path}: a {card.get('model')} checkpoint, not {what}")
    return net, card


def load_memory(memory: str | os.PathLike, size: int | tuple[int, int], device: str = "cpu"):
    """The memory module ``memory`` (``default``, a shipped name or a path) for ``size``×``size``
    (or ``(H, W)``) maps: its model, card and path."""
    h, w = (size, size) if isinstance(size, int) else size
    path = resolve(memory, "mm", "complex", max(h, w) if h != w else h, option="--memory")
    model, card = load_typed(path, "mm", device)
    cfg = card["config"]
    stride = int(cfg.get("stride", 4))
    if cfg.get("kind") == "grid" and h % stride == 0 and w % stride == 0:
        return model.resized((h, w)), card, path  # fully convolutional: any sides it divides
    if model.cfg.shape != (h, w):
        a, b = model.cfg.shape
        why = (
            f" (a grid memory needs sides divisible by {stride})"
            if cfg.get("kind") == "grid"
            else ""
        )
        raise D2M2NError(f"{path}: memory for {a}x{b} maps, scenarios are {h}x{w}{why}")
    return model, card, path


@dataclass(frozen=True)
class MemoryChoice:
    """A ``--memory`` value read once: ``default``, a shipped name or a path, and its file."""

    value: str
    """As the user gave it (what results files record)."""
    path: Path
    """The checkpoint it resolves to."""
    embedding: int
    """Its embedding size (floats per message)."""

    @property
    def is_default(self) -> bool:
        return self.value == "default"

    @property
    def name(self) -> str:
        """``default``, the shipped name, or the file's stem."""
        shipped = self.is_default or self.value in NAMED_MEMORIES
        return self.value if shipped else Path(self.value).stem

    @property
    def label(self) -> str:
        """How reports name it: empty for the default, else its name and embedding size."""
        return "" if self.is_default else f"{self.name}, H={self.embedding}"


def choose_memory(value: str | os.PathLike | MemoryChoice, size: int = 16) -> MemoryChoice:
    """Resolve and load a ``--memory`` value once (a wrong one fails now, before any work); a
    :class:`MemoryChoice` is returned as it is."""
    if isinstance(value, MemoryChoice):
        return value
    model, _, path = load_memory(value, size)
    return MemoryChoice(str(value), path, model.embedding_size)
