"""MuJoCo Franka wiping environment (LeRobot env plugin ``pacer_wipe``, paper Sec. 4).

Importing the package registers the gymnasium id ``lerobot_env_pacer_wipe/FrankaWipe-v0`` and the LeRobot env
type ``pacer_wipe`` (LeRobot imports distributions named ``lerobot_env_*`` on start-up).
"""

import os

if "MUJOCO_GL" not in os.environ and not os.environ.get("DISPLAY"):
    os.environ["MUJOCO_GL"] = "egl"  # headless offscreen rendering; render() falls back to a 2-d drawing

import gymnasium as gym

from .config import GYM_NAMESPACE, TASK, PacerWipeEnvConfig
from .task import WipeCircle, path_metrics

GYM_ID = f"{GYM_NAMESPACE}/{TASK}"
if GYM_ID not in gym.registry:
    gym.register(id=GYM_ID, entry_point="lerobot_env_pacer_wipe.env:WipeEnv")

__all__ = ["GYM_ID", "PacerWipeEnvConfig", "WipeCircle", "path_metrics"]
