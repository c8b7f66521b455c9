"""Scripted wiping operator and the LeRobot dataset of its demonstrations (paper Sec. 4, Fig. 1).

Each demonstration starts at the circle's start point (plus the env's start noise) and follows a time-indexed
reference around ``arc_fraction`` of the circle (0.9: the open arc; 1.0: the full circle of the paper's
Fig. 1). Pace varies per demo (a duration drawn from ``duration_range`` and a smooth monotone time warp) and
the command carries small white noise. Perturbations are short segments at random phases where a constant
biased velocity (random direction, ``perturb_magnitude`` m/s) is added to the command; the frames they cover
are marked in ``ground_truth.corrupted``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from lerobot_env_pacer_wipe.env import WipeEnv

TASK_TEXT = "wipe the table along the circle"


@dataclass
class DemoConfig:
    """Options of the demonstration generator (defaults: the low-data setting of the recipe)."""

    n_demos: int = 10
    perturb_rate: float = 2.0
    """Perturbed segments per demonstration (the integer part always, the fraction with that probability)."""
    perturb_magnitude: float = 0.15
    """Speed (m/s) of the bias added to the commanded velocity during a segment (nominal pace ~0.1 m/s)."""
    perturb_length: int = 12
    """Frames per perturbed segment (0.6 s at 20 Hz)."""
    perturb_direction: str = "random"
    """Direction of a segment's bias: ``random`` (uniform angle per segment) or ``outward`` (radially away
    from the circle's centre at the segment's start: a consistent slip that averaging over demos keeps)."""
    duration_range: tuple[float, float] = (6.5, 9.5)
    """Seconds per demonstration, drawn uniformly (pace variability)."""
    warp: float = 0.5
    """Maximum strength of the time warp s(u) = u + e sin(2 pi k u) / (2 pi k), |e| <= warp < 1."""
    noise: float = 0.004
    """Std (m/s) of the white noise on the command."""
    feedback_gain: float = 2.0
    """1/s: the operator's pull back toward the reference point."""
    arc_fraction: float = 0.9
    """Share of the circle each demo sweeps: 0.9 keeps start and end apart (the open arc), 1.0 is the full
    circle (start = end). Only the reference's arc changes; the random stream is the same."""
    seed: int = 0

    def __post_init__(self) -> None:
        checks = [
            (self.n_demos >= 2, "n_demos must be >= 2 (leave-one-out needs other demos)"),
            (self.perturb_rate >= 0, "perturb_rate must be >= 0"),
            (self.perturb_magnitude >= 0, "perturb_magnitude must be >= 0"),
            (self.perturb_length >= 1, "perturb_length must be >= 1 frame"),
            (0 < self.duration_range[0] <= self.duration_range[1], "duration_range must be 0 < lo <= hi"),
            (0 <= self.warp < 1, "warp must be in [0, 1) to keep the time warp monotone"),
            (self.perturb_direction in ("random", "outward"), "perturb_direction must be random|outward"),
            (0 < self.arc_fraction <= 1, "arc_fraction must be in (0, 1] (1 = the full circle)"),
        ]
        for ok, message in checks:
            if not ok:
                raise ValueError(f"invalid DemoConfig: {message}")


@dataclass
class Demos:
    """Frames of all demonstrations, concatenated (N rows)."""

    state: np.ndarray  # (N, 2) EE (x, y), m
    action: np.ndarray  # (N, 2) commanded EE velocity, m/s (perturbation included)
    clean_action: np.ndarray  # (N, 2) the same command without the perturbation
    corrupted: np.ndarray  # (N,) bool: a perturbation was added on this frame
    episode_index: np.ndarray  # (N,) int
    frame_index: np.ndarray  # (N,) int
    fps: int
    config: DemoConfig = field(repr=False)

    def episodes(self) -> list[np.ndarray]:
        return [np.flatnonzero(self.episode_index == e) for e in np.unique(self.episode_index)]


def _warp(u: np.ndarray, strength: float, k: int) -> np.ndarray:
    return u + strength * np.sin(2 * np.pi * k * u) / (2 * np.pi * k)


def _segments(rng: np.random.Generator, n_frames: int, cfg: DemoConfig) -> np.ndarray:
    """Boolean mask of perturbed frames: non-overlapping segments starting in the 5-90% span of the demo."""
    n_seg = int(cfg.perturb_rate) + int(rng.random() < cfg.perturb_rate % 1)
    mask = np.zeros(n_frames, dtype=bool)
    lo, hi = int(0.05 * n_frames), int(0.9 * n_frames) - cfg.perturb_length
    for _ in range(n_seg):
        for _attempt in range(50):
            start = int(rng.integers(lo, max(hi, lo + 1)))
            span = slice(max(start - 4, 0), start + cfg.perturb_length + 4)  # keep segments apart
            if not mask[span].any():
                mask[start : start + cfg.perturb_length] = True
                break
    return mask


def generate_demos(cfg: DemoConfig | None = None, env: WipeEnv | None = None) -> Demos:
    """Run the scripted operator in the MuJoCo env (default: one sweeping ``cfg.arc_fraction``)."""
    cfg = cfg or DemoConfig()
    env = env or WipeEnv(arc_fraction=cfg.arc_fraction)
    rng = np.random.default_rng(cfg.seed)
    circle, fps = env.circle, env.fps
    rows: dict[str, list] = {k: [] for k in ("state", "action", "clean", "corrupted", "episode", "frame")}
    for ep in range(cfg.n_demos):
        duration = rng.uniform(*cfg.duration_range)
        n_frames = int(round(duration * fps))
        strength, k = rng.uniform(-cfg.warp, cfg.warp), int(rng.integers(1, 3))
        mask = _segments(rng, n_frames, cfg)
        u = np.arange(n_frames + 1) / n_frames
        theta = circle.start_angle + circle.arc * _warp(u, strength, k)
        bias = np.zeros((n_frames, 2))
        run_starts = np.flatnonzero(mask & ~np.r_[False, mask[:-1]])
        for s in run_starts:
            angle = rng.uniform(0, 2 * np.pi)  # drawn in both modes: the random stream stays the same
            if cfg.perturb_direction == "outward":
                angle = theta[s]
            run = slice(s, s + cfg.perturb_length)
            bias[run] = cfg.perturb_magnitude * np.array([np.cos(angle), np.sin(angle)])
        ref = circle.point(theta)
        obs, _ = env.reset(seed=int(rng.integers(2**31)))
        for t in range(n_frames):
            xy = obs["agent_pos"].astype(np.float64)
            feedforward = (ref[t + 1] - ref[t]) * fps
            clean = feedforward + cfg.feedback_gain * (ref[t] - xy) + rng.normal(0, cfg.noise, 2)
            action = clean + bias[t]
            rows["state"].append(xy)
            rows["action"].append(action)
            rows["clean"].append(clean)
            rows["corrupted"].append(bool(mask[t]))
            rows["episode"].append(ep)
            rows["frame"].append(t)
            obs, _, terminated, truncated, _ = env.step(action)
            if terminated or truncated:
                break
    return Demos(
        state=np.asarray(rows["state"], dtype=np.float32),
        action=np.asarray(rows["action"], dtype=np.float32),
        clean_action=np.asarray(rows["clean"], dtype=np.float32),
        corrupted=np.asarray(rows["corrupted"], dtype=bool),
        episode_index=np.asarray(rows["episode"], dtype=np.int64),
        frame_index=np.asarray(rows["frame"], dtype=np.int64),
        fps=fps,
        config=cfg,
    )


FEATURES = {
    "observation.state": {"dtype": "float32", "shape": (2,), "names": ["ee_x", "ee_y"]},
    "action": {"dtype": "float32", "shape": (2,), "names": ["ee_x_dot", "ee_y_dot"]},
    "ground_truth.corrupted": {"dtype": "float32", "shape": (1,), "names": None},
}


def write_dataset(demos: Demos, root: Path, repo_id: str = "local/pacer_franka_wipe"):
    """Write the demonstrations as a LeRobot v3.0 dataset at ``root`` (which must not exist yet)."""
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    root = Path(root)
    if root.exists():
        raise FileExistsError(f"{root} already exists: remove it or choose another output folder")
    dataset = LeRobotDataset.create(
        repo_id=repo_id, fps=demos.fps, features=FEATURES, root=root, use_videos=False
    )
    for rows in demos.episodes():
        for i in rows:
            dataset.add_frame(
                {
                    "observation.state": demos.state[i],
                    "action": demos.action[i],
                    "ground_truth.corrupted": np.array([float(demos.corrupted[i])], dtype=np.float32),
                    "task": TASK_TEXT,
                }
            )
        dataset.save_episode()
    dataset.finalize()
    return dataset
