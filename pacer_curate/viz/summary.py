"""Diagnostics shared by the Rerun recording and the static report (paper, Sec. 5: the intermediate
quantities -- per-phase medians, scales, weights -- show where demonstrations agree or conflict)."""

from __future__ import annotations

import re

import numpy as np
import pandas as pd

from pacer_curate.viz.data import CuratedDataset

DEFAULT_THRESHOLD = 0.5
"""Frames with trust w below this are "down-weighted" (drawn red, as in the paper's Fig. 1)."""


def runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """Half-open ``[start, stop)`` index ranges of the consecutive True runs of a 1-D boolean mask."""
    padded = np.concatenate([[False], np.asarray(mask, bool), [False]])
    edges = np.flatnonzero(np.diff(padded.astype(np.int8)))
    return list(zip(edges[0::2].tolist(), edges[1::2].tolist(), strict=True))


def downweighted_segments(ds: CuratedDataset, threshold: float = DEFAULT_THRESHOLD) -> pd.DataFrame:
    """Consecutive frames of one episode with w < threshold, worst first.

    Severity is the summed trust deficit ``sum(1 - w)`` over the segment, so a long, strongly
    down-weighted segment ranks above a single borderline frame.
    """
    rows = []
    for ep in ds.episodes:
        idx = np.flatnonzero(ds.episode == ep)
        w = ds.weight[idx]
        for start, stop in runs(w < threshold):
            seg = idx[start:stop]
            rows.append(
                {
                    "episode": int(ep),
                    "start_frame": int(ds.frame_index[seg[0]]),
                    "end_frame": int(ds.frame_index[seg[-1]]),
                    "frames": int(stop - start),
                    "phase_lo": float(ds.phase[seg].min()),
                    "phase_hi": float(ds.phase[seg].max()),
                    "mean_weight": float(ds.weight[seg].mean()),
                    "min_weight": float(ds.weight[seg].min()),
                    "severity": float((1.0 - ds.weight[seg]).sum()),
                }
            )
    columns = ["episode", "start_frame", "end_frame", "frames", "phase_lo", "phase_hi", "mean_weight"]
    frame = pd.DataFrame(rows, columns=[*columns, "min_weight", "severity"])
    return frame.sort_values(["severity", "episode"], ascending=[False, True], ignore_index=True)


def episode_summary(ds: CuratedDataset, threshold: float = DEFAULT_THRESHOLD) -> pd.DataFrame:
    """One row per episode: frames, mean trust, fraction of frames with w < threshold, segment count."""
    frame = pd.DataFrame({"episode": ds.episode, "w": ds.weight, "low": ds.weight < threshold})
    if ds.corrupted is not None:
        frame["corrupted"] = ds.corrupted
    grouped = frame.groupby("episode", sort=True)
    out = pd.DataFrame(
        {
            "frames": grouped.size(),
            "mean_weight": grouped["w"].mean(),
            "fraction_downweighted": grouped["low"].mean(),
        }
    )
    segments = downweighted_segments(ds, threshold).groupby("episode").size()
    out["segments"] = segments.reindex(out.index, fill_value=0).astype(int)
    if ds.corrupted is not None:
        out["fraction_corrupted"] = grouped["corrupted"].mean()
    return out.reset_index()


def weight_heatmap(ds: CuratedDataset, bins: int = 50) -> tuple[np.ndarray, np.ndarray]:
    """Mean trust per (episode, phase bin): ``(episodes (E,), matrix (E, bins))``, NaN in empty cells."""
    episodes = ds.episodes
    row = np.searchsorted(episodes, ds.episode)
    col = np.clip((ds.phase * bins).astype(np.int64), 0, bins - 1)
    total = np.zeros((len(episodes), bins))
    count = np.zeros((len(episodes), bins))
    np.add.at(total, (row, col), ds.weight)
    np.add.at(count, (row, col), 1.0)
    with np.errstate(invalid="ignore", divide="ignore"):
        return episodes, np.where(count > 0, total / count, np.nan)


_AXIS = re.compile(r"(?:^|[._\-\s/])([xyz])$|^([xyz])$", re.IGNORECASE)


def spatial_dims(names: list[str], dim: int, *, allow_shape: bool = True) -> list[int] | None:
    """Indices of the 2-D/3-D position inside a state/action vector, or None.

    Names decide first (``x, y, z``, ``ee_pos.x`` ... or 2-3 names containing ``pos``); without telling
    names, a vector of dimension 2 or 3 is taken as a position when ``allow_shape`` (the Franka wiping
    state of the paper's Fig. 1 is the EE position (x, y)).
    """
    axes: dict[str, int] = {}
    for i, name in enumerate(names):
        match = _AXIS.search(name)
        if match:
            axes.setdefault((match.group(1) or match.group(2)).lower(), i)
    picked = [axes[a] for a in "xyz" if a in axes]
    if len(picked) >= 2 and "x" in axes and "y" in axes:
        return picked
    pos = [i for i, name in enumerate(names) if "pos" in name.lower()]
    if len(pos) in (2, 3):
        return pos
    has_names = any(not name.isdigit() for name in names)
    if allow_shape and dim in (2, 3) and not has_names:
        return list(range(dim))
    return None


def ribbon_matrix(values: pd.Series, dim: int) -> np.ndarray:
    """Stack a ribbon column of per-bin lists into (B, dim), NaN for empty bins (stored as null/NaN)."""
    out = np.full((len(values), dim), np.nan)
    for i, value in enumerate(values):
        if value is None:
            continue
        arr = np.asarray(value, dtype=np.float64).reshape(-1)
        if arr.size == dim:
            out[i] = arr
    return out


def ribbon_groups(ds: CuratedDataset) -> dict[int, pd.DataFrame]:
    """The ribbon's rows per group id (-1 when pooled), sorted by bin; empty when no ribbon was written."""
    if ds.ribbon is None or ds.ribbon.empty:
        return {}
    return {int(g): df.sort_values("bin", ignore_index=True) for g, df in ds.ribbon.groupby("group")}


def episode_groups(ds: CuratedDataset, groups: list[int]) -> dict[int, int]:
    """Which ribbon group each episode was compared with: its task index, or -1 when the ribbon is pooled."""
    first = {int(ep): int(ds.task_index[np.argmax(ds.episode == ep)]) for ep in ds.episodes}
    if groups == [-1] or not groups:
        return dict.fromkeys(first, -1)
    return {ep: (task if task in groups else groups[0]) for ep, task in first.items()}


def position_dims(ds: CuratedDataset) -> tuple[str, list[int]] | None:
    """(``"state"`` | ``"action"``, indices) of a 2-D/3-D position, or None (no path view)."""
    if ds.state is not None:
        dims = spatial_dims(ds.state_names, ds.state.shape[1])
        if dims is not None:
            return "state", dims
    dims = spatial_dims(ds.action_names, ds.raw_action.shape[1], allow_shape=False)
    return ("action", dims) if dims is not None else None
