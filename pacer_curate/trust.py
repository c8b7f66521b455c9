"""Stage 3: trust weights from leave-one-out residuals (paper Sec. 3.4, Algorithm 1 LOOWEIGHT).

For a frame of demo i in bin b, every statistic is computed from I_b^(-i), the frames of *other* demos in
the same bin, so that no demonstration validates itself:

    alpha_a^(-i)[b] = median{a_ju : (j,u) in I_b^(-i)}
    r_it            = ||a_it - alpha_a^(-i)[b]||
    MAD^(-i)[b]     = 1.4826 median_{(j,u) in I_b^(-i)} | r_ju^(-i) - median r^(-i) |
    r_ju^(-i)       = ||a_ju - alpha_a^(-i)[b]||
    z               = r_it / (MAD^(-i)[b] + eps)
    w               = max(1[z <= c] (1 - (z/c)^2)^2, w_min)

The statistics are exact (the same floating-point values as masking demo i out and sorting the rest; the
median of an even count m is 0.5 (v_[(m-1)//2] + v_[m//2])), but no copy of the bin is made per demo:

* **LOO medians by rank skipping** (:func:`loo_medians`). Each coordinate of a bin is sorted once. If demo i
  owns the sorted positions p_0 < p_1 < ... , the k-th smallest value *not* owned by i sits at position
  k + j with j = #{t : p_t - t <= k} (p_t - t is the number of other demos' values below p_t, and it is
  non-decreasing in t), one ``searchsorted`` per demo. Cost O(n_b d log n_b) per bin instead of
  O(D_b n_b d log n_b).
* **LOO residual spreads by bounded selection** (:func:`loo_residual_spread`, not in the paper). The
  residuals r_ju^(-i) depend on the demo's own anchor, so they are D_b x n_b numbers per bin. Against one
  reference point p of the bin (its coordinate-wise median), rho_j = ||a_j - p|| is computed once, and the
  triangle inequality gives |r_ju^(-i) - rho_j| <= delta_i = ||alpha^(-i) - p||, which is small because
  removing one demo barely moves a median. The median and MAD of the others' residuals are then order
  statistics whose position is known to within +-delta_i: every frame whose bound lies wholly below (above)
  the window is only *counted*, and the exact residual ``np.linalg.norm(a_j - alpha^(-i))`` is computed
  only for the few frames inside the window, so no D_b x n_b x d array is formed and the selected values
  are bit-identical to the full computation. A slack of 1e-9 of the bin's scale absorbs every rounding of
  the bounds; a wider window only costs time, never exactness.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from pacer_curate.config import ZScore
from pacer_curate.stats import MAD_SCALE, bin_rows, residual_spread

_CHUNK_ELEMENTS = 4_000_000
"""Bound on the (candidate pairs x dims) block whose exact residual norms are formed at once."""
_SLACK = 1e-9
"""Relative slack of the residual bounds (times the bin's scale); covers the rounding of every bound."""

Exact = Callable[[np.ndarray, np.ndarray], np.ndarray]
"""exact(frames, owners) -> the exact value of frame ``frames[k]`` as seen by owner ``owners[k]``."""


# ------------------------------------------------------------------------------------ the rank-skip kernel


class _Ranks:
    """Where each owner's items sit in the sorted order of each of ``d`` columns of one bin.

    ``sorted_owner`` (d, n) is the owner of the value at each sorted position of each column; ``starts``
    (D + 1,) the offsets of each owner's items when grouped by owner (owner counts, cumulated).
    """

    def __init__(self, sorted_owner: np.ndarray, starts: np.ndarray) -> None:
        d, n = sorted_owner.shape
        n_owners = starts.size - 1
        small = sorted_owner.astype(np.int16) if n_owners < 2**15 else sorted_owner  # radix sort
        grouped = np.argsort(small, axis=1, kind="stable")  # positions, grouped by owner, ascending
        owner_g = np.repeat(np.arange(n_owners), np.diff(starts))
        self.n, self.n_owners, self.starts = n, n_owners, starts
        self.column = np.arange(d, dtype=np.int64)[:, None]
        self.col_offset = self.column * (n_owners * (n + 1))
        base = owner_g * (n + 1) + self.col_offset  # keys of different (column, owner) never overlap
        self.position_key = (grouped + base).ravel()  # sorted: p_t of each (column, owner) block
        self.skip_key = (grouped - (np.arange(n) - starts[owner_g]) + base).ravel()  # p_t - t, sorted

    def _first(self, ids: np.ndarray) -> np.ndarray:
        """Flat index of the first key of each (column, owner) block."""
        return self.column * self.n + self.starts[ids]

    def kth_other(self, k: np.ndarray, ids: np.ndarray) -> np.ndarray:
        """(d, len(ids)) sorted position of the k-th smallest (0-based) value not owned by ``ids``."""
        base = ids * (self.n + 1) + self.col_offset
        return k + np.searchsorted(self.skip_key, k + base, side="right") - self._first(ids)

    def owned_below(self, position: np.ndarray, ids: np.ndarray) -> np.ndarray:
        """(d, len(ids)) number of items of ``ids`` at sorted positions < ``position``."""
        base = ids * (self.n + 1) + self.col_offset
        return np.searchsorted(self.position_key, position + base, side="left") - self._first(ids)


def _owner_layout(owner: np.ndarray, n_owners: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(count of items per owner, grouped offsets (D+1,), items of others per owner)."""
    count = np.bincount(owner, minlength=n_owners)
    return count, np.r_[0, np.cumsum(count)], owner.size - count


def _loo_bin_medians(values: np.ndarray, owner: np.ndarray, n_owners: int) -> tuple[np.ndarray, np.ndarray]:
    """(D, d) LOO coordinate-wise medians of one bin (NaN for owners without others) and the others' counts.

    The median of the others' m values is 0.5 (v_lo + v_hi) at ranks lo = (m-1)//2, hi = m//2 (Sec. 3.4).
    """
    n, d = values.shape
    _, starts, others = _owner_layout(owner, n_owners)
    columns = np.ascontiguousarray(values.T)
    order = np.argsort(columns, axis=1)
    ranks = _Ranks(owner[order], starts)
    ids = np.flatnonzero(others > 0)
    median = np.full((n_owners, d), np.nan)
    if ids.size:
        m = others[ids]
        ordered = np.take_along_axis(columns, order, axis=1)
        lo = np.take_along_axis(ordered, ranks.kth_other((m - 1) // 2, ids), axis=1)
        hi = np.take_along_axis(ordered, ranks.kth_other(m // 2, ids), axis=1)
        median[ids] = (0.5 * (lo + hi)).T
    return median, others


# ----------------------------------------------------------------------------- the bounded-selection kernel


def _sort_within(value: np.ndarray, slot: np.ndarray, n_slots: int) -> tuple[np.ndarray, np.ndarray]:
    """(value, slot) ordered by slot, then by value: a value sort, then a stable radix sort of the slots."""
    if n_slots >= 2**15:
        arrange = np.lexsort((value, slot))
        return value[arrange], slot[arrange]
    by_value = np.argsort(value)
    slot = slot[by_value]
    by_slot = np.argsort(slot.astype(np.int16), kind="stable")
    return value[by_value][by_slot], slot[by_slot]


def _select_pair(
    ranges: list[tuple[np.ndarray, np.ndarray]],
    ids: np.ndarray,
    skip: np.ndarray,
    order: np.ndarray,
    owner: np.ndarray,
    exact: Exact,
    dims: int,
) -> np.ndarray:
    """0.5 (v_lo + v_hi) of each owner's candidates, given the counts of values known to lie below.

    ``ranges`` are per-owner [start, stop) spans of sorted positions (``order`` maps them to frames) whose
    frames are the candidates; the owner's own frames are dropped. ``skip`` (2, len(ids)) are the ranks
    lo - |below| and hi - |below| of the wanted values among each owner's candidates.
    """
    out = np.empty(ids.size)
    span = np.cumsum(sum(stop - start for start, stop in ranges))
    budget = max(1, _CHUNK_ELEMENTS // max(dims, 1))
    bounds = [0]
    while bounds[-1] < ids.size:  # chunks of owners whose candidates x dims stay within the budget
        done = int(span[bounds[-1] - 1]) if bounds[-1] else 0
        bounds.append(max(int(np.searchsorted(span, done + budget, side="right")), bounds[-1] + 1))
    for c0, c1 in zip(bounds[:-1], bounds[1:], strict=False):
        parts_f, parts_o = [], []
        for start, stop in ranges:
            length = stop[c0:c1] - start[c0:c1]
            slot = np.repeat(np.arange(c0, c1), length)  # owner slot (index into ids) of each candidate
            offset = np.repeat(np.cumsum(length) - length, length)
            position = np.repeat(start[c0:c1], length) + np.arange(slot.size) - offset
            parts_f.append(order[position])
            parts_o.append(slot)
        frame, slot = np.concatenate(parts_f), np.concatenate(parts_o)
        keep = owner[frame] != ids[slot]
        frame, slot = frame[keep], slot[keep]
        value = exact(frame, ids[slot])
        value, slot = _sort_within(value, slot, c1)
        first = np.searchsorted(slot, np.arange(c0, c1), side="left")
        last = np.searchsorted(slot, np.arange(c0, c1), side="right")
        lo, hi = first + skip[0, c0:c1], first + skip[1, c0:c1]
        if np.any(skip[:, c0:c1] < 0) or np.any(hi >= last):
            raise RuntimeError("LOO selection window missed its order statistic (please report this bug)")
        out[c0:c1] = 0.5 * (value[lo] + value[hi])
    return out


def _kth_nearest_other(
    ordered: np.ndarray, ranks: _Ranks, ids: np.ndarray, centre: np.ndarray, k: np.ndarray, m: np.ndarray
) -> np.ndarray:
    """k-th smallest (0-based) |v - centre_i| over the m_i values v of a sorted array not owned by ids[i].

    The k+1 nearest of the others form a window [l, l+k] of the others' sorted values (reached through
    the rank skip); l is found by binary search, all owners at once.
    """
    lo, hi = np.zeros_like(k), m - k - 1

    def other(position: np.ndarray) -> np.ndarray:
        return ordered[ranks.kth_other(position, ids)[0]]

    while np.any(lo < hi):
        active = lo < hi
        mid = (lo + hi) // 2
        right = centre - other(mid) > other(np.where(active, mid + k + 1, m - 1)) - centre
        lo, hi = np.where(active & right, mid + 1, lo), np.where(active & ~right, mid, hi)
    return np.maximum(centre - other(lo), other(lo + k) - centre)


def _bin_spread(
    rho: np.ndarray,
    owner: np.ndarray,
    n_owners: int,
    delta: np.ndarray,
    exact: Exact,
    dims: int,
    active: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Exact LOO median and MAD_SCALE * MAD of x^(i)_j over the frames j of the other owners of one bin.

    ``exact(frames, owners)`` gives x^(i)_j; ``rho`` (n,) are reference values with |x^(i)_j - rho_j| <=
    ``delta`` [i] (D,) (up to rounding, covered by the slack). Owners without others, or not ``active``,
    get NaN.
    """
    _, starts, others = _owner_layout(owner, n_owners)
    med, mad = np.full(n_owners, np.nan), np.full(n_owners, np.nan)
    ids = np.flatnonzero((others > 0) if active is None else (others > 0) & active)
    if ids.size == 0:
        return med, mad
    m, delta = others[ids], delta[ids]
    lo_rank, hi_rank = (m - 1) // 2, m // 2
    order = np.argsort(rho)
    ordered = rho[order]
    ranks = _Ranks(owner[order][None, :], starts)
    scale = float(np.abs(ordered).max() + delta.max())
    width = 2.0 * (delta + _SLACK * scale)  # a reference value this far off can't reach across the window

    def count_between(start: np.ndarray, stop: np.ndarray) -> np.ndarray:
        """Frames of the others at sorted positions [start, stop)."""
        own = ranks.owned_below(stop, ids)[0] - ranks.owned_below(start, ids)[0]
        return stop - start - own

    # median: every x below the window is below the lo-th order statistic, every x above it above the hi-th
    p_lo = ordered[ranks.kth_other(lo_rank, ids)[0]]
    p_hi = ordered[ranks.kth_other(hi_rank, ids)[0]]
    w0 = np.searchsorted(ordered, p_lo - width, side="left")
    w1 = np.searchsorted(ordered, p_hi + width, side="right")
    below = count_between(np.zeros_like(w0), w0)
    med[ids] = _select_pair(
        [(w0, w1)], ids, np.stack([lo_rank - below, hi_rank - below]), order, owner, exact, dims
    )

    # MAD: |x - med| is within delta of g = |rho - med|, so its lo-th / hi-th order statistics over the
    # others are within delta of G_lo / G_hi, the same order statistics of g (found exactly, per owner)
    centre = med[ids]
    inner = _kth_nearest_other(ordered, ranks, ids, centre, lo_rank, m) - width  # g below: |x - med| < lo-th
    outer = _kth_nearest_other(ordered, ranks, ids, centre, hi_rank, m) + width  # g above: > the hi-th
    split = np.searchsorted(ordered, centre, side="left")
    has_inner = inner > _SLACK * scale
    a0 = np.where(has_inner, np.searchsorted(ordered, centre - inner, side="right"), split)
    a1 = np.where(has_inner, np.searchsorted(ordered, centre + inner, side="left"), split)
    a1 = np.maximum(a0, a1)
    c0 = np.minimum(np.searchsorted(ordered, centre - outer, side="left"), a0)
    c1 = np.maximum(np.searchsorted(ordered, centre + outer, side="right"), a1)
    below = count_between(a0, a1)

    def deviation(frames: np.ndarray, owners: np.ndarray) -> np.ndarray:
        return np.abs(exact(frames, owners) - med[owners])

    mad[ids] = MAD_SCALE * _select_pair(
        [(c0, a0), (a1, c1)], ids, np.stack([lo_rank - below, hi_rank - below]), order, owner, deviation, dims
    )
    return med, mad


# ---------------------------------------------------------------------------------------- per-bin blocks


def loo_bin_stats(action: np.ndarray, owner: np.ndarray, n_owners: int) -> tuple[np.ndarray, ...]:
    """Exact LOO statistics of one bin for each demo present in it.

    Args:
        action: (n, d) actions of the bin's frames.
        owner: (n,) demo of each frame, as 0..n_owners-1 (every owner present).

    Returns:
        anchor (n_owners, d) alpha_a^(-i); med_r (n_owners,) median LOO residual of the others;
        mad (n_owners,) MAD^(-i); support (n_owners,) number of other demos. Rows without other demos are NaN.
    """
    anchor, _ = _loo_bin_medians(action, owner, n_owners)
    med_r, mad = _bin_residual_spread(action, anchor, owner, n_owners)
    return anchor, med_r, mad, np.full(n_owners, n_owners - 1, dtype=np.int64)


def _bin_residual_spread(
    values: np.ndarray, anchor: np.ndarray, owner: np.ndarray, n_owners: int
) -> tuple[np.ndarray, np.ndarray]:
    """Median and MAD_SCALE * MAD of r^(-i)_j = ||v_j - anchor_i|| over the other owners' frames j."""
    supported = ~np.isnan(anchor).any(axis=1)
    if not supported.any():
        return np.full(n_owners, np.nan), np.full(n_owners, np.nan)
    reference = np.median(anchor[supported], axis=0)  # any point works; this one keeps delta small
    rho = _row_norm(values - reference)
    delta = np.where(supported, _row_norm(np.nan_to_num(anchor) - reference), 0.0)

    def residual(frames: np.ndarray, owners: np.ndarray) -> np.ndarray:
        diff = np.take(values, frames, axis=0)
        np.subtract(diff, np.take(anchor, owners, axis=0), out=diff)
        return _row_norm(diff)  # r_ju^(-i) = ||a_ju - alpha^(-i)||, the arithmetic of np.linalg.norm

    return _bin_spread(rho, owner, n_owners, delta, residual, values.shape[1], supported)


def _row_norm(diff: np.ndarray) -> np.ndarray:
    """``np.linalg.norm(diff, axis=1)`` with its exact arithmetic (sqrt of add.reduce of squares), reusing
    ``diff`` as scratch; einsum or a matrix product would round differently."""
    np.multiply(diff, diff, out=diff)
    return np.sqrt(np.add.reduce(diff, axis=1))


def _owners(episode: np.ndarray, rows: np.ndarray) -> tuple[np.ndarray, int]:
    demos, owner = np.unique(episode[rows], return_inverse=True)
    return owner.reshape(-1), demos.size


# -------------------------------------------------------------------------------------------- public API


def loo_medians(
    values: np.ndarray, bin_index: np.ndarray, episode: np.ndarray, bins: int
) -> tuple[np.ndarray, np.ndarray]:
    """Per-frame LOO coordinate-wise medians: alpha^(-i)[b] = median{v_ju : (j,u) in I_b^(-i)} (Sec. 3.4).

    Args:
        values: (N, d) per-frame vectors (actions for the trust anchor; any feature, e.g. states).
        bin_index: (N,) phase bin of each frame, in 0..bins-1; episode: (N,) demo id of each frame.

    Returns:
        ``(median, support)``: (N, d) the median over the frames of the *other* demos of the frame's bin
        (NaN where no other demo reaches the bin) and (N,) the number of those other demos (0 there).
        Exact: the same values as ``np.median`` of the others' rows, for any frame order.
    """
    values = np.asarray(values, dtype=np.float64)
    values = values[:, None] if values.ndim == 1 else values
    median = np.full(values.shape, np.nan)
    support = np.zeros(len(values), dtype=np.int64)
    for _, rows in bin_rows(bin_index, bins):
        owner, n_owners = _owners(episode, rows)
        per_owner, _ = _loo_bin_medians(values[rows], owner, n_owners)
        median[rows] = per_owner[owner]
        support[rows] = n_owners - 1
    return median, support


def loo_residual_spread(
    values: np.ndarray, anchor: np.ndarray, bin_index: np.ndarray, episode: np.ndarray, bins: int
) -> tuple[np.ndarray, np.ndarray]:
    """Per-frame (median r^(-i), MAD^(-i)) of the other demos' residuals to the frame's own anchor (Sec. 3.4).

    r^(-i)_ju = ||v_ju - anchor_i|| for (j,u) in I_b^(-i) and MAD^(-i) = 1.4826 median |r^(-i) -
    median r^(-i)|. ``anchor`` (N, d) must be constant over each (bin, demo), e.g. from :func:`loo_medians`
    (NaN rows: no support). Exact, with the arithmetic of ``np.linalg.norm(v - anchor, axis=1)``; frames
    without other demos in their bin get NaN.
    """
    values = np.asarray(values, dtype=np.float64)
    values = values[:, None] if values.ndim == 1 else values
    anchor = np.asarray(anchor, dtype=np.float64).reshape(values.shape)
    median, mad = np.full(len(values), np.nan), np.full(len(values), np.nan)
    for _, rows in bin_rows(bin_index, bins):
        owner, n_owners = _owners(episode, rows)
        per_owner = np.empty((n_owners, values.shape[1]))
        per_owner[owner] = anchor[rows]
        if not np.array_equal(per_owner[owner], anchor[rows], equal_nan=True):
            raise ValueError("anchor must be the same for every frame of a (bin, demo); see loo_medians")
        med_o, mad_o = _bin_residual_spread(values[rows], per_owner, owner, n_owners)
        median[rows], mad[rows] = med_o[owner], mad_o[owner]
    return median, mad


def loo_spread(
    residual: np.ndarray, bin_index: np.ndarray, episode: np.ndarray, bins: int
) -> tuple[np.ndarray, np.ndarray]:
    """Per-frame LOO (median, 1.4826 MAD) of a per-frame scalar that does not depend on the judged demo.

    For a frame of demo i in bin b: median{r_ju : (j,u) in I_b^(-i)} and 1.4826 median |r_ju - that median|
    (the spread of Sec. 3.4 for a residual computed once per frame, e.g. against a state-conditioned
    anchor). Exact; frames without other demos in their bin get NaN.
    """
    residual = np.asarray(residual, dtype=np.float64).reshape(-1)
    median, mad = np.full(residual.size, np.nan), np.full(residual.size, np.nan)
    for _, rows in bin_rows(bin_index, bins):
        owner, n_owners = _owners(episode, rows)
        r = residual[rows]

        def value(frames: np.ndarray, owners: np.ndarray, r: np.ndarray = r) -> np.ndarray:
            return r[frames]  # the same for every judged demo

        med_o, mad_o = _bin_spread(r, owner, n_owners, np.zeros(n_owners), value, 1)
        median[rows], mad[rows] = med_o[owner], mad_o[owner]
    return median, mad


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


StatsFn = Callable[[np.ndarray, np.ndarray, np.ndarray, int], LooStats]
"""An LOO statistics kernel ``(values, bin_index, episode, bins) -> LooStats``: :func:`loo_statistics`, or the
Ray engine's distributed one with the same result."""


def loo_statistics(action: np.ndarray, bin_index: np.ndarray, episode: np.ndarray, bins: int) -> LooStats:
    """LOO statistics for every frame: :func:`loo_medians` and :func:`loo_residual_spread` in one bin loop."""
    stats = LooStats.empty(*action.shape)
    for _, rows in bin_rows(bin_index, bins):
        owner, n_owners = _owners(episode, rows)
        anchor, med_r, mad, support = loo_bin_stats(action[rows], owner, n_owners)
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
