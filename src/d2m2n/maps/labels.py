"""Expert-label datasets for the learners: every free cell of each (map, goal) labelled at once.

A :class:`LabelSet` stores maps once and, per (map, goal) pair, the BFS distance field (int16,
-1 = obstacle / unreachable) and the optimal-action sets as one uint8 bitmask per cell (bit ``a``
= action ``a`` optimal). A "labelled state" is a free cell that can reach the goal, other than
the goal itself: the unit the paper counts its dataset in (300K–1.5M per size, 5:1 train:test).
Train and test maps are deduplicated by content hash and never overlap.
"""

from __future__ import annotations

import hashlib
import json
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from d2m2n.configs.data import LabelsConfig
from d2m2n.errors import D2M2NError
from d2m2n.io import atomic_save
from d2m2n.maps.generators import make_grids
from d2m2n.world.expert import expert_labels

KEYS = ("grids", "map_index", "goals", "dist", "optimal")


@dataclass(frozen=True)
class LabelSet:
    """Maps and their dense expert labels."""

    grids: np.ndarray  # (M, H, W) uint8
    map_index: np.ndarray  # (N,) int32, the map of each (map, goal) pair
    goals: np.ndarray  # (N, 2) int16
    dist: np.ndarray  # (N, H, W) int16
    optimal: np.ndarray  # (N, H, W) uint8 bitmask
    meta: dict = field(default_factory=dict)

    @property
    def states(self) -> int:
        """Number of labelled states (free cells that reach the goal, goal excluded)."""
        return int((self.dist > 0).sum())

    def __len__(self) -> int:
        return len(self.goals)


def map_hashes(grids: np.ndarray) -> list[str]:
    """A content hash per map (shape included), for deduplication."""
    return [
        hashlib.blake2b(g.tobytes() + str(g.shape).encode(), digest_size=16).hexdigest()
        for g in grids
    ]


def save_map_hashes(path, grids: np.ndarray) -> None:
    """Write the hashes of ``grids`` (:func:`map_hashes`, 16 bytes a map) to ``path`` (.npy): a
    checkpoint's training maps, kept beside it so that held-out checks need not remake them."""
    from d2m2n.io import atomic_save

    digests = np.array([bytes.fromhex(h) for h in sorted(set(map_hashes(grids)))], dtype="S16")
    atomic_save(path, lambda f: np.save(f, digests.view(np.uint8).reshape(-1, 16)))


def load_map_hashes(path) -> frozenset[str]:
    """The map hashes :func:`save_map_hashes` wrote (plain array, never pickled code)."""
    arr = np.load(path, allow_pickle=False)
    return frozenset(bytes(row).hex() for row in arr)


def unseen(grids: np.ndarray, seen: set[str] | frozenset[str] | np.ndarray) -> np.ndarray:
    """Mask ``(N,)`` of the maps of ``grids`` not among ``seen`` (map hashes, or maps to hash):
    the one held-out filter between training and evaluation maps."""
    if not isinstance(seen, set | frozenset):
        seen = set(map_hashes(seen))
    return np.array([h not in seen for h in map_hashes(grids)], bool)


def command(cfg: LabelsConfig, out: Path) -> str:
    """``d2m2n labels``: write ``cfg``'s train and test sets into ``out``; returns what was
    written."""
    train, test = make_labels(
        cfg.dataset,
        cfg.size,
        cfg.states,
        cfg.seed,
        cfg.test_fraction,
        cfg.goals_per_map,
        progress=True,
        style=cfg.style,
    )
    save_labels(out / "train.npz", train)
    save_labels(out / "test.npz", test)
    return (
        f"wrote {out}/train.npz ({train.states} states, {len(train.grids)} maps) and "
        f"{out}/test.npz ({test.states} states, {len(test.grids)} maps)"
    )


def make_labels(
    dataset: str,
    size: int,
    states: int,
    seed: int = 0,
    test_fraction: float = 1 / 6,
    goals_per_map: int = 2,
    corner_cutting: bool = True,
    progress: bool = False,
    style: str = "project",
) -> tuple[LabelSet, LabelSet]:
    """Generate at least ``states`` labelled states, split by map into (train, test).

    Maps are deduplicated by hash before the split, so no map is in both sets; ``style``: the
    COMPLEX floorplan style (:data:`d2m2n.maps.generators.STYLES`).
    """
    from d2m2n import __version__

    if states < 1:
        raise D2M2NError("states must be at least 1")
    if not 0 < test_fraction < 1:
        raise D2M2NError("test fraction must lie strictly between 0 and 1")
    rng = np.random.default_rng(seed)
    grids_parts: list[np.ndarray] = []
    seen: set[str] = set()
    total = 0
    chunk = 512
    from tqdm import tqdm

    bar = tqdm(total=states, desc=f"labels {dataset} {size}", unit="state", disable=not progress)
    pairs: list[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]] = []
    n_maps = 0
    while total < states:
        g = make_grids(dataset, chunk, size, rng, style)
        keep = []
        for i, hsh in enumerate(map_hashes(g)):
            if hsh not in seen:
                seen.add(hsh)
                keep.append(i)
        g = g[keep]
        free = (g == 0).reshape(len(g), -1)
        scores = np.where(free[:, None, :], rng.random((len(g), goals_per_map, free.shape[1])), -1)
        flat = scores.argmax(-1)  # (m, goals_per_map): distinct-or-not random free cells
        goals = np.stack([flat // size, flat % size], -1).reshape(-1, 2)
        idx = np.repeat(np.arange(len(g)), goals_per_map) + n_maps
        lab = expert_labels(np.repeat(g, goals_per_map, axis=0), goals, corner_cutting)
        pairs.append((idx, goals, lab.dist, lab.optimal))
        grids_parts.append(g)
        n_maps += len(g)
        got = int((lab.dist > 0).sum())
        total += got
        bar.update(got)
    bar.close()
    grids = np.concatenate(grids_parts)
    idx, goals, dist, optimal = (np.concatenate(x) for x in zip(*pairs, strict=True))
    # Split maps (not pairs) so that train and test never share a map.
    perm = rng.permutation(len(grids))
    n_test = max(1, int(round(test_fraction * len(grids))))
    is_test = np.zeros(len(grids), bool)
    is_test[perm[:n_test]] = True
    meta = {
        "dataset": dataset,
        "size": size,
        "seed": seed,
        "version": __version__,
        "goals_per_map": goals_per_map,
        "corner_cutting": corner_cutting,
        "test_fraction": test_fraction,
    }
    train, test = (
        _split(mask, grids, idx, goals, dist, optimal, {**meta, "split": split})
        for split, mask in (("train", ~is_test), ("test", is_test))
    )
    return train, test


def _split(mask, grids, idx, goals, dist, optimal, meta: dict) -> LabelSet:
    """The labels of the maps ``mask`` selects, their map indices renumbered from 0."""
    maps = np.flatnonzero(mask)
    remap = np.full(len(grids), -1, np.int64)
    remap[maps] = np.arange(len(maps))
    sel = mask[idx]
    return LabelSet(
        grids[maps],
        remap[idx[sel]].astype(np.int32),
        goals[sel].astype(np.int16),
        dist[sel],
        optimal[sel],
        meta,
    )


def save_labels(path: str | os.PathLike, ls: LabelSet) -> None:
    """Write a :class:`LabelSet` to ``path`` (.npz) atomically."""
    arrays = {k: getattr(ls, k) for k in KEYS}
    arrays["meta"] = np.array(json.dumps(ls.meta, sort_keys=True))
    atomic_save(path, lambda f: np.savez(f, **arrays))


def load_labels(path: str | os.PathLike) -> LabelSet:
    """Read a label file written by :func:`save_labels`, checking keys and shapes."""
    p = Path(path)
    if not p.is_file():
        raise D2M2NError(f"{p}: no such file")
    try:
        with np.load(p, allow_pickle=False) as z:
            missing = set(KEYS) - set(z.files)
            if missing:
                raise D2M2NError(f"{p}: not a label file (missing {', '.join(sorted(missing))})")
            arrays = {k: z[k] for k in KEYS}
            meta = json.loads(str(z["meta"])) if "meta" in z.files else {}
    except D2M2NError:
        raise
    except Exception as e:  # untrusted bytes: zipfile and numpy raise many kinds on corruption
        raise D2M2NError(f"{p}: not a readable label file ({type(e).__name__})") from None
    ls = LabelSet(**arrays, meta=meta)
    n, m = len(ls.goals), len(ls.grids)
    if (
        ls.grids.ndim != 3
        or ls.dist.shape != (n,) + ls.grids.shape[1:]
        or ls.optimal.shape != ls.dist.shape
    ):
        raise D2M2NError(f"{p}: inconsistent label shapes")
    if ls.map_index.shape != (n,) or (n and (ls.map_index.min() < 0 or ls.map_index.max() >= m)):
        raise D2M2NError(f"{p}: map_index out of range")
    return ls


def concat_labels(a: LabelSet, b: LabelSet) -> LabelSet:
    """Both label sets in one (maps of the same size); ``a``'s meta is kept."""
    if a.grids.shape[1:] != b.grids.shape[1:]:
        raise D2M2NError("label sets of different map sizes cannot be joined")
    return LabelSet(
        np.concatenate([a.grids, b.grids]),
        np.concatenate([a.map_index, b.map_index + len(a.grids)]).astype(np.int32),
        np.concatenate([a.goals, b.goals]),
        np.concatenate([a.dist, b.dist]),
        np.concatenate([a.optimal, b.optimal]),
        a.meta,
    )
