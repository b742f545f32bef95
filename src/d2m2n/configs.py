"""What every command's config shares: building one from the options given, and writing the
command line that runs it again.

A command's config is a frozen dataclass (``TrainVINConfig``, ``EvaluateConfig``, ``E1Config``,
…): each field's docstring is the option's help, its default the option's default, a ``QUICK``
class dict the ``--quick`` preset, ``check()`` the checks. The CLI declares one option per field
(an option left out is ``None``, so the config's default runs, the one ``--help`` shows) and
library code names an option only through :func:`flag`, the one rule from a field to its flag.
"""

from __future__ import annotations

import shlex
from dataclasses import MISSING, fields, replace
from typing import Any

from d2m2n.errors import D2M2NError


def flag(name: str) -> str:
    """The command-line flag of the config field ``name`` (``comm_range`` -> ``--comm-range``)."""
    return "--" + name.replace("_", "-")


def _default(f) -> Any:
    if f.default is not MISSING:
        return f.default
    return f.default_factory() if f.default_factory is not MISSING else None


def _parse(name: str, value: Any, default: Any) -> Any:
    """A comma-separated option into the tuple its field holds (integers where the default's
    are)."""
    if not isinstance(value, str) or not isinstance(default, tuple):
        return value
    parts = tuple(x.strip() for x in value.split(",") if x.strip())
    if default and all(isinstance(x, int) for x in default):
        try:
            return tuple(int(x) for x in parts)
        except ValueError:
            raise D2M2NError(
                f"{flag(name)} takes comma-separated integers, got {value!r}"
            ) from None
    return parts


def build(cls, quick: bool = False, base=None, /, **given):
    """``cls`` from its defaults (or ``base``), its ``QUICK`` preset when ``quick``, then every
    field given that is not ``None`` (comma-separated text for tuple fields), checked. Names
    that are not fields of ``cls`` are ignored (the command's own options: ``out``, ...)."""
    known = {f.name: _default(f) for f in fields(cls)}
    opts = {k: _parse(k, v, known[k]) for k, v in given.items() if k in known and v is not None}
    preset = getattr(cls, "QUICK", {}) if quick else {}
    if quick and "quick" in known:
        preset = {**preset, "quick": True}
    cfg = replace(base if base is not None else cls(), **{**preset, **opts})
    if hasattr(cfg, "check"):
        cfg.check()
    return cfg


def command_line(prog: str, cfg, **first: Any) -> str:
    """``prog`` with the options ``first`` (e.g. ``out``) and every field of ``cfg`` that differs
    from its default: the command that runs (or resumes) ``cfg`` again."""
    words = shlex.split(prog)
    for name, value in first.items():
        words += [flag(name), str(value)]
    for f in fields(cfg):
        value, default = getattr(cfg, f.name), _default(f)
        if value == default or value is None:
            continue
        if isinstance(value, bool):
            words.append(flag(f.name if value else f"no_{f.name}"))
        elif isinstance(value, tuple | list):
            words += [flag(f.name), ",".join(map(str, value))]
        elif isinstance(value, float):
            words += [flag(f.name), f"{value:g}"]
        else:
            words += [flag(f.name), str(value)]
    return shlex.join(words)


MESSAGE_BITS = (1, 16)
"""Bits a quantised memory value may take (a code of 1 to 16 bits)."""


def check_message_bits(bits: int | None, name: str = "message_bits") -> None:
    """The one check of a message's bits per value (``None``: float32)."""
    lo, hi = MESSAGE_BITS
    if bits is not None and not lo <= bits <= hi:
        raise D2M2NError(f"{flag(name)} must be {lo}..{hi}, got {bits}")
