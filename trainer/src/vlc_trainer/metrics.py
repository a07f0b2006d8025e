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


def bootstrap_ci(
    groups: list[list[float]], rng: np.random.Generator, resamples: int = 2000, level: float = 0.95
) -> tuple[float, float]:
    """Percentile interval of the mean of group means, resampling within each group.

    Groups are tasks and their values scenes (or episodes): the headline figures are means over
    tasks, and what varies from one evaluation set to the next is which scenes each task got.
    NaNs are dropped; empty groups are left out. (nan, nan) when nothing is left.
    """
    groups = [np.asarray([v for v in g if not np.isnan(v)], float) for g in groups]
    groups = [g for g in groups if len(g)]
    if not groups:
        return float("nan"), float("nan")
    means = np.zeros(resamples)
    for g in groups:
        picks = rng.integers(0, len(g), size=(resamples, len(g)))  # (resamples, n)
        means += g[picks].mean(axis=1)  # (resamples,)
    means /= len(groups)
    tail = (1 - level) / 2 * 100
    low, high = np.percentile(means, [tail, 100 - tail])
    return float(low), float(high)
