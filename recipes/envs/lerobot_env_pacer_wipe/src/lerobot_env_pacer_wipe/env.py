"""Gymnasium environment: a Franka Panda wiping a circle, driven by planar EE velocity commands (Sec. 4).

Observation ``{"agent_pos": (x, y)}`` of the end-effector site (m); action (x_dot, y_dot) in m/s, turned into
joint position targets by damped-least-squares differential IK (height and orientation held). The episode
ends when the end effector has swept the demonstrated arc (``terminated``) or after ``episode_length``
control steps (``truncated``); the final ``info`` carries the Table 2 metrics (``rmse``, ``max_dev``) and
``progress``, and they are appended to ``metrics_path`` (JSON lines) when one is given.
"""

from __future__ import annotations

import json
import logging
import warnings
from pathlib import Path
from typing import Any

import gymnasium as gym
import mujoco
import numpy as np

from .ik import DiffIK
from .scene import ARM_JOINTS, EE_SITE, TABLE_TOP_Z, load_model
from .task import WipeCircle, path_metrics

logger = logging.getLogger(__name__)

Q_SEED = np.array([0.0, 0.3, 0.0, -1.6, 0.0, 0.25, 0.785])
"""Arm posture with the tool roughly pointing down over the table; seeds the IK of the rest posture."""


def _downward(xmat: np.ndarray) -> np.ndarray:
    """Quaternion of the frame whose z axis points straight down and whose x axis is closest to ``xmat``'s."""
    rot = xmat.reshape(3, 3)
    z = np.array([0.0, 0.0, -1.0])
    x = rot[:, 0] - rot[:, 0] @ z * z
    x /= np.linalg.norm(x)
    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, np.column_stack([x, np.cross(z, x), z]).ravel())
    return quat


class WipeEnv(gym.Env):
    """Franka wiping environment (state-only observation, 2-d velocity action)."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 20}

    def __init__(
        self,
        fps: int = 20,
        substeps: int = 10,
        episode_length: int = 300,
        center: tuple[float, float] = (0.5, 0.0),
        radius: float = 0.15,
        start_angle: float = -np.pi / 2,
        arc_fraction: float = 0.9,
        start_noise: float = 0.005,
        max_speed: float = 0.5,
        wipe_height: float = TABLE_TOP_Z + 0.005,
        render_mode: str | None = "rgb_array",
        width: int = 320,
        height: int = 320,
        metrics_path: str | None = None,
    ) -> None:
        if fps <= 0 or substeps <= 0 or episode_length <= 0:
            raise ValueError("fps, substeps and episode_length must be positive integers")
        cx, cy = center  # also a list or array of two numbers
        self.circle = WipeCircle((cx, cy), radius, start_angle, arc_fraction)
        self.fps, self.substeps, self.episode_length = fps, substeps, episode_length
        self.dt = 1.0 / fps
        self.start_noise, self.max_speed, self.wipe_height = start_noise, max_speed, wipe_height
        self.render_mode, self.width, self.height = render_mode, width, height
        self.metrics_path = Path(metrics_path) if metrics_path else None
        self.metadata = {**self.metadata, "render_fps": fps}
        self.xy_gain = 5.0
        """1/s: pull of the twist toward the integrated velocity command."""
        self.max_lag = 0.05
        """m: furthest the integrated command may run ahead of the end effector."""
        self.task_description = "wipe the table along the circle"

        self.model = load_model(self.circle.center, radius, self.dt / substeps, width, height)
        self.data = mujoco.MjData(self.model)
        self.ik = DiffIK(self.model, EE_SITE, ARM_JOINTS)
        self._arm_ctrl = np.array([self.model.actuator(j.replace("robot:", "")).id for j in ARM_JOINTS])
        self._ctrl_lo, self._ctrl_hi = self.model.actuator_ctrlrange[self._arm_ctrl].T
        self.data.qpos[self.ik.qadr] = Q_SEED
        mujoco.mj_forward(self.model, self.data)
        self.quat_ref = _downward(self.data.site_xmat[self.ik.site_id])
        self.q_rest = Q_SEED
        self.q_rest = self._solve(np.asarray(self.circle.center))
        """Rest posture: tool down over the circle's centre; the IK's null space pulls toward it."""
        self._q_start = self._solve(self.circle.point(start_angle))

        self.observation_space = gym.spaces.Dict(
            {"agent_pos": gym.spaces.Box(-np.inf, np.inf, shape=(2,), dtype=np.float32)}
        )
        self.action_space = gym.spaces.Box(-max_speed, max_speed, shape=(2,), dtype=np.float32)
        self._renderer: Any = None
        self._render_failed = False
        self._path: list[np.ndarray] = []
        self._q_cmd = self._q_start.copy()
        self._xy_cmd = self.circle.point(start_angle)
        self._steps = 0

    @property
    def _max_episode_steps(self) -> int:  # read by lerobot's rollout()
        return self.episode_length

    def _solve(self, xy: np.ndarray, q0: np.ndarray | None = None) -> np.ndarray:
        self.data.qpos[:] = 0.0
        self.data.qpos[self.ik.qadr] = self.q_rest if q0 is None else q0
        target = np.array([xy[0], xy[1], self.wipe_height])
        err = self.ik.solve_pose(self.data, target, self.quat_ref, self.q_rest)
        if err > 1e-3:
            raise RuntimeError(
                f"IK could not reach the start point {xy} (error {err:.4f} m): move the circle"
            )
        return self.data.qpos[self.ik.qadr].copy()

    def ee_xy(self) -> np.ndarray:
        """Current end-effector (x, y) in metres."""
        return self.data.site_xpos[self.ik.site_id][:2].copy()

    def ee_height(self) -> float:
        return float(self.data.site_xpos[self.ik.site_id][2])

    def _obs(self) -> dict[str, np.ndarray]:
        return {"agent_pos": self.ee_xy().astype(np.float32)}

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        start = self.circle.point(self.circle.start_angle) + self.np_random.normal(0, self.start_noise, 2)
        q = self._solve(start, self._q_start)
        self.data.qpos[:] = 0.0
        self.data.qvel[:] = 0.0
        self.data.qpos[self.ik.qadr] = q
        self.data.ctrl[:] = 0.0
        self.data.ctrl[self._arm_ctrl] = q
        mujoco.mj_forward(self.model, self.data)
        self._q_cmd = q.copy()
        self._xy_cmd = self.ee_xy()
        self._steps = 0
        self._path = [self.ee_xy()]
        return self._obs(), {"is_success": False}

    def step(self, action: np.ndarray):
        v = np.clip(np.asarray(action, dtype=np.float64).reshape(2), -self.max_speed, self.max_speed)
        # The commanded velocity integrates into a set point; the twist adds a proportional pull toward it
        # so that servo lag does not accumulate into a velocity error (closed-loop differential IK).
        self._xy_cmd = self._xy_cmd + v * self.dt
        lag = self._xy_cmd - self.ee_xy()
        lag_norm = np.linalg.norm(lag)
        if lag_norm > self.max_lag:  # anti wind-up: the set point never runs far ahead of the arm
            self._xy_cmd = self.ee_xy() + lag * (self.max_lag / lag_norm)
            lag = self._xy_cmd - self.ee_xy()
        twist_xy = v + self.xy_gain * lag
        dq = self.ik.joint_velocity(self.data, twist_xy, self.wipe_height, self.quat_ref, self.q_rest)
        self._q_cmd = np.clip(self._q_cmd + dq * self.dt, self._ctrl_lo, self._ctrl_hi)
        self.data.ctrl[self._arm_ctrl] = self._q_cmd
        for _ in range(self.substeps):
            mujoco.mj_step(self.model, self.data)
        mujoco.mj_forward(self.model, self.data)
        self._steps += 1
        xy = self.ee_xy()
        self._path.append(xy)
        dev = float(self.circle.radial_deviation(xy))
        terminated = bool(self._swept_total() >= self.circle.arc)
        truncated = bool(self._steps >= self.episode_length and not terminated)
        info: dict[str, Any] = {"is_success": False, "deviation": dev}
        if terminated or truncated:
            metrics = path_metrics(self.circle, np.array(self._path))
            metrics["is_success"] = bool(terminated)
            info.update(metrics)
            self._log_metrics(metrics)
        return self._obs(), -dev, terminated, truncated, info

    def _swept_total(self) -> float:
        return float(self.circle.swept_angle(np.array(self._path))[-1])

    def path(self) -> np.ndarray:
        """End-effector (x, y) path of the current episode, (T + 1, 2)."""
        return np.array(self._path)

    def _log_metrics(self, metrics: dict) -> None:
        if self.metrics_path is None:
            return
        self.metrics_path.parent.mkdir(parents=True, exist_ok=True)
        with self.metrics_path.open("a") as f:
            f.write(json.dumps({**metrics, "steps": self._steps}) + "\n")

    def render(self) -> np.ndarray:
        """RGB frame (H, W, 3) uint8 from the top camera; a 2-d drawing where no OpenGL context exists."""
        if not self._render_failed and self._renderer is None:
            try:
                self._renderer = mujoco.Renderer(self.model, self.height, self.width)
            except Exception as e:  # no EGL/OSMesa/display
                self._render_failed = True
                warnings.warn(
                    f"MuJoCo offscreen rendering unavailable ({type(e).__name__}: {e}); drawing a 2-d top "
                    "view "
                    "instead (set MUJOCO_GL=egl or osmesa for 3-d frames)",
                    stacklevel=2,
                )
        if self._renderer is not None:
            self._renderer.update_scene(self.data, camera="top")
            return self._renderer.render()
        return self._draw_top_view()

    def _draw_top_view(self) -> np.ndarray:
        img = np.full((self.height, self.width, 3), 235, dtype=np.uint8)
        scale = min(self.height, self.width) / (4 * self.circle.radius)

        def to_px(xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
            rel = (np.atleast_2d(xy) - np.asarray(self.circle.center)) * scale
            col = np.clip((self.width / 2 + rel[:, 1]).astype(int), 0, self.width - 1)
            row = np.clip((self.height / 2 - rel[:, 0]).astype(int), 0, self.height - 1)
            return row, col

        ref = self.circle.point(np.linspace(0, 2 * np.pi, 400))
        img[to_px(ref)] = (40, 160, 40)
        if self._path:
            img[to_px(np.array(self._path))] = (30, 60, 200)
            r, c = to_px(self._path[-1])
            img[max(r[0] - 2, 0) : r[0] + 3, max(c[0] - 2, 0) : c[0] + 3] = (200, 30, 30)
        return img

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
