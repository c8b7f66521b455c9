"""Torch-free statistics shared by the stages: episode runs, the loop over phase bins, robust spreads.

Reading, the ribbon and trust import only this (and numpy), never torch.
"""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np

MAD_SCALE = 1.4826
"""Gaussian consistency factor of the median absolute deviation (Sec. 3.4)."""


def episode_runs(episode: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Start offsets and lengths of the contiguous episode runs of a sorted episode array."""
    starts = np.flatnonzero(np.r_[True, episode[1:] != episode[:-1]])
    lengths = np.diff(np.r_[starts, episode.size])
    return starts, lengths


def bin_rows(bin_index: np.ndarray, bins: int) -> Iterator[tuple[int, np.ndarray]]:
    """(b, frame indices of I_b) for every non-empty bin: the one loop over bins that all statistics share."""
    count = np.bincount(bin_index, minlength=bins)
    order = np.argsort(bin_index, kind="stable")
    bounds = np.r_[0, np.cumsum(count)]
    for b in np.flatnonzero(count):
        yield int(b), order[bounds[b] : bounds[b + 1]]


def residual_spread(residual: np.ndarray) -> tuple[float, float]:
    """(median r, MAD_SCALE * median |r - median r|) of a bin's residual norms (Sec. 3.4)."""
    med = np.median(residual)
    return float(med), float(MAD_SCALE * np.median(np.abs(residual - med)))
