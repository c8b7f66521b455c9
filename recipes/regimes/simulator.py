"""Kinematic wiping demonstrations in R^d, fast enough for a grid of regimes (numpy, no MuJoCo).

The task mirrors the Franka wiping recipe (paper Sec. 4): the state x is the end-effector position, the action
the commanded velocity, integrated exactly (x_{t+1} = x_t + a_t dt). The reference is 90% of a circle of
radius 0.15 m in the first two dimensions; every further dimension adds a smooth sinusoid of amplitude
0.04 m (a joint-space-like curve that does not intersect itself). The operator tracks a time-indexed
reference at its own pace (per-demo duration and a smooth monotone warp) and closes the loop on the state
it reached:

    clean_t = v_ref(t) + gain (p_ref(t) - x_t) + noise,      a_t = clean_t + bias_t,

where bias_t is a constant slip velocity on a few short segments per demo ("slips"). ``clean_action`` (what
the operator meant at the state it was in) and the slip mask are returned as ground truth. Also here: the
"real-like" clean recordings of the acceptance checks (return-home arm demos, many-demo high-dimensional
teleop with per-demo offsets) and the closed-loop rollout metrics.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Literal

import numpy as np

FPS = 20
RADIUS = 0.15
ARC = 0.9 * 2 * np.pi
EXTRA_AMPLITUDE = 0.04
SlipDirection = Literal["random", "fixed", "outward"]


@dataclass(frozen=True)
class Regime:
    """One cell of the regime grid: how the demonstrations are generated."""

    name: str = "base"
    n_demos: int = 10
    dim: int = 2
    slip_magnitude: float = 0.15
    """Speed (m/s) of the slip bias added to the command (the nominal pace is ~0.1 m/s)."""
    slip_length: int = 12
    """Frames per slip (0.6 s at 20 Hz)."""
    slips_per_demo: int = 2
    slip_direction: SlipDirection = "random"
    """random: a uniform direction per slip; fixed: one direction for every slip of the dataset; outward:
    radially away from the circle's centre (in the first two dimensions) at the slip's start."""
    corrupted_fraction: float = 1.0
    """Fraction of the demos that contain slips (the others are clean)."""
    gain: float = 2.0
    """1/s: the operator's proportional pull back toward the reference point."""
    pace: float = 0.5
    """Pace variation: time-warp strength (< 1) and duration spread (durations 8 s * (1 +- 0.2 pace/0.5))."""
    noise: float = 0.004
    """Std (m/s) of the white command noise."""

    def describe(self) -> str:
        base = Regime()
        diff = [
            f"{f.name}={getattr(self, f.name)}"
            for f in dataclasses.fields(self)
            if f.name != "name" and getattr(self, f.name) != getattr(base, f.name)
        ]
        return ", ".join(diff) or "base"


@dataclass(frozen=True)
class Demos:
    """Frames of all demos, concatenated in (episode, frame) order."""

    state: np.ndarray  # (N, d)
    action: np.ndarray  # (N, d) executed command (slip included)
    clean_action: np.ndarray  # (N, d) the operator's command without the slip, at the same state
    reference: np.ndarray  # (N, d) p_ref(t): the point the operator was tracking
    ref_velocity: np.ndarray  # (N, d) v_ref(t): its feed-forward velocity
    episode_index: np.ndarray  # (N,)
    frame_index: np.ndarray  # (N,)
    corrupted: np.ndarray  # (N,) bool
    progress: np.ndarray  # (N,) true path parameter s(t) of the tracked point (ground-truth phase)
    fps: int = FPS


def path_params(dim: int, task_seed: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Frequencies, phases and amplitudes of the extra dimensions (fixed per task seed)."""
    rng = np.random.default_rng(10_000 + task_seed)
    k = max(dim - 2, 0)
    freq = rng.choice([0.5, 1.0, 1.5], k)
    phase0 = rng.uniform(0, 2 * np.pi, k)
    amp = np.full(k, EXTRA_AMPLITUDE)
    return freq, phase0, amp


def reference(u: np.ndarray, dim: int, task_seed: int = 0) -> np.ndarray:
    """p(u) for path parameter u in [0, 1] (any shape), in R^dim."""
    u = np.asarray(u, dtype=np.float64)
    theta = ARC * u
    out = [RADIUS * np.cos(theta), RADIUS * np.sin(theta)]
    freq, phase0, amp = path_params(dim, task_seed)
    out += [a * np.sin(2 * np.pi * f * u + p) for f, p, a in zip(freq, phase0, amp, strict=True)]
    return np.stack(out[:dim], axis=-1)


def _slip_mask(rng: np.random.Generator, n: int, count: int, length: int) -> list[int]:
    """Start frames of ``count`` non-overlapping slips in the 5-90% span of an n-frame demo."""
    starts: list[int] = []
    lo, hi = int(0.05 * n), max(int(0.9 * n) - length, int(0.05 * n) + 1)
    for _ in range(count):
        for _attempt in range(50):
            s = int(rng.integers(lo, hi))
            if all(abs(s - o) > length + 4 for o in starts):
                starts.append(s)
                break
    return starts


def make_demos(regime: Regime, seed: int, task_seed: int = 0) -> Demos:
    """The demonstrations of one regime, deterministic in ``seed``."""
    rng = np.random.default_rng(seed)
    d, dt = regime.dim, 1.0 / FPS
    fixed = rng.normal(size=d)
    fixed /= np.linalg.norm(fixed)
    n_bad = int(round(regime.corrupted_fraction * regime.n_demos))
    bad_demos = set(rng.permutation(regime.n_demos)[:n_bad].tolist())
    spread = 0.2 * regime.pace / 0.5
    parts: dict[str, list[np.ndarray]] = {k: [] for k in ("x", "a", "c", "p", "v", "e", "f", "m", "s")}
    for i in range(regime.n_demos):
        duration = 8.0 * (1.0 + rng.uniform(-spread, spread))
        n = int(round(duration * FPS))
        strength, k = (
            rng.uniform(-regime.pace, regime.pace) if regime.pace > 0 else 0.0,
            int(rng.integers(1, 3)),
        )
        u = np.arange(n + 1) / n
        s = u + strength * np.sin(2 * np.pi * k * u) / (2 * np.pi * k)
        p_ref = reference(s, d, task_seed)
        v_ref = np.diff(p_ref, axis=0) * FPS
        bias = np.zeros((n, d))
        mask = np.zeros(n, dtype=bool)
        if i in bad_demos:
            for st in _slip_mask(rng, n, regime.slips_per_demo, regime.slip_length):
                if regime.slip_direction == "random":
                    direction = rng.normal(size=d)
                    direction /= np.linalg.norm(direction)
                elif regime.slip_direction == "fixed":
                    direction = fixed
                else:
                    direction = np.zeros(d)
                    direction[:2] = p_ref[st, :2] / np.linalg.norm(p_ref[st, :2])
                bias[st : st + regime.slip_length] = regime.slip_magnitude * direction
                mask[st : st + regime.slip_length] = True
        noise = regime.noise * rng.normal(size=(n, d))
        x = np.empty((n, d))
        pos = p_ref[0] + 0.003 * rng.normal(size=d)
        for t in range(n):  # the operator closes the loop on the state it actually reached
            x[t] = pos
            pos = pos + (v_ref[t] + regime.gain * (p_ref[t] - pos) + noise[t] + bias[t]) * dt
        clean = v_ref + regime.gain * (p_ref[:-1] - x) + noise
        parts["x"].append(x)
        parts["a"].append(clean + bias)
        parts["c"].append(clean)
        parts["p"].append(p_ref[:-1])
        parts["v"].append(v_ref)
        parts["e"].append(np.full(n, i))
        parts["f"].append(np.arange(n))
        parts["m"].append(mask)
        parts["s"].append(s[:-1])
    cat = {k: np.concatenate(v) for k, v in parts.items()}
    return Demos(
        state=cat["x"],
        action=cat["a"],
        clean_action=cat["c"],
        reference=cat["p"],
        ref_velocity=cat["v"],
        episode_index=cat["e"].astype(np.int64),
        frame_index=cat["f"].astype(np.int64),
        corrupted=cat["m"].astype(bool),
        progress=cat["s"],
    )


def corrective_gain(label: np.ndarray, demos: Demos, rows: np.ndarray | None = None) -> float:
    """Least-squares gain k in (y - v_ref) . e_perp ~ k |e_perp|^2 over ``rows`` (default: clean frames).

    e_perp is the state error x - p_ref(t) with its component along the reference velocity removed: the
    "radial" error the operator corrects. The operator's clean command has k = -gain; a curation that pulls
    labels toward a phase-only consensus shrinks |k| (it removes the state feedback from the labels).
    """
    rows = ~demos.corrupted if rows is None else rows
    e = demos.state - demos.reference
    t = demos.ref_velocity / np.maximum(np.linalg.norm(demos.ref_velocity, axis=1, keepdims=True), 1e-12)
    e_perp = e - np.sum(e * t, axis=1, keepdims=True) * t
    y = label - demos.ref_velocity
    num = np.sum(y[rows] * e_perp[rows])
    den = np.sum(e_perp[rows] ** 2)
    return float(num / den) if den > 0 else float("nan")


# ---------------------------------------------------------------------------------------- rollouts


def dense_reference(dim: int, task_seed: int = 0, points: int = 1500) -> tuple[np.ndarray, np.ndarray]:
    """(u, p(u)) sampled densely along the path, for distance and progress."""
    u = np.linspace(0.0, 1.0, points)
    return u, reference(u, dim, task_seed)


def path_metrics(traj: np.ndarray, dim: int, task_seed: int = 0) -> dict[str, np.ndarray]:
    """RMSE and MaxDev (m) of trajectories from the reference path, and the progress they made.

    Args:
        traj: (..., T, d) positions; ``done`` handling is the caller's (pass the visited part).

    Returns:
        ``dev`` (..., T) distance to the nearest point of the path, ``progress`` (..., T) the path
        parameter of the nearest point among those at most 0.1 ahead of the progress so far (so a
        trajectory cannot jump to the path's end across the gap between start and end).
    """
    u, ref = dense_reference(dim, task_seed)
    shape = traj.shape[:-2]
    flat = traj.reshape(-1, traj.shape[-2], traj.shape[-1])
    dev = np.empty(flat.shape[:2])
    prog = np.empty(flat.shape[:2])
    best = np.zeros(flat.shape[0])
    for t in range(flat.shape[1]):  # a loop over time steps; all trajectories at once
        dist = np.linalg.norm(flat[:, t, None, :] - ref[None], axis=-1)  # (n, points)
        dev[:, t] = dist.min(axis=1)
        allowed = np.where(u[None, :] <= best[:, None] + 0.1, dist, np.inf)
        best = np.maximum(best, u[np.argmin(allowed, axis=1)])
        prog[:, t] = best
    return {"dev": dev.reshape(*shape, -1), "progress": prog.reshape(*shape, -1)}


# ------------------------------------------------------------------------------- real-like clean data


def return_home_demos(
    n_demos: int = 4,
    dim: int = 6,
    seed: int = 0,
    frames: tuple[int, int] = (180, 260),
    *,
    with_command: bool = False,
) -> tuple[np.ndarray, ...]:
    """Clean arm demos that start and end at the same home pose (state: joint angles; action: velocity).

    Each demo goes home -> a reach pose (per-demo offset of ~0.05 rad per joint) -> home, with a
    per-demo pace and smooth timing, a proportional tracking operator and white command noise.
    Returns (state, action, episode_index), and with ``with_command`` the operator's noise-free command
    at each frame too (what a label should be; the same random draws either way).
    """
    rng = np.random.default_rng(seed)
    home = rng.uniform(-0.5, 0.5, dim)
    reach = home + rng.uniform(-0.8, 0.8, dim)
    xs, acts, eps, cmds = [], [], [], []
    for i in range(n_demos):
        n = int(rng.integers(frames[0], frames[1] + 1))
        target = reach + 0.05 * rng.normal(size=dim)
        u = np.arange(n + 1) / n
        s = u + rng.uniform(-0.3, 0.3) * np.sin(2 * np.pi * u) / (2 * np.pi)
        bump = np.sin(np.pi * s) ** 2  # 0 -> 1 -> 0: out and back
        ref = home + bump[:, None] * (target - home)
        v_ref = np.diff(ref, axis=0) * FPS
        x = np.empty((n, dim))
        a = np.empty((n, dim))
        c = np.empty((n, dim))
        pos = home + 0.01 * rng.normal(size=dim)
        for t in range(n):
            x[t] = pos
            c[t] = v_ref[t] + 2.0 * (ref[t] - pos)
            a[t] = c[t] + 0.01 * rng.normal(size=dim)
            pos = pos + a[t] / FPS
        xs.append(x)
        acts.append(a)
        cmds.append(c)
        eps.append(np.full(n, i))
    out = np.concatenate(xs), np.concatenate(acts), np.concatenate(eps).astype(np.int64)
    return (*out, np.concatenate(cmds)) if with_command else out


def teleop_demos(
    n_demos: int = 100,
    dim: int = 26,
    seed: int = 0,
    frames: tuple[int, int] = (120, 240),
    *,
    with_command: bool = False,
) -> tuple[np.ndarray, ...]:
    """Clean high-dimensional teleop demos with per-demo offsets and pace (a humanoid-like recording).

    The state is a ``dim``-D joint vector following a shared smooth motion plus a per-demo constant offset
    (posture) and a per-demo amplitude; the action is the next joint *target* (position control: action =
    state + velocity / fps + noise), as in many teleop datasets. Returns (state, action, episode_index),
    and with ``with_command`` the noise-free target at each frame too (the same random draws either way).
    """
    rng = np.random.default_rng(seed)
    freq = rng.uniform(0.5, 1.5, dim)
    phase0 = rng.uniform(0, 2 * np.pi, dim)
    amp = rng.uniform(0.1, 0.6, dim)
    xs, acts, eps, cmds = [], [], [], []
    for i in range(n_demos):
        n = int(rng.integers(frames[0], frames[1] + 1))
        offset = 0.08 * rng.normal(size=dim)
        scale = 1.0 + 0.1 * rng.normal()
        u = np.arange(n + 1) / n
        s = u + rng.uniform(-0.3, 0.3) * np.sin(2 * np.pi * u) / (2 * np.pi)
        ref = offset + scale * amp * np.sin(2 * np.pi * freq * s[:, None] + phase0)
        v_ref = np.diff(ref, axis=0) * FPS
        x = np.empty((n, dim))
        a = np.empty((n, dim))
        c = np.empty((n, dim))
        pos = ref[0] + 0.01 * rng.normal(size=dim)
        for t in range(n):
            x[t] = pos
            law = v_ref[t] + 3.0 * (ref[t] - pos)
            vel = law + 0.02 * rng.normal(size=dim)
            c[t] = pos + law / FPS
            a[t] = pos + vel / FPS
            pos = pos + vel / FPS
        xs.append(x)
        acts.append(a)
        cmds.append(c)
        eps.append(np.full(n, i))
    out = np.concatenate(xs), np.concatenate(acts), np.concatenate(eps).astype(np.int64)
    return (*out, np.concatenate(cmds)) if with_command else out
