"""Synthetic demonstrations with known pace variability and planted biased segments.

The generator mirrors the paper's protocol (Sec. 4): an operator tracks a shared reference path at its own
pace (per-demo duration and a smooth time warp), commanding velocities; short segments at arbitrary phases
get a constant biased deviation added to the command, and the state follows what was executed. The clean
command at the same state and the corruption mask are returned as ground truth.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import TypedDict, Unpack

import numpy as np


@dataclass(frozen=True)
class SyntheticDemos:
    """Frames of all demos, concatenated in (episode, frame) order."""

    state: np.ndarray  # (N, dim) position
    action: np.ndarray  # (N, dim) executed velocity command (with the planted bias)
    clean_action: np.ndarray  # (N, dim) the command without the bias, at the same state
    episode_index: np.ndarray  # (N,)
    frame_index: np.ndarray  # (N,)
    corrupted: np.ndarray  # (N,) bool: frame lies in a planted segment
    progress: np.ndarray  # (N,) true path parameter s in [0, 1] (ground-truth phase)
    fps: float


def reference_path(s: np.ndarray, dim: int, task_seed: int = 0) -> np.ndarray:
    """A smooth, non-closed path in R^dim, parameterised by progress s in [0, 1]."""
    rng = np.random.default_rng(task_seed)
    drift = rng.uniform(0.6, 1.0, dim)
    amp = rng.uniform(0.15, 0.35, dim)
    freq = rng.choice([0.5, 0.75, 1.0], dim)
    phase0 = rng.uniform(0, 2 * np.pi, dim)
    s = np.asarray(s, dtype=np.float64)[:, None]
    return drift * s + amp * np.sin(2 * np.pi * freq * s + phase0)


PathFn = Callable[[np.ndarray, int, np.random.Generator], np.ndarray]
"""(progress s of the length + 1 reference points, demo number, generator) -> (length + 1, dim) positions."""


class Operator(TypedDict, total=False):
    """The operator model's parameters besides the path, all optional (see :func:`operate_demos`)."""

    frames: tuple[int, int]
    segments_per_demo: tuple[int, int]
    segment_len: tuple[int, int]
    magnitude: float
    noise: float
    warp: float
    gain: float
    fps: float


def warped_progress(length: int, warp: float, rng: np.random.Generator) -> np.ndarray:
    """A monotone warp s(u) of uniform time u in [0, 1] with s(0) = 0, s(1) = 1 (as in ``make_demos``)."""
    u = np.linspace(0.0, 1.0, length + 1)
    w = rng.uniform(-warp, warp)
    return u + w * np.sin(np.pi * u) / np.pi


def operate_demos(
    n_demos: int,
    path: PathFn,
    *,
    frames: tuple[int, int] = (150, 250),
    segments_per_demo: tuple[int, int] = (1, 2),
    segment_len: tuple[int, int] = (8, 14),
    magnitude: float = 1.5,
    noise: float = 0.02,
    warp: float = 0.3,
    gain: float = 2.0,
    fps: float = 30.0,
    seed: int = 0,
    progress_of: Callable[[np.ndarray, int], np.ndarray] | None = None,
) -> SyntheticDemos:
    """``n_demos`` demos of an operator tracking the per-demo reference ``path(s, i, rng)`` at its own pace.

    Args:
        frames: range of demo lengths (pace variability: the same path in fewer or more frames).
        segments_per_demo: inclusive range of planted segments per demo.
        segment_len: inclusive range of a planted segment's length in frames.
        magnitude: bias size as a multiple of the demo's median commanded speed.
        noise: command noise, as a fraction of the median speed.
        warp: strength of the smooth monotone time warp (|warp| < 1 keeps it monotone).
        gain: proportional gain pulling the state back to the reference (so slips are corrected).
        progress_of: maps demo i's warped progress s to the reported ground-truth phase (default: s).
    """
    rng = np.random.default_rng(seed)
    dt = 1.0 / fps
    parts: dict[str, list[np.ndarray]] = {k: [] for k in ("x", "a", "c", "e", "f", "m", "s")}
    for i in range(n_demos):
        length = int(rng.integers(frames[0], frames[1] + 1))
        s = warped_progress(length, warp, rng)
        p_ref = path(s, i, rng)
        dim = p_ref.shape[1]
        v_ref = np.diff(p_ref, axis=0) / dt
        speed = float(np.median(np.linalg.norm(v_ref, axis=1)))

        mask = np.zeros(length, dtype=bool)
        bias = np.zeros((length, dim))
        for _ in range(int(rng.integers(segments_per_demo[0], segments_per_demo[1] + 1))):
            seg = int(rng.integers(segment_len[0], segment_len[1] + 1))
            start = int(rng.integers(0, max(length - seg, 1)))
            direction = rng.normal(size=dim)
            direction /= np.linalg.norm(direction)
            mask[start : start + seg] = True
            bias[start : start + seg] = magnitude * speed * direction

        cmd_noise = noise * speed * rng.normal(size=(length, dim))
        x = np.empty((length, dim))
        a = np.empty((length, dim))
        clean = np.empty((length, dim))
        pos = p_ref[0] + noise * 0.1 * rng.normal(size=dim)
        for t in range(length):  # the operator closes the loop on the state it actually reached
            x[t] = pos
            clean[t] = v_ref[t] + gain * (p_ref[t] - pos) + cmd_noise[t]
            a[t] = clean[t] + bias[t]
            pos = pos + a[t] * dt
        parts["x"].append(x)
        parts["a"].append(a)
        parts["c"].append(clean)
        parts["e"].append(np.full(length, i))
        parts["f"].append(np.arange(length))
        parts["m"].append(mask)
        parts["s"].append(s[:-1] if progress_of is None else progress_of(s[:-1], i))
    cat = {k: np.concatenate(v) for k, v in parts.items()}
    return SyntheticDemos(
        state=cat["x"],
        action=cat["a"],
        clean_action=cat["c"],
        episode_index=cat["e"].astype(np.int64),
        frame_index=cat["f"].astype(np.int64),
        corrupted=cat["m"],
        progress=cat["s"],
        fps=fps,
    )


def make_demos(
    n_demos: int = 10, dim: int = 2, *, seed: int = 0, task_seed: int = 0, **operator: Unpack[Operator]
) -> SyntheticDemos:
    """Generate ``n_demos`` demonstrations of one task: :func:`operate_demos` along :func:`reference_path`.

    ``**operator`` are the operator model's parameters (:class:`Operator`: ``frames``, ``noise``...).
    """
    return operate_demos(n_demos, lambda s, i, rng: reference_path(s, dim, task_seed), seed=seed, **operator)
