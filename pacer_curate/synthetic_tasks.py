"""Synthetic tasks with a known phase that the paper's state-only phase finds hard (not in the paper).

:mod:`pacer_curate.synthetic` draws demos along a *non-closed* path, where the state alone orders the task.
Real recordings often revisit states: an arm returns to its home pose, a wiping stroke closes a loop, a gait
repeats, and demos start from per-demo offsets in a high-dimensional state. Each generator here returns a
:class:`~pacer_curate.synthetic.SyntheticDemos` in (episode, frame) order whose ``progress`` is the known
phase (a cycle fraction in [0, 1) for :func:`make_gait_demos`), with the same operator model as
:func:`pacer_curate.synthetic.make_demos`: each demo tracks its reference at its own pace (per-demo length
and a smooth monotone time warp), commanding velocities closed-loop, with optional planted biased segments.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from pacer_curate.synthetic import SyntheticDemos, reference_path

PathFn = Callable[[np.ndarray, int, np.random.Generator], np.ndarray]
"""(progress s of the length + 1 reference points, demo number, generator) -> (length + 1, dim) positions."""


def _warped_progress(length: int, warp: float, rng: np.random.Generator) -> np.ndarray:
    """A monotone warp s(u) of uniform time u in [0, 1] with s(0) = 0, s(1) = 1 (as in ``make_demos``)."""
    u = np.linspace(0.0, 1.0, length + 1)
    w = rng.uniform(-warp, warp)
    return u + w * np.sin(np.pi * u) / np.pi


def _operate(
    n_demos: int,
    path: PathFn,
    *,
    frames: tuple[int, int],
    segments_per_demo: tuple[int, int],
    segment_len: tuple[int, int],
    magnitude: float,
    noise: float,
    warp: float,
    gain: float,
    fps: float,
    seed: int,
    progress_of: Callable[[np.ndarray, int], np.ndarray] | None = None,
) -> SyntheticDemos:
    """The operator of ``make_demos`` on an arbitrary per-demo reference ``path(s, i, rng)``.

    ``progress_of(s, i)`` maps demo i's warped progress s to the reported ground-truth phase (default: s).
    """
    rng = np.random.default_rng(seed)
    dt = 1.0 / fps
    parts: dict[str, list[np.ndarray]] = {k: [] for k in ("x", "a", "c", "e", "f", "m", "s")}
    for i in range(n_demos):
        length = int(rng.integers(frames[0], frames[1] + 1))
        s = _warped_progress(length, warp, rng)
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


def make_return_home_demos(
    n_demos: int = 8,
    dim: int = 6,
    *,
    detour: float = 0.03,
    frames: tuple[int, int] = (150, 250),
    segments_per_demo: tuple[int, int] = (0, 1),
    segment_len: tuple[int, int] = (8, 14),
    magnitude: float = 1.5,
    noise: float = 0.02,
    warp: float = 0.3,
    gain: float = 2.0,
    fps: float = 30.0,
    seed: int = 0,
    task_seed: int = 0,
) -> SyntheticDemos:
    """Demos that go from a home pose to a goal and come back along nearly the same path (not in the paper).

    Position at progress s: ``home + path(u) + detour * sin(pi u) * [s > 1/2] * n`` with u = 1 - |1 - 2 s|,
    so the first and last states coincide and every outbound state is revisited on the way back (``detour``
    is the sideways offset of the return leg, as a fraction of the path's extent, along a fixed unit n).
    """
    task = np.random.default_rng(task_seed + 1000)
    side = task.normal(size=dim)
    side /= np.linalg.norm(side)
    home = task.normal(size=dim)
    extent = float(np.linalg.norm(reference_path(np.array([0.0, 1.0]), dim, task_seed)[1]))

    def path(s: np.ndarray, i: int, rng: np.random.Generator) -> np.ndarray:
        u = 1.0 - np.abs(1.0 - 2.0 * s)
        out = reference_path(u, dim, task_seed) - reference_path(np.zeros(1), dim, task_seed)
        back = (detour * extent * np.sin(np.pi * u) * (s > 0.5))[:, None] * side
        return home + out + back

    return _operate(
        n_demos,
        path,
        frames=frames,
        segments_per_demo=segments_per_demo,
        segment_len=segment_len,
        magnitude=magnitude,
        noise=noise,
        warp=warp,
        gain=gain,
        fps=fps,
        seed=seed,
    )


def loop_path(s: np.ndarray, dim: int, task_seed: int = 0) -> np.ndarray:
    """A smooth closed curve in R^dim (two Fourier harmonics per axis), path(0) = path(1) = 0."""
    rng = np.random.default_rng(task_seed + 2000)
    coeff = rng.normal(size=(4, dim)) * np.array([1.0, 1.0, 0.3, 0.3])[:, None]
    s = np.asarray(s, dtype=np.float64)[:, None]
    basis = [
        np.cos(2 * np.pi * s) - 1,
        np.sin(2 * np.pi * s),
        np.cos(4 * np.pi * s) - 1,
        np.sin(4 * np.pi * s),
    ]
    return sum(c * b for c, b in zip(coeff, basis, strict=True))


def make_loop_demos(
    n_demos: int = 8,
    dim: int = 3,
    *,
    frames: tuple[int, int] = (150, 250),
    segments_per_demo: tuple[int, int] = (0, 1),
    segment_len: tuple[int, int] = (8, 14),
    magnitude: float = 1.5,
    noise: float = 0.02,
    warp: float = 0.3,
    gain: float = 2.0,
    fps: float = 30.0,
    seed: int = 0,
    task_seed: int = 0,
) -> SyntheticDemos:
    """Demos that trace one full closed loop (a wiping circle): start state = end state (not in the paper)."""

    def path(s: np.ndarray, i: int, rng: np.random.Generator) -> np.ndarray:
        return loop_path(s, dim, task_seed)

    return _operate(
        n_demos,
        path,
        frames=frames,
        segments_per_demo=segments_per_demo,
        segment_len=segment_len,
        magnitude=magnitude,
        noise=noise,
        warp=warp,
        gain=gain,
        fps=fps,
        seed=seed,
    )


def make_gait_demos(
    n_demos: int = 8,
    dim: int = 6,
    *,
    cycles: tuple[float, float] = (3.0, 6.0),
    harmonic: float = 0.2,
    frames: tuple[int, int] = (200, 300),
    segments_per_demo: tuple[int, int] = (0, 1),
    segment_len: tuple[int, int] = (8, 14),
    magnitude: float = 1.5,
    noise: float = 0.02,
    warp: float = 0.3,
    gain: float = 2.0,
    fps: float = 30.0,
    seed: int = 0,
    task_seed: int = 0,
) -> SyntheticDemos:
    """A periodic gait-like task: joint angles repeat every cycle; no forward position (not in the paper).

    Joint j at gait phase phi: ``a_j cos(2 pi phi + p_j) + harmonic a_j cos(4 pi phi + q_j)``; each demo
    walks a random number of cycles in ``cycles`` from a random start phase, at its own (warped) pace.
    ``progress`` is the true cycle fraction phi mod 1.
    """
    task = np.random.default_rng(task_seed + 3000)
    amp = task.uniform(0.5, 1.0, dim)
    p1 = task.uniform(0, 2 * np.pi, dim)
    p2 = task.uniform(0, 2 * np.pi, dim)
    demo_rng = np.random.default_rng(seed + 10_000)
    starts = demo_rng.uniform(0, 1, n_demos)
    n_cycles = demo_rng.uniform(cycles[0], cycles[1], n_demos)

    def gait_phase(s: np.ndarray, i: int) -> np.ndarray:
        return starts[i] + n_cycles[i] * s

    def path(s: np.ndarray, i: int, rng: np.random.Generator) -> np.ndarray:
        phi = gait_phase(s, i)[:, None]
        return amp * np.cos(2 * np.pi * phi + p1) + harmonic * amp * np.cos(4 * np.pi * phi + p2)

    def progress_of(s: np.ndarray, i: int) -> np.ndarray:
        return np.mod(gait_phase(s, i), 1.0)

    return _operate(
        n_demos,
        path,
        frames=frames,
        segments_per_demo=segments_per_demo,
        segment_len=segment_len,
        magnitude=magnitude,
        noise=noise,
        warp=warp,
        gain=gain,
        fps=fps,
        seed=seed,
        progress_of=progress_of,
    )


def make_offset_demos(
    n_demos: int = 12,
    dim: int = 26,
    *,
    offset: float = 1.0,
    frames: tuple[int, int] = (150, 250),
    segments_per_demo: tuple[int, int] = (0, 1),
    segment_len: tuple[int, int] = (8, 14),
    magnitude: float = 1.5,
    noise: float = 0.02,
    warp: float = 0.3,
    gain: float = 2.0,
    fps: float = 30.0,
    seed: int = 0,
    task_seed: int = 0,
) -> SyntheticDemos:
    """A high-dimensional task whose demos start from per-demo offsets (not in the paper).

    Demo i follows ``reference_path(s) + o_i`` with o_i ~ N(0, offset^2 I) drawn once per demo (e.g. a
    teleoperation set with a different start pose or object placement per episode): the path is shared, the
    offset is not, so one global min-max of a state score squeezes each demo into part of [0, 1].
    """
    demo_rng = np.random.default_rng(seed + 20_000)
    offsets = offset * demo_rng.normal(size=(n_demos, dim))

    def path(s: np.ndarray, i: int, rng: np.random.Generator) -> np.ndarray:
        return reference_path(s, dim, task_seed) + offsets[i]

    return _operate(
        n_demos,
        path,
        frames=frames,
        segments_per_demo=segments_per_demo,
        segment_len=segment_len,
        magnitude=magnitude,
        noise=noise,
        warp=warp,
        gain=gain,
        fps=fps,
        seed=seed,
    )
