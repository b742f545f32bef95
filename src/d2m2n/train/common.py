"""Pieces every trainer shares: seeding, devices, the NaN guard, the set-valued loss, the
result type."""

from __future__ import annotations

import math
import random
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F

from d2m2n.configs import flag
from d2m2n.errors import D2M2NError


def seed_everything(seed: int) -> torch.Generator:
    """Seed torch, numpy and random (for libraries that use them) and return a torch Generator."""
    torch.manual_seed(seed)
    np.random.seed(seed % 2**32)  # noqa: NPY002 - only for third-party code; ours passes Generators
    random.seed(seed)
    return torch.Generator().manual_seed(seed)


def resolve_device(device: str) -> torch.device:
    """``cpu``, ``cuda`` or ``cuda:N``; a clear error where CUDA is missing."""
    if device not in ("cpu",) and not device.startswith("cuda"):
        raise D2M2NError(f"unknown device {device!r}; use cpu or cuda")
    if device.startswith("cuda") and not torch.cuda.is_available():
        raise D2M2NError(f"{flag('device')} cuda asked for, but no CUDA device is available")
    return torch.device(device)


class NonFiniteLoss(D2M2NError):
    """Training produced a NaN/inf loss; the last good checkpoint is kept."""


def check_finite(loss: torch.Tensor | float, step: int) -> float:
    """The loss as a float; raises :class:`NonFiniteLoss` if it is NaN or infinite."""
    value = float(loss.detach()) if isinstance(loss, torch.Tensor) else float(loss)
    if not math.isfinite(value):
        raise NonFiniteLoss(
            f"loss became {value} at step {step}; stopped, the last good checkpoint is kept"
        )
    return value


def cosine_lr(
    lr: float, step: int, steps: int, seconds: float = 0.0, budget: float | None = None
) -> float:
    """Cosine schedule from ``lr`` to 0 over the run: ``steps`` steps, or ``budget`` training
    seconds if those end first (a run stopped by its budget still ends annealed)."""
    done = step / steps
    if budget:
        done = max(done, seconds / budget)
    return lr * 0.5 * (1 + math.cos(math.pi * min(1.0, done)))


def anneal(opt: torch.optim.Optimizer, step: int, steps: int, seconds: float = 0.0, budget=None):
    """The trainers' one learning-rate schedule: every parameter group's rate set to
    :func:`cosine_lr` of its initial rate after ``step`` of ``steps`` steps (or ``seconds`` of a
    ``budget``, if that ends first)."""
    for group in opt.param_groups:
        group.setdefault("initial_lr", group["lr"])  # saved with the optimizer's state
        group["lr"] = cosine_lr(group["initial_lr"], step, steps, seconds, budget)


def descend(opt: torch.optim.Optimizer, loss: torch.Tensor, params, clip: float) -> None:
    """The trainers' one optimizer step: gradients of ``loss``, clipped to norm ``clip``."""
    opt.zero_grad(set_to_none=True)
    loss.backward()
    torch.nn.utils.clip_grad_norm_(params, clip)
    opt.step()


@dataclass
class TrainResult:
    """What every trainer returns: the trained model (best weights), its card (``{}`` on the
    ranks of a ``torchrun`` job that do not write) and the validation history."""

    model: Any
    card: dict
    history: list[dict] = field(default_factory=list)

    def report(self, out: Path, what: str) -> str:
        """What ``d2m2n train …`` prints: ``what`` it wrote into ``out`` and :attr:`summary`
        (nothing on the ranks that do not write)."""
        return f"wrote {what} in {out}: {self.summary}" if self.card else ""

    @property
    def summary(self) -> str:
        """The run's held-out figures in one line (what ``d2m2n train …`` prints)."""
        m, kind = self.card["metrics"], self.card["model"]
        if kind == "vin":
            return (
                f"val ASA {m['val_asa']:.4f}, test ASA {m['test_asa']:.4f} on "
                f"{m['test_states']} held-out states ({m['train_seconds']:.0f}s training, "
                f"K={self.card['config']['k']})"
            )
        if kind == "mm":
            return (
                f"held-out pair accuracy {m['val_accuracy']:.4f}, obstacle IoU "
                f"{m['val_iou']:.3f} ({m['train_seconds']:.0f}s training)"
            )
        if kind == "magat":
            return (
                f"{self.card['variant']}, {m['parameters']} parameters: validation success "
                f"{m['val_success_rate']:.3f}, SPL {m['val_spl']:.3f} ({m['train_seconds']:.0f}s, "
                f"{m['steps']} steps, {m['snapshots_seen']} snapshots)"
            )
        return f"validation SPL {m['start_spl']:.4f} (separate) -> {m['best_spl']:.4f} (end to end)"


def optimal_mask(optimal: torch.Tensor) -> torch.Tensor:
    """``(B, 8, H, W)`` bool from the expert's bit-packed optimal sets ``(B, H, W)``."""
    bits = torch.arange(8, device=optimal.device, dtype=torch.uint8).view(1, 8, 1, 1)
    return ((optimal.unsqueeze(1) >> bits) & 1).bool()


def set_valued_loss(
    logits: torch.Tensor, optimal: torch.Tensor, dist: torch.Tensor
) -> torch.Tensor:
    """``-log Σ_{a∈optimal(s)} π(a|s)`` averaged over labelled cells (``dist > 0``)."""
    logp = F.log_softmax(logits, 1)  # (B, 8, H, W)
    opt = optimal_mask(optimal)
    set_logp = torch.logsumexp(logp.masked_fill(~opt, float("-inf")), 1)  # (B, H, W)
    return -set_logp[dist > 0].mean()
