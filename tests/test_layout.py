"""The source layout is the architecture: packages in layers that import only downward, no
import circles, few modules at the top, and every module on the map in docs/README.md."""

import ast
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SRC = ROOT / "src" / "d2m2n"

LAYERS = (
    ("errors",),
    ("io", "metrics", "configs"),
    ("sweep",),
    ("world",),
    ("maps",),
    ("models",),
    ("checkpoints",),
    ("agents",),
    ("evaluation", "memory_eval", "envs", "render"),
    ("train",),
    ("experiments",),
    ("bench",),
    ("cli",),
    ("__main__",),
)
"""Bottom first: a module imports from its own unit (a package, or a module at the top) or from a
unit of a lower layer, never from one beside it or above it."""


def _modules() -> dict[str, Path]:
    out = {}
    for p in SRC.rglob("*.py"):
        parts = p.relative_to(SRC.parent).with_suffix("").parts
        name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
        out[name] = p
    return out


def _imports(mods: dict[str, Path]) -> dict[str, set[str]]:
    """Every d2m2n module each module imports, at the top or inside a function."""
    edges = {}
    for name, p in mods.items():
        package = name if p.name == "__init__.py" else name.rsplit(".", 1)[0]
        found = set()
        for node in ast.walk(ast.parse(p.read_text())):
            if isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                base = node.module or ""
                if node.level:
                    up = package.split(".")[: len(package.split(".")) - node.level + 1]
                    base = ".".join([*up, base] if base else up)
                targets = [base, *(f"{base}.{a.name}" for a in node.names)]
            else:
                continue
            for t in targets:
                while t and t not in mods:
                    t = t.rpartition(".")[0]
                if t and t not in (name, "d2m2n"):
                    found.add(t)
        edges[name] = found
    return edges


def _unit(module: str) -> str:
    return module.split(".")[1] if module != "d2m2n" else ""


def _layer(module: str) -> int:
    unit = _unit(module)
    for k, units in enumerate(LAYERS):
        if unit in units:
            return k
    raise AssertionError(f"{module}: its unit {unit!r} has no layer in LAYERS")


def test_every_import_goes_down_the_layers():
    mods = _modules()
    up = [
        f"{m} -> {t}"
        for m, targets in _imports(mods).items()
        if m != "d2m2n"
        for t in targets
        if _unit(t) != _unit(m) and _layer(t) >= _layer(m)
    ]
    assert not up, up


def test_no_module_imports_another_in_a_circle():
    edges = _imports(_modules())
    seen: dict[str, int] = {}  # 1: on the current path, 2: done
    circles = []

    def visit(m, path):
        seen[m] = 1
        for t in sorted(edges[m]):
            if seen.get(t) == 1:
                circles.append(" -> ".join([*path[path.index(t) :], t]))
            elif t not in seen:
                visit(t, [*path, t])
        seen[m] = 2

    for m in sorted(edges):
        if m not in seen:
            visit(m, [m])
    assert not circles, circles


def test_at_most_ten_modules_at_the_top():
    top = [p.name for p in SRC.glob("*.py") if p.name not in ("__init__.py", "__main__.py")]
    assert len(top) <= 10, sorted(top)


def test_the_contributors_map_names_every_module_and_nothing_else():
    text = (ROOT / "docs" / "README.md").read_text()
    listed = set(re.findall(r"^\| `([\w/]+\.py)` \|", text, re.MULTILINE))
    real = {
        str(p.relative_to(SRC))
        for p in SRC.rglob("*.py")
        if p.name not in ("__init__.py", "__main__.py")
    }
    assert real - listed == set(), f"modules missing from docs/README.md: {sorted(real - listed)}"
    assert listed - real == set(), (
        f"docs/README.md names modules that do not exist: {sorted(listed - real)}"
    )


def test_every_module_imports():
    """The fast tier touches every module: each one imports (a module no test runs still fails
    here when an import of it breaks)."""
    import importlib

    names = sorted(m for m in _modules() if not m.endswith("__main__"))
    for name in names:
        importlib.import_module(name)
    assert len(names) > 60
