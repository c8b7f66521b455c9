"""Synthetic tasks with a known phase that the paper's state-only phase finds hard (not in the paper).

:mod:`pacer_curate.synthetic` draws demos along a *non-closed* path, where the state alone orders the task.
Real recordings often revisit states: an arm returns to its home pose, a wiping stroke closes a loop, a gait
repeats, and demos start from per-demo offsets in a high-dimensional state. Each generator here returns a
:class:`~pacer_curate.synthetic.SyntheticDemos` in (episode, frame) order whose ``progress`` is the known
phase (a cycle fraction in [0, 1) for :func:`make_gait_demos`), with the same operator model as
:func:`pacer_curate.synthetic.make_demos`: each demo tracks its reference at its own pace (per-demo length
and a smooth monotone time warp), commanding velocities closed-loop, with optional planted biased segments.
``**operator`` are the operator model's parameters (:class:`~pacer_curate.synthetic.Operator`: ``frames``,
``segments_per_demo``, ``magnitude``...: see :func:`pacer_curate.synthetic.operate_demos`); here a demo has at
most one planted segment unless ``segments_per_demo`` says otherwise.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Unpack

import numpy as np

from pacer_curate.synthetic import Operator, PathFn, SyntheticDemos, operate_demos, reference_path

TASK_OPERATOR: Operator = {"segments_per_demo": (0, 1)}
"""The operator defaults of these tasks: at most one planted segment per demo."""


def operate_task(
    n_demos: int,
    path: PathFn,
    seed: int,
    operator: Operator,
    progress_of: Callable[[np.ndarray, int], np.ndarray] | None = None,
) -> SyntheticDemos:
    """:func:`~pacer_curate.synthetic.operate_demos` with ``operator`` over this module's defaults."""
    return operate_demos(n_demos, path, seed=seed, progress_of=progress_of, **(TASK_OPERATOR | operator))


def make_return_home_demos(
    n_demos: int = 8,
    dim: int = 6,
    *,
    detour: float = 0.03,
    seed: int = 0,
    task_seed: int = 0,
    **operator: Unpack[Operator],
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

    return operate_task(n_demos, path, seed, operator)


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
    return np.sum([c * b for c, b in zip(coeff, basis, strict=True)], axis=0)


def make_loop_demos(
    n_demos: int = 8,
    dim: int = 3,
    *,
    seed: int = 0,
    task_seed: int = 0,
    **operator: Unpack[Operator],
) -> SyntheticDemos:
    """Demos that trace one full closed loop (a wiping circle): start state = end state (not in the paper)."""

    def path(s: np.ndarray, i: int, rng: np.random.Generator) -> np.ndarray:
        return loop_path(s, dim, task_seed)

    return operate_task(n_demos, path, seed, operator)


def make_gait_demos(
    n_demos: int = 8,
    dim: int = 6,
    *,
    cycles: tuple[float, float] = (3.0, 6.0),
    harmonic: float = 0.2,
    seed: int = 0,
    task_seed: int = 0,
    **operator: Unpack[Operator],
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

    return operate_task(n_demos, path, seed, {"frames": (200, 300), **operator}, progress_of)


def make_offset_demos(
    n_demos: int = 12,
    dim: int = 26,
    *,
    offset: float = 1.0,
    seed: int = 0,
    task_seed: int = 0,
    **operator: Unpack[Operator],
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

    return operate_task(n_demos, path, seed, operator)
