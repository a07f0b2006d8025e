"""Small, dependency-free metrics for the critic's evaluation."""

from __future__ import annotations

import numpy as np


def strict_auc(positives: np.ndarray, negatives: np.ndarray) -> float:
    """P(a positive scores strictly above a negative); ties count as errors."""
    if len(positives) == 0 or len(negatives) == 0:
        return float("nan")
    return float((positives[:, None] > negatives[None, :]).mean())


def spearman(x: np.ndarray, y: np.ndarray) -> float:
    """Spearman's rank correlation (average ranks for ties); nan for fewer than 3 points."""
    if len(x) < 3 or np.ptp(x) == 0 or np.ptp(y) == 0:
        return float("nan")
    rx, ry = _ranks(np.asarray(x, float)), _ranks(np.asarray(y, float))
    return float(np.corrcoef(rx, ry)[0, 1])


def _ranks(v: np.ndarray) -> np.ndarray:
    order = np.argsort(v, kind="stable")
    ranks = np.empty(len(v))
    ranks[order] = np.arange(len(v))
    for value in np.unique(v):  # average the ranks of ties
        tied = v == value
        ranks[tied] = ranks[tied].mean()
    return ranks


def motion(clip: np.ndarray) -> float:
    """The trivial baseline: mean absolute pixel change between consecutive frames (T, H, W, 3)."""
    return float(np.abs(np.diff(clip.astype(np.int16), axis=0)).mean()) if len(clip) > 1 else 0.0


def perturb(clip: np.ndarray, rng: np.random.Generator, brightness: float = 0.6, noise: float = 0.2) -> np.ndarray:
    """Darker frames plus uniform pixel noise in [0, noise] (pixel-level stand-in for App. F)."""
    x = clip.astype(np.float32) / 255.0 * brightness  # (T, H, W, 3)
    x = x + rng.uniform(0.0, noise, size=x.shape).astype(np.float32)
    return (np.clip(x, 0.0, 1.0) * 255.0).round().astype(np.uint8)
