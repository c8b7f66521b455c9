"""Stage 2: phase bins and the per-bin robust summaries, the "ribbon" (paper Sec. 3.3, 3.5).

Ribbon token of bin b: z_b = (alpha_a[b], beta_a[b], alpha_s[b], beta_s[b], t_a[b], t_s[b], MAD[b]).
Statistics are computed over *all* demos here (the ribbon as metadata and for display); the leave-one-out
versions used for trust live in :mod:`pacer_curate.trust`.
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from typing import TYPE_CHECKING

import numpy as np

from pacer_curate.stats import bin_rows, episode_runs, residual_spread

if TYPE_CHECKING:
    import pyarrow as pa


def assign_bins(phase: np.ndarray, bins: int) -> np.ndarray:
    """Bin index floor(tau * B), with tau = 1 in the last bin (I_b of Sec. 3.3)."""
    return np.minimum((np.asarray(phase) * bins).astype(np.int64), bins - 1)


def state_speed(state: np.ndarray, episode: np.ndarray) -> np.ndarray:
    """||x_dot|| per frame, by central differences within each demo (per frame; 0 for one-frame demos)."""
    starts, lengths = episode_runs(episode)
    speed = np.zeros(len(state))
    for s, n in zip(starts, lengths, strict=True):  # a loop over demos, not frames
        if n >= 2:
            speed[s : s + n] = np.linalg.norm(np.gradient(state[s : s + n], axis=0), axis=1)
    return speed


def unit_tangents(medians: np.ndarray, cyclic: bool = False) -> np.ndarray:
    """t[b]: normalised central difference of the per-bin medians over the non-empty bins (zeros if none).

    With ``cyclic`` (a periodic phase, whose last bin is followed by the first; not in the paper) the
    differences wrap around, so the first and last bins get central differences too instead of one-sided
    ones across the cycle's seam.
    """
    tangent = np.zeros_like(medians)
    filled = np.flatnonzero(~np.isnan(medians[:, 0]))
    if filled.size < 2:
        return tangent
    if cyclic and filled.size >= 3:
        bins = len(medians)
        around = np.concatenate([filled[-1:], filled, filled[:1]])  # the neighbours across the seam
        position = np.concatenate([filled[-1:] - bins, filled, filled[:1] + bins])
        diff = np.gradient(medians[around], position, axis=0)[1:-1]
    else:
        diff = np.gradient(medians[filled], filled, axis=0)
    norm = np.linalg.norm(diff, axis=1, keepdims=True)
    tangent[filled] = np.divide(diff, norm, out=np.zeros_like(diff), where=norm > 1e-12)
    return tangent


@dataclass
class Ribbon:
    """Per-bin ribbon tokens of one group (task); NaN in bins no frame reaches."""

    count: np.ndarray  # (B,) frames per bin
    n_demos: np.ndarray  # (B,) demos per bin
    alpha_a: np.ndarray  # (B, d_a) coordinate-wise median action
    beta_a: np.ndarray  # (B,) median action norm
    alpha_s: np.ndarray  # (B, d_x) coordinate-wise median state
    beta_s: np.ndarray  # (B,) median state-speed norm
    t_a: np.ndarray  # (B, d_a) unit action tangent
    t_s: np.ndarray  # (B, d_x) unit state tangent
    mad: np.ndarray  # (B,) 1.4826 * MAD of residual norms ||a - alpha_a[b]||

    @property
    def bins(self) -> int:
        return len(self.count)

    def to_table(self, group: int) -> pa.Table:
        """One row per bin; vector tokens as lists (the layout of ``meta/pacer/ribbon.parquet``); NaN is
        stored as null, as pandas' ``to_parquet`` stored it when the file was written through pandas."""
        import pyarrow as pa

        b = np.arange(self.bins)
        values = {
            "group": np.full(self.bins, group, dtype=np.int64),
            "bin": b,
            "phase_lo": b / self.bins,
            "phase_hi": (b + 1) / self.bins,
            **{f.name: getattr(self, f.name) for f in fields(self)},  # count .. mad, in declared order
        }
        columns = {}
        for name, v in values.items():
            if v.ndim == 1:
                columns[name] = pa.array(v, from_pandas=True)
            else:  # (bins, d) as list<double> rows
                offsets = pa.array(np.arange(self.bins + 1) * v.shape[1], pa.int32())
                columns[name] = pa.ListArray.from_arrays(offsets, pa.array(v.reshape(-1), from_pandas=True))
        return pa.table(columns)


def compute_ribbon(
    state: np.ndarray,
    action: np.ndarray,
    speed: np.ndarray,
    bin_index: np.ndarray,
    episode: np.ndarray,
    bins: int,
    cyclic: bool = False,
) -> Ribbon:
    """ROBUSTBINSTATS of Algorithm 1: medians, magnitudes, tangents and MAD per phase bin (``cyclic``: the
    phase is periodic, and the tangents wrap around, :func:`unit_tangents`)."""
    d_a, d_x = action.shape[1], state.shape[1]
    alpha_a = np.full((bins, d_a), np.nan)
    alpha_s = np.full((bins, d_x), np.nan)
    beta_a, beta_s, mad = (np.full(bins, np.nan) for _ in range(3))
    count = np.bincount(bin_index, minlength=bins)
    n_demos = np.zeros(bins, dtype=np.int64)
    for b, rows in bin_rows(bin_index, bins):  # a loop over bins; each bin's statistics are vectorised
        a = action[rows]
        alpha_a[b] = np.median(a, axis=0)
        alpha_s[b] = np.median(state[rows], axis=0)
        beta_a[b] = np.median(np.linalg.norm(a, axis=1))
        beta_s[b] = np.median(speed[rows])
        _, mad[b] = residual_spread(np.linalg.norm(a - alpha_a[b], axis=1))
        n_demos[b] = np.unique(episode[rows]).size
    return Ribbon(
        count=count,
        n_demos=n_demos,
        alpha_a=alpha_a,
        beta_a=beta_a,
        alpha_s=alpha_s,
        beta_s=beta_s,
        t_a=unit_tangents(alpha_a, cyclic),
        t_s=unit_tangents(alpha_s, cyclic),
        mad=mad,
    )
