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


def command_line() -> str:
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
    card = {"command": command_line(), **card}
    atomic_write_bytes(path, st_save(tensors, metadata={"model": str(card.get("model", ""))}))
    atomic_write_json(card_path(path), card)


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


def shipped_checkpoint(model: str, dataset: str, size: int) -> Path:
    """Path of the checkpoint shipped for ``model`` on ``dataset`` maps of side ``size``."""
    p = SHIPPED / f"{model}-{dataset}-{size}.safetensors"
    if not p.is_file():
        have = sorted(x.stem for x in SHIPPED.glob(f"{model}-*.safetensors"))
        raise D2M2NError(
            f"no shipped {model} checkpoint for {dataset} {size}x{size} maps "
            f"(shipped: {', '.join(have) or 'none'}); pass --checkpoint PATH"
        )
    return p
