"""A tiny curated LeRobot v3.0 dataset written from synthetic numbers, for the viz tests.

It mimics the layout `pacer-curate IN OUT` writes (docs/CONTRACT.md): per-frame `pacer.*` columns in
data/chunk-*/file-*.parquet, meta/info.json, meta/pacer/ribbon.parquet and meta/pacer/curation.json.
The weights are not computed by PACER: frames of an injected perturbation get a low trust, so a test
knows exactly which frames are down-weighted.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd


@dataclass
class VizFixture:
    root: Path
    frames: pd.DataFrame  # one row per frame, with array columns as numpy vectors
    lengths: list[int]
    bins: int


def write_curated_fixture(
    root: Path,
    *,
    lengths: tuple[int, ...] = (40, 55, 48),
    spatial: bool = True,
    state_names: object = "default",
    bins: int = 12,
    seed: int = 0,
) -> VizFixture:
    """Write a curated dataset of a circle-following task (state: position, action: velocity).

    ``spatial=False`` gives a 5-D joint-like state with names that say nothing about position.
    ``state_names`` overrides the names written to info.json (a flat list, nested dict, or None).
    """
    rng = np.random.default_rng(seed)
    rows = []
    index = 0
    for ep, length in enumerate(lengths):
        t = np.arange(length)
        phase = t / (length - 1)
        angle = 2 * np.pi * phase
        pos = np.c_[np.cos(angle), np.sin(angle)] * (1 + 0.02 * ep)
        vel = np.c_[-np.sin(angle), np.cos(angle)] + 0.05 * rng.normal(size=(length, 2))
        weight = np.clip(1.0 - 0.1 * rng.random(length), 0.02, 1.0)
        corrupted = np.zeros(length, bool)
        if ep % 2 == 0:  # a perturbation in every other episode, at a different phase each time
            start = length // 4 + 3 * ep
            corrupted[start : start + 6] = True
            vel[corrupted] += np.array([1.5, -1.0])
            weight[corrupted] = np.linspace(0.1, 0.45, int(corrupted.sum()))
        weight[length // 2] = 0.5  # exactly at the threshold: not down-weighted (w < threshold is strict)
        target = np.where(corrupted[:, None], vel - np.array([1.2, -0.8]), vel)
        state = pos if spatial else np.c_[pos, np.sin(3 * angle)[:, None] * np.ones((1, 3))]
        for k in range(length):
            rows.append(
                {
                    "observation.state": state[k].astype(np.float32),
                    "action": vel[k].astype(np.float32),
                    "timestamp": np.float32(k / 10.0),
                    "frame_index": k,
                    "episode_index": ep,
                    "index": index,
                    "task_index": 0,
                    "pacer.phase": np.float32(phase[k]),
                    "pacer.weight": np.float32(weight[k]),
                    "pacer.action": target[k].astype(np.float32),
                    "ground_truth.corrupted": np.float32(corrupted[k]),
                }
            )
            index += 1
    frames = pd.DataFrame(rows)
    d_x = 2 if spatial else 5
    if isinstance(state_names, str) and state_names == "default":
        state_names = ["x", "y"] if spatial else [f"joint_{i}" for i in range(d_x)]
    _write_layout(root, frames, d_x, state_names, bins)
    return VizFixture(root=root, frames=frames, lengths=list(lengths), bins=bins)


def _write_layout(root: Path, frames: pd.DataFrame, d_x: int, state_names: object, bins: int) -> None:
    def vec(name: str, dim: int, names: object) -> dict:
        return {"dtype": "float32", "shape": [dim], "names": names}

    def one(name: str) -> dict:
        return {"dtype": "float32", "shape": [1], "names": None}

    features = {
        "observation.state": vec("observation.state", d_x, state_names),
        "action": vec("action", 2, {"axes": ["vx", "vy"]}),
        "timestamp": one("timestamp"),
        "frame_index": {"dtype": "int64", "shape": [1], "names": None},
        "episode_index": {"dtype": "int64", "shape": [1], "names": None},
        "index": {"dtype": "int64", "shape": [1], "names": None},
        "task_index": {"dtype": "int64", "shape": [1], "names": None},
        "pacer.phase": one("pacer.phase"),
        "pacer.weight": one("pacer.weight"),
        "pacer.action": vec("pacer.action", 2, {"axes": ["vx", "vy"]}),
        "ground_truth.corrupted": one("ground_truth.corrupted"),
    }
    info = {
        "codebase_version": "v3.0",
        "robot_type": None,
        "total_episodes": int(frames["episode_index"].nunique()),
        "total_frames": len(frames),
        "total_tasks": 1,
        "fps": 10,
        "data_path": "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet",
        "features": features,
    }
    (root / "meta" / "pacer").mkdir(parents=True, exist_ok=True)
    (root / "data" / "chunk-000").mkdir(parents=True, exist_ok=True)
    (root / "meta" / "info.json").write_text(json.dumps(info, indent=2))
    # Two data files, split mid-episode and out of order, as a reader must cope with both.
    cut = len(frames) // 2 + 7
    frames.iloc[cut:].to_parquet(root / "data" / "chunk-000" / "file-000.parquet")
    frames.iloc[:cut].to_parquet(root / "data" / "chunk-000" / "file-001.parquet")
    _ribbon(frames, bins).to_parquet(root / "meta" / "pacer" / "ribbon.parquet")
    (root / "meta" / "pacer" / "curation.json").write_text(
        json.dumps({"config": {"bins": bins}, "fixture": True})
    )


def _ribbon(frames: pd.DataFrame, bins: int) -> pd.DataFrame:
    """Per-bin medians like `CurationResult.ribbon_frame()`; the last bin is left empty (NaN)."""
    phase = frames["pacer.phase"].to_numpy()
    b = np.clip((phase * bins).astype(int), 0, bins - 1)
    b[b == bins - 1] = bins - 2  # leave one empty bin, as real ribbons can have
    action = np.stack(frames["action"].to_numpy())
    state = np.stack(frames["observation.state"].to_numpy())
    rows = []
    for k in range(bins):
        sel = b == k
        if not sel.any():
            nan_a, nan_s = [np.nan] * action.shape[1], [np.nan] * state.shape[1]
            rows.append(
                {
                    "group": -1,
                    "bin": k,
                    "phase_lo": k / bins,
                    "phase_hi": (k + 1) / bins,
                    "count": 0,
                    "n_demos": 0,
                }
                | {"alpha_a": nan_a, "beta_a": np.nan, "alpha_s": nan_s, "beta_s": np.nan}
                | {"t_a": nan_a, "t_s": nan_s, "mad": np.nan}
            )
            continue
        alpha_a = np.median(action[sel], axis=0)
        rows.append(
            {
                "group": -1,
                "bin": k,
                "phase_lo": k / bins,
                "phase_hi": (k + 1) / bins,
                "count": int(sel.sum()),
                "n_demos": int(frames["episode_index"][sel].nunique()),
                "alpha_a": alpha_a.tolist(),
                "beta_a": float(np.median(np.linalg.norm(action[sel], axis=1))),
                "alpha_s": np.median(state[sel], axis=0).tolist(),
                "beta_s": 0.6,
                "t_a": (alpha_a / np.linalg.norm(alpha_a)).tolist(),
                "t_s": [0.0] * state.shape[1],
                "mad": float(np.median(np.abs(action[sel] - alpha_a))) * 1.4826,
            }
        )
    return pd.DataFrame(rows)


@dataclass
class EntityData:
    """What an .rrd holds for one entity: temporal rows (time lines, first data column) and static rows."""

    rows: int
    times: dict[str, list]
    values: list
    static: dict[str, list]


def read_rrd(path: Path) -> tuple[dict[str, EntityData], int]:
    """Read an .rrd back with Rerun's own reader: ({entity path: data}, number of blueprints)."""
    from rerun.experimental import RrdReader

    reader = RrdReader(path)
    out: dict[str, EntityData] = {}
    for chunk in reader.store().stream():
        entity = chunk.entity_path.lstrip("/")
        data = out.setdefault(entity, EntityData(rows=0, times={}, values=[], static={}))
        table = chunk.to_record_batch().to_pydict()
        table.pop("rerun.controls.RowId", None)
        if chunk.is_static:
            data.static.update(table)
            continue
        data.rows += chunk.num_rows
        for name in chunk.timeline_names:
            data.times.setdefault(name, []).extend(table.pop(name))
        for values in table.values():
            data.values.extend(values)
            break
    return out, len(reader.blueprints())


def unpack_rgba(packed: int) -> tuple[int, int, int]:
    """Rerun stores a colour as one u32 0xRRGGBBAA."""
    return (packed >> 24) & 0xFF, (packed >> 16) & 0xFF, (packed >> 8) & 0xFF
