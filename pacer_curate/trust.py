"""Stage 3: trust weights from leave-one-out residuals (paper Sec. 3.4, Algorithm 1 LOOWEIGHT).

For a frame of demo i in bin b, every statistic is computed from I_b^(-i), the frames of *other* demos in
the same bin, so that no demonstration validates itself:

    alpha_a^(-i)[b] = median{a_ju : (j,u) in I_b^(-i)}
    r_it            = ||a_it - alpha_a^(-i)[b]||
    MAD^(-i)[b]     = 1.4826 median_{(j,u) in I_b^(-i)} | r_ju^(-i) - median r^(-i) |
    r_ju^(-i)       = ||a_ju - alpha_a^(-i)[b]||
    z               = r_it / (MAD^(-i)[b] + eps)
    w               = max(1[z <= c] (1 - (z/c)^2)^2, w_min)

The exact LOO medians of all demos of a bin are computed at once: the bin's values are broadcast to one row
per demo, the demo's own frames masked with NaN, and each row sorted (NaN sorts last), so the median of the
remaining m values sits at ranks (m-1)//2 and m//2. Cost per bin: O(D_b n_b log n_b).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pacer_curate.config import ZScore
from pacer_curate.stats import MAD_SCALE, bin_rows, residual_spread

_CHUNK_ELEMENTS = 4_000_000  # bound on the (demos x frames x dims) block sorted at once


def _masked_row_median(values: np.ndarray, keep_count: np.ndarray) -> np.ndarray:
    """Median along axis 1 of rows whose excluded entries are NaN; ``keep_count`` non-NaN per row (> 0)."""
    ordered = np.sort(values, axis=1)
    rows = np.arange(values.shape[0])
    lo, hi = (keep_count - 1) // 2, keep_count // 2
    return 0.5 * (ordered[rows, lo] + ordered[rows, hi])


def loo_bin_stats(action: np.ndarray, owner: np.ndarray, n_owners: int) -> tuple[np.ndarray, ...]:
    """Exact LOO statistics of one bin for each demo present in it.

    Args:
        action: (n, d) actions of the bin's frames.
        owner: (n,) demo of each frame, as 0..n_owners-1.

    Returns:
        anchor (n_owners, d) alpha_a^(-i); med_r (n_owners,) median LOO residual of the others;
        mad (n_owners,) MAD^(-i); support (n_owners,) number of other demos. Rows without other demos are NaN.
    """
    n, d = action.shape
    others = n - np.bincount(owner, minlength=n_owners)
    support = np.full(n_owners, n_owners - 1)  # every owner is present in the bin
    anchor = np.full((n_owners, d), np.nan)
    med_r = np.full(n_owners, np.nan)
    mad = np.full(n_owners, np.nan)
    step = max(1, _CHUNK_ELEMENTS // max(n * d, 1))
    for c0 in range(0, n_owners, step):
        ids = np.arange(c0, min(c0 + step, n_owners))
        ids = ids[others[ids] > 0]
        if ids.size == 0:
            continue
        own = owner[None, :] == ids[:, None]  # (k, n): frames to exclude per row
        block = np.where(own[:, :, None], np.nan, action[None, :, :])  # (k, n, d)
        anchor[ids] = _masked_row_median(block, others[ids])
        resid = np.linalg.norm(action[None, :, :] - anchor[ids][:, None, :], axis=2)
        resid[own] = np.nan
        med_r[ids] = _masked_row_median(resid, others[ids])
        mad[ids] = MAD_SCALE * _masked_row_median(np.abs(resid - med_r[ids][:, None]), others[ids])
    return anchor, med_r, mad, support.astype(np.int64)


@dataclass
class LooStats:
    """Per-frame leave-one-out statistics (rows without support are NaN, support 0)."""

    anchor: np.ndarray  # (N, d_a) alpha_a^(-i)[b] of the frame's demo and bin
    median_residual: np.ndarray  # (N,) median r^(-i) of the other demos' frames
    mad: np.ndarray  # (N,) MAD^(-i)[b]
    support: np.ndarray  # (N,) number of other demos in the bin

    @classmethod
    def empty(cls, n: int, d: int) -> LooStats:
        return cls(
            np.full((n, d), np.nan), np.full(n, np.nan), np.full(n, np.nan), np.zeros(n, dtype=np.int64)
        )


def loo_statistics(action: np.ndarray, bin_index: np.ndarray, episode: np.ndarray, bins: int) -> LooStats:
    """LOO statistics for every frame; one vectorised block per bin (no loop over frames)."""
    stats = LooStats.empty(*action.shape)
    for _, rows in bin_rows(bin_index, bins):
        demos, owner = np.unique(episode[rows], return_inverse=True)
        anchor, med_r, mad, support = loo_bin_stats(action[rows], owner, demos.size)
        stats.anchor[rows] = anchor[owner]
        stats.median_residual[rows] = med_r[owner]
        stats.mad[rows] = mad[owner]
        stats.support[rows] = support[owner]
    return stats


def pooled_statistics(action: np.ndarray, bin_index: np.ndarray, bins: int) -> LooStats:
    """The ablation without leave-one-out: per-bin statistics over all frames, own demo included."""
    stats = LooStats.empty(*action.shape)
    for _, rows in bin_rows(bin_index, bins):
        anchor = np.median(action[rows], axis=0)
        stats.anchor[rows] = anchor
        stats.median_residual[rows], stats.mad[rows] = residual_spread(
            np.linalg.norm(action[rows] - anchor, axis=1)
        )
        stats.support[rows] = rows.size  # every frame of the bin votes (>= 1)
    return stats


def robust_z(
    residual: np.ndarray, median_residual: np.ndarray, mad: np.ndarray, eps: float, variant: ZScore
) -> np.ndarray:
    """Robust z-score: ``paper`` r / (MAD + eps) (Sec. 3.4); ``centred`` max(r - median r, 0) / (MAD + eps).

    The paper's form divides a residual *norm* by the spread of norms, so inliers get z ~ sqrt(d_a) * const
    and most frames of a high-dimensional dataset fall past c; the centred form keeps inliers near 0.
    """
    numerator = residual if variant == "paper" else np.maximum(residual - median_residual, 0.0)
    return numerator / (mad + eps)


def tukey_weight(z: np.ndarray, c: float, w_min: float) -> np.ndarray:
    """Tukey biweight (1 - (z/c)^2)^2 for z <= c, else 0, floored at w_min (Sec. 3.4)."""
    w = np.where(z <= c, (1.0 - (z / c) ** 2) ** 2, 0.0)
    return np.maximum(w, w_min)


def widen_support(action: np.ndarray, bin_index: np.ndarray, episode: np.ndarray, stats: LooStats) -> None:
    """``no_support='widen'``: for bins no other demo reaches, pool the nearest bins that others do reach."""
    alone = stats.support == 0
    for b, demo in {(int(b), int(e)) for b, e in zip(bin_index[alone], episode[alone], strict=True)}:
        others = episode != demo  # never empty: a group has >= 2 demos
        distance = np.abs(bin_index[others] - b)
        pool = np.flatnonzero(others)[distance == distance.min()]
        rows = np.flatnonzero((bin_index == b) & (episode == demo))
        anchor = np.median(action[pool], axis=0)
        r_pool = np.linalg.norm(action[pool] - anchor, axis=1)
        stats.anchor[rows] = anchor
        stats.median_residual[rows], stats.mad[rows] = residual_spread(r_pool)
        stats.support[rows] = np.unique(episode[pool]).size
