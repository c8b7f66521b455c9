"""Hopper-v4 for LeRobot: dict observations, optional test-time action perturbations (paper Sec. 4)."""

from __future__ import annotations

from typing import Any, cast

import gymnasium as gym
import numpy as np
from gymnasium.envs.registration import EnvCreator

from .perturbation import ActionPerturber, PerturbationSpec

GYM_ID = "lerobot_env_pacer_hopper/Hopper-v4"
TASK = "hop forward as fast as possible without falling"
PERTURB_SEED_SALT = 7_919  # decorrelates the perturbation stream from the simulator's reset noise


class PacerHopperEnv(gym.Env):
    """Hopper-v4 with observations `{"agent_pos": (11,)}` (LeRobot maps it to `observation.state`).

    With `perturbation` set, every executed action passes through an `ActionPerturber` whose random stream
    is seeded from the reset seed, so a (policy, seed) pair always meets the same perturbation schedule.
    `info["perturbed"]` flags perturbed steps and `info["executed_action"]` holds the action that reached
    the simulator.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 125}
    action_space: gym.spaces.Box

    def __init__(
        self,
        task: str = "Hopper-v4",
        episode_length: int = 1000,
        perturbation: PerturbationSpec | None = None,
        render_mode: str | None = "rgb_array",
        render_size: int = 96,
    ) -> None:
        kwargs: dict[str, Any] = {"max_episode_steps": episode_length}
        if render_mode is not None:
            kwargs.update(render_mode=render_mode, width=render_size, height=render_size)
        from gymnasium.envs.mujoco import MujocoEnv  # imported by gym.make of a MuJoCo task anyway

        self._env = gym.make(task, **kwargs)
        simulator = self._env.unwrapped
        action_space = self._env.action_space
        if not isinstance(simulator, MujocoEnv) or not isinstance(action_space, gym.spaces.Box):
            raise TypeError(f"task {task!r} is not a MuJoCo environment with a continuous (Box) action space")
        self._max_episode_steps = episode_length
        self.render_mode = render_mode
        self._render_size = render_size
        self._render_failed = False
        inner = self._env.observation_space
        self.observation_space = gym.spaces.Dict({"agent_pos": inner})
        self.action_space = action_space
        self.metadata = {**self.metadata, "render_fps": int(round(1.0 / simulator.dt))}
        self.task = TASK
        self.task_description = TASK
        self.perturber = (
            None
            if perturbation is None
            else ActionPerturber(perturbation, self.action_space.low, self.action_space.high)
        )

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        obs, info = self._env.reset(seed=seed)
        if self.perturber is not None:
            stream = [seed, PERTURB_SEED_SALT] if seed is not None else self.np_random.integers(2**31, size=2)
            self.perturber.reset(np.random.default_rng(stream))
        return {"agent_pos": obs.astype(np.float32)}, info

    def step(self, action: np.ndarray):
        action = np.clip(np.asarray(action, dtype=np.float64), self.action_space.low, self.action_space.high)
        perturbed = False
        if self.perturber is not None:
            action, perturbed = self.perturber.apply(action)
        obs, reward, terminated, truncated, info = self._env.step(action)
        # success = survived to the time limit without falling (Hopper has no other notion of success)
        success = bool(truncated and not terminated)
        info = {
            **info,
            "perturbed": perturbed,
            "executed_action": action.astype(np.float32),
            "is_success": success,
        }
        return {"agent_pos": obs.astype(np.float32)}, float(reward), terminated, truncated, info

    def render(self) -> np.ndarray:
        """RGB frame from MuJoCo; a blank frame where offscreen rendering fails (needs MUJOCO_GL=egl)."""
        if self.render_mode is not None and not self._render_failed:
            try:
                frame = self._env.render()
            except Exception:  # noqa: BLE001 - no GL context on a headless box: keep evaluating, without video
                self._render_failed = True
            else:
                if not isinstance(frame, np.ndarray):
                    raise TypeError(
                        f"render_mode={self.render_mode!r} renders {type(frame).__name__}, not a frame"
                    )
                return frame
        return np.zeros((self._render_size, self._render_size, 3), dtype=np.uint8)

    def close(self) -> None:
        self._env.close()


def register() -> None:
    """Register `GYM_ID` with gymnasium (idempotent)."""
    if GYM_ID not in gym.registry:
        # cast: gymnasium types `entry_point` as a `**kwargs`-only callable, which no env class with named
        # parameters matches (an env class is the documented entry point)
        gym.register(id=GYM_ID, entry_point=cast(EnvCreator, PacerHopperEnv))
