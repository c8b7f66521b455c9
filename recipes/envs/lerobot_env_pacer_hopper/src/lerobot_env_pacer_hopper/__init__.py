"""Hopper-v4 environment with test-time perturbations (LeRobot env plugin `pacer_hopper`, paper Sec. 4)."""

import os

os.environ.setdefault("MUJOCO_GL", "egl")  # headless offscreen rendering for lerobot-eval's videos

from .config import PacerHopperEnvConfig  # noqa: E402  (registers --env.type=pacer_hopper)
from .env import GYM_ID, PacerHopperEnv, register  # noqa: E402
from .perturbation import ActionPerturber, PerturbationSpec  # noqa: E402

register()

__all__ = [
    "GYM_ID",
    "ActionPerturber",
    "PacerHopperEnv",
    "PacerHopperEnvConfig",
    "PerturbationSpec",
    "register",
]
