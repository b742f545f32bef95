"""What every command's config shares: building one from the options given, and writing the
command line that runs it again.

A command's config is a frozen dataclass (``TrainVINConfig``, ``EvaluateConfig``, ``E1Config``,
…): each field's docstring is the option's help, its default the option's default, a ``QUICK``
class dict the ``--quick`` preset, ``check()`` the checks. The CLI declares one option per field
(an option left out is ``None``, so the config's default runs, the one ``--help`` shows) and
library code names an option only through :func:`flag`, the one rule from a field to its flag.
"""

from __future__ import annotations

import ast
import functools
import shlex
from dataclasses import MISSING, fields, replace
from pathlib import Path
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


MESSAGE_BITS = (1, 16)
"""Bits a quantised memory value may take (a code of 1 to 16 bits)."""


def check_message_bits(bits: int | None, name: str = "message_bits") -> None:
    """The one check of a message's bits per value (``None``: float32)."""
    lo, hi = MESSAGE_BITS
    if bits is not None and not lo <= bits <= hi:
        raise D2M2NError(f"{flag(name)} must be {lo}..{hi}, got {bits}")


@functools.cache
def documented_fields(source: Path, cls: str) -> dict[str, tuple[str, str, str]]:
    """``{field: (default as shown, docstring, annotation)}`` of the config class ``cls`` in the
    module file ``source``, read from the source, not imported (so ``--help`` stays fast); a
    default naming a constant of the module shows the constant's value, a tuple its
    comma-separated items."""
    tree = ast.parse(Path(source).read_text())
    consts = {}
    for n in (n for n in tree.body if isinstance(n, ast.Assign)):
        for t in n.targets:  # NAME = value, and A, B = a, b
            tup = isinstance(t, ast.Tuple)
            pairs = zip(t.elts, n.value.elts, strict=True) if tup else [(t, n.value)]
            consts |= {x.id: v for x, v in pairs if isinstance(x, ast.Name)}
    node = next(n for n in tree.body if isinstance(n, ast.ClassDef) and n.name == cls)
    out = {}
    for a, b in zip(node.body, [*node.body[1:], None], strict=True):
        if isinstance(a, ast.AnnAssign) and isinstance(a.target, ast.Name) and a.value:
            value = a.value
            if isinstance(value, ast.Name) and value.id in consts:
                value = consts[value.id]
            shown = ast.unparse(value).strip("'\"")
            if isinstance(value, ast.Tuple):  # a comma-separated option
                elts = [consts.get(getattr(e, "id", None), e) for e in value.elts]
                shown = ",".join(ast.unparse(e).strip("'\"") for e in elts) or "all"
            doc = b.value.value if isinstance(b, ast.Expr) else ""  # the string under it
            out[a.target.id] = (shown, " ".join(str(doc).split()), ast.unparse(a.annotation))
    return out
