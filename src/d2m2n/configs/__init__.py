"""Every command's config, and what they share: declaring a field as an option, building a
config from the options given, and writing the command line that runs it again.

A command's config is a frozen dataclass in a module of this package, which imports no torch (so
the CLI reads them for ``--help`` at once): each field is an :func:`option` (its default and its
help), a ``QUICK`` class dict is the ``--quick`` preset, ``check()`` the checks (importing what
they need when they run). The CLI declares one option per field (an option left out is ``None``,
so the config's default runs, the one ``--help`` shows) and library code names an option only
through :func:`flag`, the one rule from a field to its flag.
"""

from __future__ import annotations

import shlex
from dataclasses import MISSING, field, fields, replace
from pathlib import Path
from typing import Any

from d2m2n.errors import D2M2NError


def option(
    default: Any, help: str, *flags: str, argument: bool = False, repeated: bool = False
) -> Any:
    """A config field that is a command-line option: its ``default``, its ``help`` (one
    sentence or a few) and, where its flag is not :func:`flag` of its name, its ``flags``
    (``argument``: a positional argument; ``repeated``: a tuple given by repeating the option,
    not as comma-separated text)."""
    meta = {"help": help, "flags": flags, "argument": argument, "repeated": repeated}
    return field(default=default, metadata=meta)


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


def _plain(value: Any) -> Any:
    """A path as text, a repeated option (a list) as a tuple: what a frozen config holds."""
    if isinstance(value, Path):
        return str(value)
    if isinstance(value, list):
        return tuple(map(_plain, value))
    return value


def build(cls, quick: bool = False, base=None, /, **given):
    """``cls`` from its defaults (or ``base``), its ``QUICK`` preset when ``quick``, then every
    field given that is not ``None`` (comma-separated text for tuple fields, paths as text,
    lists as tuples), checked. Names
    that are not fields of ``cls`` are ignored (the command's own options: ``out``, ...)."""
    known = {f.name: _default(f) for f in fields(cls)}
    given = {k: _plain(v) for k, v in given.items() if k in known and v is not None}
    opts = {k: _parse(k, v, known[k]) for k, v in given.items()}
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


def check_choice(value: str, choices, what: str) -> None:
    """One line naming the ``choices`` when ``value`` is not one of them."""
    if value not in choices:
        raise D2M2NError(f"unknown {what} {value!r}; choose one of {', '.join(choices)}")


MESSAGE_BITS = (1, 16)
"""Bits a quantised memory value may take (a code of 1 to 16 bits)."""


def check_message_bits(bits: int | None, name: str = "message_bits") -> None:
    """The one check of a message's bits per value (``None``: float32)."""
    lo, hi = MESSAGE_BITS
    if bits is not None and not lo <= bits <= hi:
        raise D2M2NError(f"{flag(name)} must be {lo}..{hi}, got {bits}")
