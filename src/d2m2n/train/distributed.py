"""Multi-process training with PyTorch DistributedDataParallel, and resumable training state.

Run any trainer under ``torchrun --nproc_per_node=N`` (gloo on CPU, nccl on CUDA): each rank
takes its share of every global batch (the global batch, the learning-rate schedule and the
number of optimizer steps stay those of a single-process run, so the final quality is the same),
DDP averages the gradients, and only rank 0 validates, writes checkpoints, histories and progress
bars. Decisions that depend on the clock (time budgets) are rank 0's, broadcast to the others.

Training state (model, optimizer with its schedule, RNG states, counters) is saved with ``torch.save``
of plain tensors and numbers only and read back with ``torch.load(weights_only=True)``: loading
it never runs code.
"""

from __future__ import annotations

import os
import random
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
import torch.distributed as dist

from d2m2n.configs import flag
from d2m2n.errors import D2M2NError
from d2m2n.io import atomic_save


@dataclass(frozen=True)
class Dist:
    """This process's place in the job (a single process is rank 0 of 1)."""

    rank: int = 0
    world: int = 1
    device: torch.device = torch.device("cpu")

    @property
    def main(self) -> bool:
        return self.rank == 0

    @property
    def active(self) -> bool:
        return self.world > 1

    def shard(self, batch: np.ndarray) -> np.ndarray:
        """This rank's share of a global batch (ranks beyond its length get an empty share)."""
        return batch[self.rank :: self.world]

    def wrap(self, model: torch.nn.Module, find_unused: bool = False) -> torch.nn.Module:
        """``model`` under DDP when there are several processes; itself otherwise."""
        if not self.active:
            return model
        from torch.nn.parallel import DistributedDataParallel

        ids = [self.device.index] if self.device.type == "cuda" else None
        return DistributedDataParallel(model, device_ids=ids, find_unused_parameters=find_unused)

    def agree(self, flag: bool) -> bool:
        """Rank 0's ``flag`` on every rank (for decisions that read the clock)."""
        if not self.active:
            return flag
        t = torch.tensor([int(flag)], device=self.device if self.device.type == "cuda" else "cpu")
        dist.broadcast(t, 0)
        return bool(t.item())

    def global_mean(self, loss: torch.Tensor, weight: float) -> tuple[torch.Tensor, float]:
        """``(loss to backpropagate, global loss value)`` for this rank's mean ``loss`` over
        ``weight`` items: scaled so that DDP's gradient average is the gradient of the mean over
        the global batch. The value is the same on every rank (NaN anywhere is NaN everywhere,
        so every rank stops together)."""
        if not self.active:
            return loss, float(loss.detach())
        t = torch.stack([loss.detach() * weight, loss.new_tensor(float(weight))])
        dist.all_reduce(t)
        total = float(t[1])
        return loss * (weight * self.world / max(total, 1e-12)), float(t[0]) / max(total, 1e-12)

    def close(self) -> None:
        """Leave the job: every rank meets at a barrier first, so that none tears its
        connections down while a peer's transport still reads them (gloo aborts a process,
        SIGABRT, whose peer vanished under it; rank 0 validates and writes after the loop)."""
        if self.active and dist.is_initialized():
            dist.barrier()
            dist.destroy_process_group()


def setup(device: str) -> Dist:
    """Join the ``torchrun`` job described by the environment, if any (``WORLD_SIZE`` > 1)."""
    from d2m2n.train.common import resolve_device

    world = int(os.environ.get("WORLD_SIZE", "1"))
    if world <= 1:
        return Dist(0, 1, resolve_device(device))
    rank = int(os.environ.get("RANK", "0"))
    local = int(os.environ.get("LOCAL_RANK", "0"))
    dev = resolve_device(device)
    if dev.type == "cuda":
        dev = torch.device("cuda", local)
        torch.cuda.set_device(dev)
    if not dist.is_initialized():
        dist.init_process_group("nccl" if dev.type == "cuda" else "gloo")
    return Dist(rank, world, dev)


def unwrap(model: torch.nn.Module) -> torch.nn.Module:
    """The module inside a DDP wrapper."""
    return getattr(model, "module", model)


# --- resumable training state -----------------------------------------------------------------


def plain_config(cfg) -> dict:
    """A trainer's config as a resume check compares it: every field but the device and the
    time budget (a run stopped by its budget resumes with a larger one: the budget decides only
    where training stops, never what a step does), tuples as lists (as a saved state holds them)."""
    from dataclasses import asdict

    return _plain({k: v for k, v in asdict(cfg).items() if k not in ("device", "time_budget")})


def rng_state(np_rng: np.random.Generator | None, gen: torch.Generator | None) -> dict:
    """Every RNG a trainer uses, as tensors and plain numbers (safe to load)."""
    st: dict = {
        "torch": torch.get_rng_state(),
        "python": _plain(random.getstate()),
        "numpy_global": _plain(np.random.get_state(legacy=False)),  # noqa: NPY002
    }
    if np_rng is not None:
        st["numpy"] = _plain(np_rng.bit_generator.state)
    if gen is not None:
        st["generator"] = gen.get_state()
    return st


def set_rng_state(st: dict, np_rng: np.random.Generator | None, gen: torch.Generator | None):
    torch.set_rng_state(st["torch"])
    py = st["python"]
    random.setstate((py[0], tuple(py[1]), py[2]))
    np.random.set_state(_numpy_global(st["numpy_global"]))  # noqa: NPY002
    if np_rng is not None:
        np_rng.bit_generator.state = st["numpy"]
    if gen is not None:
        gen.set_state(st["generator"])


def _numpy_global(d: dict) -> dict:
    d = dict(d)
    if isinstance(d.get("state"), dict) and "key" in d["state"]:
        d["state"] = {**d["state"], "key": np.asarray(d["state"]["key"], np.uint32)}
    return d


def _plain(x):
    """Tuples/arrays/numpy scalars → lists and Python numbers (``weights_only`` loads them)."""
    if isinstance(x, dict):
        return {k: _plain(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_plain(v) for v in x]
    if isinstance(x, np.ndarray):
        return x.tolist()
    if isinstance(x, np.generic):
        return x.item()
    return x


def save_state(path: Path, state: dict) -> None:
    """Write a training state atomically (temporary file, then rename)."""
    atomic_save(path, lambda f: torch.save(state, f))


def save_training(
    path: Path, cfg, model: torch.nn.Module, opt: torch.optim.Optimizer, history: list, **rest
) -> None:
    """The checkpoint step every trainer takes: settings, model, optimizer (with its schedule),
    the validation history and the trainer's own counters ``rest`` to ``path``, atomically;
    :func:`resume_from` reads it back."""
    state = {"config": plain_config(cfg), "model": model.state_dict()}
    save_state(path, state | {"optimizer": opt.state_dict(), "history": history, **rest})


def load_state(path: Path) -> dict:
    """Read a training state with ``weights_only=True``; one clear error if it is unusable."""
    if not path.is_file():
        raise D2M2NError(f"{flag('resume')}: no training state {path} (run without it first)")
    try:
        return torch.load(path, map_location="cpu", weights_only=True)
    except Exception as e:  # noqa: BLE001 - any unreadable or unsafe file is a user error here
        raise D2M2NError(
            f"{path}: not a readable training state ({type(e).__name__}); it is never run as "
            f"code — delete it and train without {flag('resume')}"
        ) from None


def training_state_path(out: Path | None) -> Path | None:
    """Where a trainer writing into ``out`` keeps its training state."""
    return Path(out) / "state.pt" if out is not None else None


def resume_from(
    out: Path | None,
    config: dict,
    model: torch.nn.Module,
    optimizer: torch.optim.Optimizer,
) -> dict:
    """Load ``out/state.pt`` for ``--resume``: stale temporary files removed, the settings
    checked against ``config``, model and optimizer (with its schedule) restored; returns the
    state."""
    path = training_state_path(out)
    if path is None:
        raise D2M2NError(f"{flag('resume')} needs the output folder of the interrupted run")
    from d2m2n.io import remove_stale_temps

    if path.parent.is_dir():
        remove_stale_temps(path.parent)
    st = load_state(path)
    saved = {k: v for k, v in st["config"].items() if k != "time_budget"}  # older states hold it
    if saved != config:
        raise D2M2NError(
            f"{path}: saved by a run with other settings; resume with the same options"
        )
    model.load_state_dict(st["model"])
    configured = [g["lr"] for g in optimizer.param_groups]  # the rates the run was built with
    optimizer.load_state_dict(st["optimizer"])
    for group, lr in zip(optimizer.param_groups, configured, strict=True):
        group.setdefault("initial_lr", lr)  # states saved before the schedule kept it
    return st
