"""The metrics of docs/world.md as small pure functions.

- ASA: share of decisions whose action is in the true-map optimal set.
- SPL: ``mean_i S_i · L_i / max(P_i, L_i)`` with ``S_i`` success within ``3 × L_i`` steps.
- success rate; for the memory module, cell accuracy and obstacle IoU.
"""

from __future__ import annotations

import numpy as np


def asa(correct: np.ndarray) -> float:
    """Action selection accuracy: mean of per-decision ``correct`` flags (nan when empty)."""
    correct = np.asarray(correct, dtype=bool)
    return float(correct.mean()) if correct.size else float("nan")


def spl_terms(success: np.ndarray, shortest: np.ndarray, taken: np.ndarray) -> np.ndarray:
    """Per-path SPL terms ``S · L / max(P, L)``."""
    success = np.asarray(success, dtype=bool)
    shortest = np.asarray(shortest, dtype=float)
    taken = np.asarray(taken, dtype=float)
    denom = np.maximum(np.maximum(taken, shortest), 1e-12)
    return np.where(success, shortest / denom, 0.0)


def spl(success: np.ndarray, shortest: np.ndarray, taken: np.ndarray) -> float:
    """Success weighted by (inverse) path length, averaged over paths."""
    t = spl_terms(success, shortest, taken)
    return float(t.mean()) if t.size else float("nan")


def success_rate(success: np.ndarray) -> float:
    """Share of successful paths."""
    success = np.asarray(success, dtype=bool)
    return float(success.mean()) if success.size else float("nan")


def cell_accuracy(pred: np.ndarray, target: np.ndarray) -> float:
    """Share of cells where the binary ``pred`` equals ``target``."""
    return float((np.asarray(pred, bool) == np.asarray(target, bool)).mean())


def obstacle_iou(pred: np.ndarray, target: np.ndarray) -> float:
    """Intersection over union of the occupied cells (1.0 when both are empty)."""
    p, t = np.asarray(pred, bool), np.asarray(target, bool)
    union = (p | t).sum()
    return float((p & t).sum() / union) if union else 1.0
