"""SIMPLE and COMPLEX map generators and the (source, goal) selection rules (docs/world.md).

- **SIMPLE**: tetrominoes (I, O, T, S, Z, J, L, each in a random rotation) dropped at random,
  never overlapping, until at least 20% of the cells are occupied. No border walls (cells outside
  the map are occupied anyway). Pairs: BFS length ``< 1.5 ×`` Manhattan distance.
- **COMPLEX**: random floorplans. Border walls; the interior is split into rooms by recursive
  division with one-cell-thick walls (minimum room side 2 or 3, drawn per map); rooms stop being
  split at a random size so that about 35% of the interior ends up occupied. Doors are then cut
  along a random spanning tree of the room-adjacency graph (so every room is reachable), plus a
  second door between some other adjacent rooms. Pairs: BFS length ``≥ 2 ×`` Manhattan distance.
  ``style="authors"``: the floorplans of the authors' public generator instead (straight walls
  running wall to wall, no filled rooms, doors on a depth-first spanning tree only: the room
  graph is a tree, so paths are long; about 31% of the interior occupied). Same pair rule.

Everything is seeded through the ``numpy.random.Generator`` passed in.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import scipy.ndimage

from d2m2n.configs import flag
from d2m2n.configs.data import GENERATORS, STYLES, check_dataset
from d2m2n.errors import D2M2NError
from d2m2n.world.expert import expert_labels
from d2m2n.world.scenarios import Scenarios

DATASETS = GENERATORS
SIZES = (12, 16, 20, 24)

# --- SIMPLE -------------------------------------------------------------------------------------

_TETROMINOES = {
    "I": [(0, 0), (0, 1), (0, 2), (0, 3)],
    "O": [(0, 0), (0, 1), (1, 0), (1, 1)],
    "T": [(0, 0), (0, 1), (0, 2), (1, 1)],
    "S": [(0, 1), (0, 2), (1, 0), (1, 1)],
    "Z": [(0, 0), (0, 1), (1, 1), (1, 2)],
    "J": [(0, 0), (1, 0), (1, 1), (1, 2)],
    "L": [(0, 2), (1, 0), (1, 1), (1, 2)],
}


def _rotations(cells: list[tuple[int, int]]) -> np.ndarray:
    """The four 90° rotations of a piece, each shifted to start at (0, 0): (4, 4, 2)."""
    out = []
    pts = np.array(cells)
    for _ in range(4):
        out.append(pts - pts.min(0))
        pts = np.stack([pts[:, 1], -pts[:, 0]], 1)  # rotate by 90°
    return np.stack(out)


PIECES = np.stack([_rotations(c) for c in _TETROMINOES.values()])  # (7 shapes, 4 rots, 4, 2)


def shape_of(size: int | tuple[int, int]) -> tuple[int, int]:
    """``(H, W)`` of a map side (square) or a ``(height, width)`` pair."""
    h, w = (size, size) if np.ndim(size) == 0 else size
    return int(h), int(w)


def simple_grids(
    n: int, size: int | tuple[int, int], rng: np.random.Generator, occupancy: float = 0.20
) -> np.ndarray:
    """``n`` SIMPLE maps ``(n, H, W)`` uint8 (``size``: a side or ``(H, W)``), all placed in
    one batched loop."""
    h, w = shape_of(size)
    grids = np.zeros((n, h, w), dtype=bool)
    target = int(np.ceil(occupancy * h * w))
    active = np.arange(n)
    for _ in range(100 * target):  # generous bound; each round places a piece in most maps
        if active.size == 0:
            break
        k = active.size
        offs = PIECES[rng.integers(0, 7, k), rng.integers(0, 4, k)]  # (k, 4, 2)
        ext = offs.max(1)  # (k, 2)
        r0 = rng.integers(0, h - ext[:, 0])  # (k,)
        c0 = rng.integers(0, w - ext[:, 1])
        rows = offs[..., 0] + r0[:, None]  # (k, 4)
        cols = offs[..., 1] + c0[:, None]
        ok = ~grids[active[:, None], rows, cols].any(1)  # no overlap with earlier pieces
        grids[active[ok][:, None], rows[ok], cols[ok]] = True
        active = active[grids[active].sum((1, 2)) < target]
    return grids.astype(np.uint8)


# --- COMPLEX ------------------------------------------------------------------------------------

# Measured (`d2m2n generate --stats`): recursive division with one-cell walls alone occupies only
# 27-34% of the interior (less at 12x12); real floorplans also have closed-off cells (shafts,
# closets), so small rooms are filled solid, keeping every other room connected, until the
# interior occupancy reaches a per-map target drawn around 35%.
_TARGET_OCCUPANCY = (0.33, 0.37)
_FILL_MAX_AREA = 9
_SECOND_DOOR_P = 0.15


def _floorplan(shape: tuple[int, int], rng: np.random.Generator) -> np.ndarray:
    """One COMPLEX map ``(H, W)`` uint8: recursive division, closets, spanning-tree doors."""
    g = np.zeros(shape, dtype=np.uint8)
    g[0, :] = g[-1, :] = g[:, 0] = g[:, -1] = 1
    m = 2 if rng.random() < 0.75 else 3  # minimum room side
    stack = [(1, 1, shape[0] - 2, shape[1] - 2)]  # free rectangles, inclusive corners
    while stack:
        r0, c0, r1, c1 = stack.pop()
        h, w = r1 - r0 + 1, c1 - c0 + 1
        can_h, can_v = h >= 2 * m + 1, w >= 2 * m + 1  # a wall leaves >= m cells on each side
        if not (can_h or can_v):
            continue
        horizontal = can_h and (not can_v or h > w or (h == w and rng.random() < 0.5))
        if horizontal:
            wr = int(rng.integers(r0 + m, r1 - m + 1))
            g[wr, c0 : c1 + 1] = 1
            stack += [(r0, c0, wr - 1, c1), (wr + 1, c0, r1, c1)]
        else:
            wc = int(rng.integers(c0 + m, c1 - m + 1))
            g[r0 : r1 + 1, wc] = 1
            stack += [(r0, c0, r1, wc - 1), (r0, wc + 1, r1, c1)]
    rooms, n = scipy.ndimage.label(g == 0)  # 4-connected rooms, labels 1..n
    edges: dict[tuple[int, int], list[tuple[int, int]]] = {}
    for a, b, cell in _door_candidates(g, rooms):
        edges.setdefault((min(a, b), max(a, b)), []).append(cell)
    alive = set(range(1, n + 1))
    interior = (shape[0] - 2) * (shape[1] - 2)
    target = rng.uniform(*_TARGET_OCCUPANCY)
    area = np.bincount(rooms.ravel(), minlength=n + 1)
    walls = int(g[1:-1, 1:-1].sum())
    for room in rng.permutation(np.arange(1, n + 1)):
        # occupancy once doors are cut (about one per remaining room)
        if (walls - (len(alive) - 1)) / interior >= target:
            break
        room = int(room)
        if area[room] > _FILL_MAX_AREA or len(alive) <= 2:
            continue
        rest = alive - {room}
        if _connected(rest, [e for e in edges if e[0] in rest and e[1] in rest]):
            alive = rest
            g[rooms == room] = 1
            walls += int(area[room])
    live_edges = [e for e in edges if e[0] in alive and e[1] in alive]
    order = [live_edges[i] for i in rng.permutation(len(live_edges))]
    parent = {r: r for r in alive}

    def find(x: int) -> int:
        while parent[x] != x:
            parent[x] = parent[parent[x]]
            x = parent[x]
        return x

    for a, b in order:  # randomized Kruskal: a random spanning tree, plus a few second doors
        ra, rb = find(a), find(b)
        if ra != rb or rng.random() < _SECOND_DOOR_P:
            parent[ra] = rb
            cells = edges[(a, b)]
            r, c = cells[int(rng.integers(len(cells)))]
            g[r, c] = 0
    return g


def _connected(nodes: set[int], edges: list[tuple[int, int]]) -> bool:
    """True when ``edges`` connect all of ``nodes``."""
    if not nodes:
        return True
    adj: dict[int, list[int]] = {v: [] for v in nodes}
    for a, b in edges:
        adj[a].append(b)
        adj[b].append(a)
    first = next(iter(nodes))
    seen, todo = {first}, [first]
    while todo:
        for v in adj[todo.pop()]:
            if v not in seen:
                seen.add(v)
                todo.append(v)
    return len(seen) == len(nodes)


def _door_candidates(g: np.ndarray, rooms: np.ndarray):
    """Wall cells with two different rooms on opposite sides: (room a, room b, (r, c))."""
    wall = np.zeros_like(g, dtype=bool)
    wall[1:-1, 1:-1] = g[1:-1, 1:-1] == 1
    rr, cc = np.nonzero(wall)
    for dr, dc in ((0, 1), (1, 0)):
        a = rooms[rr - dr, cc - dc]
        b = rooms[rr + dr, cc + dc]
        ok = (a > 0) & (b > 0) & (a != b)
        for r, c, x, y in zip(rr[ok], cc[ok], a[ok], b[ok], strict=True):
            yield int(x), int(y), (int(r), int(c))


def _authors_floorplan(shape: tuple[int, int], rng: np.random.Generator) -> np.ndarray:
    """One floorplan in the style of the authors' public generator ``(H, W)`` uint8.

    Recursive division with straight one-cell walls running wall to wall (a region is left alone
    when both sides are at most 3, otherwise its longer side is cut, a coin flip when square, at
    an offset leaving at least 2 cells each side; a side shorter than 5 is not cut), no filled
    rooms, and doors only along a depth-first spanning tree of the rooms: the room graph is a
    tree. Between rooms above and below each other the first door candidate of a row-major scan
    is kept and each later one replaces it with probability 1/3; between rooms left and right the
    last one is kept.
    """
    g = np.zeros(shape, dtype=np.uint8)
    g[0, :] = g[-1, :] = g[:, 0] = g[:, -1] = 1
    stack = [(1, 1, shape[0] - 2, shape[1] - 2)]  # free rectangles, inclusive corners
    while stack:
        r0, c0, r1, c1 = stack.pop()
        h, w = r1 - r0 + 1, c1 - c0 + 1
        if h <= 3 and w <= 3:
            continue
        horizontal = h > w or (h == w and rng.random() < 0.5)  # a row wall cuts the height
        side = h if horizontal else w
        if side < 5:
            continue
        if horizontal:
            wr = int(rng.integers(r0 + 2, r1 - 1))  # >= 2 free rows on each side
            g[wr, c0 : c1 + 1] = 1
            stack += [(r0, c0, wr - 1, c1), (wr + 1, c0, r1, c1)]
        else:
            wc = int(rng.integers(c0 + 2, c1 - 1))
            g[r0 : r1 + 1, wc] = 1
            stack += [(r0, c0, r1, wc - 1), (r0, wc + 1, r1, c1)]
    rooms, n = scipy.ndimage.label(g == 0)  # 4-connected rooms, labels 1..n in scan order
    doors: dict[tuple[int, int], tuple[int, int]] = {}
    for r in range(1, shape[0] - 1):
        for c in range(1, shape[1] - 1):
            if not g[r, c]:
                continue
            a, b = int(rooms[r - 1, c]), int(rooms[r + 1, c])  # above and below
            if a and b and a != b:
                key = (min(a, b), max(a, b))
                if key not in doors or rng.random() < 1 / 3:
                    doors[key] = (r, c)
            a, b = int(rooms[r, c - 1]), int(rooms[r, c + 1])  # left and right: the last one
            if a and b and a != b:
                doors[(min(a, b), max(a, b))] = (r, c)
    adj: dict[int, list[int]] = {v: [] for v in range(1, n + 1)}
    for a, b in doors:
        adj[a].append(b)
        adj[b].append(a)
    start = int(rng.integers(1, n + 1))
    seen, todo = {start}, [(start, iter(rng.permutation(adj[start]).tolist()))]
    while todo:  # depth-first, shuffled neighbour order: one door per tree edge
        room, nbrs = todo[-1]
        nxt = next((v for v in nbrs if v not in seen), None)
        if nxt is None:
            todo.pop()
            continue
        seen.add(nxt)
        g[doors[(min(room, nxt), max(room, nxt))]] = 0
        todo.append((nxt, iter(rng.permutation(adj[nxt]).tolist())))
    return g


MAX_SIDE = 256
"""The largest side the generators draw (benchmark maps and files of any size up to 4096 load)."""


def complex_grids(
    n: int, size: int | tuple[int, int], rng: np.random.Generator, style: str = "project"
) -> np.ndarray:
    """``n`` COMPLEX floorplans ``(n, H, W)`` uint8 of ``style`` (``size``: a side or
    ``(H, W)``)."""
    shape = shape_of(size)
    if min(shape) < 5:
        raise D2M2NError(f"COMPLEX maps need sides >= 5, got {shape[0]}x{shape[1]}")
    if style not in STYLES:
        raise D2M2NError(f"unknown floorplan style {style!r}; choose one of {', '.join(STYLES)}")
    one = _floorplan if style == "project" else _authors_floorplan
    return np.stack([one(shape, rng) for _ in range(n)]) if n else np.zeros((0, *shape), np.uint8)


def make_grids(
    dataset: str,
    n: int,
    size: int | tuple[int, int],
    rng: np.random.Generator,
    style: str = "project",
) -> np.ndarray:
    """``n`` maps of ``dataset`` ('simple' or 'complex', the latter of ``style``),
    ``(n, H, W)`` uint8 (``size``: a side or ``(H, W)``)."""
    check_dataset(dataset)
    if not all(4 <= x <= MAX_SIDE for x in shape_of(size)):
        h, w = shape_of(size)
        raise D2M2NError(f"map sides must be between 4 and {MAX_SIDE}, got {h}x{w}")
    if dataset == "simple":
        if style != "project":
            raise D2M2NError(f"{flag('style')} is for complex maps (floorplans)")
        return simple_grids(n, size, rng)
    return complex_grids(n, size, rng, style)


# --- (source, goal) rules -------------------------------------------------------------------------

RULES: dict[str, Callable[[np.ndarray, np.ndarray], np.ndarray]] = {
    # BFS length d against Manhattan distance m (both arrays, d > 0 where it is checked)
    "simple": lambda d, m: d < 1.5 * m,
    "complex": lambda d, m: d >= 2 * m,
    "any": lambda d, m: d >= 1,
}
DATASET_RULE = {"simple": "simple", "complex": "complex"}


def _pick(allowed: np.ndarray, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """A uniform random True cell of each map ``(n, H, W)``; returns cells (n, 2) and ok (n,)."""
    n, h, w = allowed.shape
    scores = np.where(allowed, rng.random(allowed.shape), -1.0).reshape(n, -1)  # (n, H*W)
    flat = scores.argmax(1)
    return np.stack([flat // w, flat % w], 1), allowed.reshape(n, -1).any(1)


def sample_tasks(
    grids: np.ndarray,
    robots: int,
    goals: int,
    rule: str,
    rng: np.random.Generator,
    corner_cutting: bool = True,
    attempts: int = 20,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Starts and goal chains for every map, batched over maps.

    Each robot gets a start and ``goals`` goals; every leg (start → goal 1 → goal 2 …) satisfies
    ``rule``; starts are distinct across robots, and so are the goals of the same index.

    Returns:
        starts ``(n, R, 2)`` int64, goals ``(n, R, G, 2)`` int64, ok ``(n,)`` bool (False where no
        valid chain was found in ``attempts`` tries: regenerate that map).
    """
    if rule not in RULES:
        raise D2M2NError(f"unknown pair rule {rule!r}; choose one of {', '.join(RULES)}")
    n, h, w = grids.shape
    free = grids == 0
    rows, cols = np.indices((h, w))
    flat_free = free.reshape(n, -1)
    fallback = np.stack([flat_free.argmax(1) // w, flat_free.argmax(1) % w], 1)  # some free cell
    if not flat_free.any(1).all():
        raise D2M2NError("a map has no free cell")
    starts = np.zeros((n, robots, 2), np.int64)
    chain = np.zeros((n, robots, goals, 2), np.int64)
    ok = np.ones(n, bool)
    used = np.zeros((goals + 1, n, h, w), bool)  # used[0]: starts, used[k]: k-th goals
    for r in range(robots):
        todo = np.flatnonzero(ok)
        for _ in range(attempts):
            if todo.size == 0:
                break
            sub = grids[todo]
            pos, has = _pick(free[todo] & ~used[0, todo], rng)
            pos = np.where(has[:, None], pos, fallback[todo])  # keep BFS sources on free cells
            start = pos
            legs = np.zeros((todo.size, goals, 2), np.int64)
            good = has.copy()
            for k in range(goals):
                d = expert_labels(sub, pos, corner_cutting).dist.astype(np.int64)  # d to pos
                manh = np.abs(rows - pos[:, None, None, 0]) + np.abs(cols - pos[:, None, None, 1])
                cand = (d > 0) & RULES[rule](d, manh) & ~used[k + 1, todo]
                nxt, has = _pick(cand, rng)
                good &= has
                nxt = np.where(has[:, None], nxt, fallback[todo])
                legs[:, k] = nxt
                pos = nxt
            done = todo[good]
            starts[done, r] = start[good]
            chain[done, r] = legs[good]
            used[0, done, starts[done, r, 0], starts[done, r, 1]] = True
            for k in range(goals):
                used[k + 1, done, chain[done, r, k, 0], chain[done, r, k, 1]] = True
            todo = todo[~good]
        ok[todo] = False
    return starts, chain, ok


def collect_scenarios(draw, episodes: int, meta: dict, error: str, tries: int = 1000) -> Scenarios:
    """Call ``draw(need) -> (grids, starts, goals, ok)`` until ``episodes`` episodes are kept.

    ``meta`` gets the package version; raises :class:`D2M2NError` with ``error`` if ``tries``
    draws do not suffice.
    """
    from d2m2n import __version__

    parts: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []
    need = episodes
    for _ in range(tries):
        if need == 0:
            break
        g, st, gl, ok = draw(need)
        parts.append((g[ok], st[ok], gl[ok]))
        need = max(0, need - int(ok.sum()))
    if need:
        raise D2M2NError(error)
    grids, starts, chain = (np.concatenate(x)[:episodes] for x in zip(*parts, strict=True))
    return Scenarios(grids.astype(np.uint8), starts, chain, {**meta, "version": __version__})
