"""Diagnostics shared by the Rerun recording and the static report (paper, Sec. 5: the intermediate
quantities -- per-phase medians, scales, weights -- show where demonstrations agree or conflict)."""

from __future__ import annotations

import math
import re
from dataclasses import dataclass

import numpy as np
import pandas as pd

from pacer_curate.schema import LOW_TRUST
from pacer_curate.viz.data import CuratedDataset

DEFAULT_THRESHOLD = LOW_TRUST
"""Frames with trust w below this are "down-weighted" (drawn red, as in the paper's Fig. 1)."""


def downweighted_segments(ds: CuratedDataset, threshold: float = DEFAULT_THRESHOLD) -> pd.DataFrame:
    """Consecutive frames of one episode with w < threshold, worst first.

    Severity is the summed trust deficit ``sum(1 - w)`` over the segment, so a long, strongly
    down-weighted segment ranks above a single borderline frame. Vectorised over all episodes.
    """
    low = ds.weight < threshold
    new_episode = np.concatenate([[True], ds.episode[1:] != ds.episode[:-1]])
    starts = np.flatnonzero(low & (new_episode | ~np.concatenate([[False], low[:-1]])))
    ends = np.flatnonzero(low & np.concatenate([new_episode[1:] | ~low[1:], [True]])) + 1
    n = len(starts)
    # reduceat over [start, end) pairs: interleave the bounds and keep every other result.
    bounds: np.ndarray = np.ravel(np.column_stack([starts, ends]))
    bounds = bounds[bounds < len(ds.weight)]

    def reduce(op: np.ufunc, values: np.ndarray) -> np.ndarray:
        return op.reduceat(values, bounds)[::2][:n] if n else np.zeros(0)

    frame = pd.DataFrame(
        {
            "episode": ds.episode[starts].astype(int),
            "start_frame": ds.frame_index[starts].astype(int),
            "end_frame": ds.frame_index[ends - 1].astype(int),
            "frames": (ends - starts).astype(int),
            "phase_lo": reduce(np.minimum, ds.phase),
            "phase_hi": reduce(np.maximum, ds.phase),
            "mean_weight": reduce(np.add, ds.weight) / np.maximum(ends - starts, 1),
            "min_weight": reduce(np.minimum, ds.weight),
            "severity": reduce(np.add, 1.0 - ds.weight),
        }
    )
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


def worst_episodes(ds: CuratedDataset, threshold: float = DEFAULT_THRESHOLD) -> list[int]:
    """Episodes ordered worst first: highest fraction down-weighted, then lowest mean trust."""
    summary = episode_summary(ds, threshold)
    worst = summary.sort_values(
        ["fraction_downweighted", "mean_weight", "episode"], ascending=[False, True, True]
    )
    return [int(e) for e in worst["episode"]]


def format_ranges(values: list[int]) -> str:
    """``[0, 1, 2, 5, 7, 8]`` as ``"0-2, 5, 7-8"`` (sorted, duplicates dropped)."""
    out: list[str] = []
    ordered = sorted(set(values))
    k = 0
    while k < len(ordered):
        j = k
        while j + 1 < len(ordered) and ordered[j + 1] == ordered[j] + 1:
            j += 1
        out.append(str(ordered[k]) if j == k else f"{ordered[k]}-{ordered[j]}")
        k = j + 1
    return ", ".join(out)


@dataclass(frozen=True)
class PhaseQuality:
    """The phase-quality verdict of one ribbon group, from meta/pacer/curation.json's ``phase_quality``."""

    group: str  # "task 0", "pooled", or "all" for a flat record
    verdict: str | None
    warning: str | None
    median_tau: float | None
    worst: list[tuple[int | str, float]]  # (episode, Kendall tau), lowest tau first

    def line(self) -> str:
        """One line for a text summary: group, verdict, median and lowest per-episode Kendall tau."""
        parts = [f"{self.group}: verdict {self.verdict or 'unknown'}"]
        if self.median_tau is not None:
            parts.append(f"median Kendall tau {self.median_tau:.2f}")
        if self.worst:
            parts.append("lowest: " + ", ".join(f"episode {ep} {tau:.2f}" for ep, tau in self.worst))
        return "; ".join(parts)


_QUALITY_KEYS = ("verdict", "kendall_tau")


def _number(value: object) -> float | None:
    """A finite float, or None for anything else (None, NaN, strings, lists...)."""
    if isinstance(value, bool) or not isinstance(value, int | float):
        return None
    return float(value) if math.isfinite(value) else None


def _episode_key(key: object) -> int | str:
    text = str(key)
    return int(text) if text.lstrip("-").isdigit() else text


def _group_label(key: object) -> str:
    text = str(key)
    if text.lstrip("-").isdigit():
        return "pooled" if int(text) < 0 else f"task {int(text)}"
    return text


def _one_quality(group: str, record: dict, worst: int) -> PhaseQuality:
    taus = record.get("kendall_tau")
    pairs = taus.items() if isinstance(taus, dict) else enumerate(taus) if isinstance(taus, list) else []
    finite = [(_episode_key(ep), t) for ep, value in pairs if (t := _number(value)) is not None]
    finite.sort(key=lambda pair: (pair[1], str(pair[0])))
    median = _number(record.get("kendall_tau_median"))
    if median is None and finite:
        median = float(np.median([t for _, t in finite]))
    verdict, warning = record.get("verdict"), record.get("warning")
    return PhaseQuality(
        group=group,
        verdict=None if verdict is None else str(verdict),
        warning=warning if isinstance(warning, str) and warning else None,
        median_tau=median,
        worst=finite[:worst],
    )


def phase_quality(curation: dict, worst: int = 5) -> list[PhaseQuality]:
    """The ``phase_quality`` entry of a curation record, per group; [] when absent or unreadable.

    Accepts a dict of group -> report (``{"0": {"verdict": ..., "kendall_tau": {episode: tau}}}``) or one
    flat report with those keys (group ``"all"``). ``worst``: how many of the lowest-tau episodes to keep.
    """
    record = curation.get("phase_quality") if isinstance(curation, dict) else None
    if not isinstance(record, dict):
        return []
    if any(key in record for key in _QUALITY_KEYS):
        return [_one_quality("all", record, worst)]
    return [
        _one_quality(_group_label(group), report, worst)
        for group, report in record.items()
        if isinstance(report, dict) and any(key in report for key in _QUALITY_KEYS)
    ]


def weight_heatmap(
    ds: CuratedDataset, bins: int = 50, values: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Mean trust (or of ``values``) per (episode, phase bin): ``(episodes (E,), matrix (E, bins))``.

    NaN in cells where an episode has no frame.
    """
    values = ds.weight if values is None else np.asarray(values, dtype=np.float64)
    episodes = ds.episodes
    row = np.searchsorted(episodes, ds.episode)
    col = np.clip((ds.phase * bins).astype(np.int64), 0, bins - 1)
    total = np.zeros((len(episodes), bins))
    count = np.zeros((len(episodes), bins))
    np.add.at(total, (row, col), values)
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


def position_values(ds: CuratedDataset) -> tuple[str, list[int], np.ndarray] | None:
    """Like :func:`position_dims`, with the (N, d) array the indices point into (state or raw action)."""
    found = position_dims(ds)
    if found is None:
        return None
    source, dims = found
    values = ds.state if source == "state" and ds.state is not None else ds.raw_action
    return source, dims, values


def position_dims(ds: CuratedDataset) -> tuple[str, list[int]] | None:
    """(``"state"`` | ``"action"``, indices) of a 2-D/3-D position, or None (no path view)."""
    if ds.state is not None:
        dims = spatial_dims(ds.state_names, ds.state.shape[1])
        if dims is not None:
            return "state", dims
    dims = spatial_dims(ds.action_names, ds.raw_action.shape[1], allow_shape=False)
    return ("action", dims) if dims is not None else None
