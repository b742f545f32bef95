"""Trainers, one per model, and the loop pieces they share."""

from __future__ import annotations

import importlib

from d2m2n.configs import build

TRAINERS = {  # module under d2m2n.train: (config class, trainer, what it writes into its out)
    "vin": ("TrainVINConfig", "train_vin", "vin.safetensors"),
    "memory": ("TrainMMConfig", "train_mm", "mm.safetensors"),
    "d2m2n": ("TrainD2M2NConfig", "train_d2m2n", "vin.safetensors and mm.safetensors"),
    "magat": ("TrainMAGATConfig", "train_magat", "magat.safetensors"),
}


def run_trainer(module: str, given: dict):
    """Train the model of ``d2m2n.train.<module>`` from a command's options: its config built
    from ``given`` (``quick`` the preset; ``out`` and ``resume`` the command's own); returns the
    trainer's result and what it wrote."""
    cls, fn, what = TRAINERS[module]
    mod = importlib.import_module(f"d2m2n.train.{module}")
    cfg = build(getattr(mod, cls), given.get("quick", False), **given)
    resume = {"resume": given["resume"]} if "resume" in given else {}
    return getattr(mod, fn)(cfg, out=given["out"], **resume), what
