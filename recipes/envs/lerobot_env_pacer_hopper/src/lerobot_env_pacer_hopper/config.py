"""LeRobot env config `pacer_hopper`: `lerobot-eval --env.type=pacer_hopper [--env.setting=perturbed]`."""

from __future__ import annotations

from dataclasses import dataclass, field

import gymnasium as gym
from lerobot.configs import FeatureType, PolicyFeature
from lerobot.envs.configs import EnvConfig
from lerobot.envs.utils import freeze_after_episode_end
from lerobot.utils.constants import ACTION, OBS_STATE

from .env import GYM_ID, register
from .perturbation import PerturbationSpec

SETTINGS = ("clean", "perturbed")
PAPER_PERTURBATION = PerturbationSpec()
"""The test-time perturbation of the paper's "perturbed" setting: the defaults of the `perturb_*` options."""


@EnvConfig.register_subclass("pacer_hopper")
@dataclass
class PacerHopperEnvConfig(EnvConfig):
    """Hopper-v4 in the paper's two evaluation settings (Sec. 4, Table 1).

    setting="clean": the policy's actions are executed as they are. setting="perturbed": test-time action
    perturbations (see `perturbation.py`): on average `perturb_rate` segments per 1000 steps, each
    `perturb_min_len`..`perturb_max_len` steps long, adding a constant offset of `perturb_magnitude_lo`..`_hi`
    (random sign) to 1..`perturb_max_joints` joints.
    """

    task: str | None = "Hopper-v4"
    fps: int = 125
    episode_length: int = 1000
    setting: str = "clean"
    perturb_rate: float = PAPER_PERTURBATION.rate
    perturb_min_len: int = PAPER_PERTURBATION.min_len
    perturb_max_len: int = PAPER_PERTURBATION.max_len
    perturb_magnitude_lo: float = PAPER_PERTURBATION.magnitude[0]
    perturb_magnitude_hi: float = PAPER_PERTURBATION.magnitude[1]
    perturb_max_joints: int = PAPER_PERTURBATION.max_joints
    render_size: int = 96
    features: dict[str, PolicyFeature] = field(
        default_factory=lambda: {
            ACTION: PolicyFeature(type=FeatureType.ACTION, shape=(3,)),
            "agent_pos": PolicyFeature(type=FeatureType.STATE, shape=(11,)),
        }
    )
    features_map: dict[str, str] = field(default_factory=lambda: {ACTION: ACTION, "agent_pos": OBS_STATE})

    def __post_init__(self) -> None:
        if self.setting not in SETTINGS:
            raise ValueError(f"--env.setting={self.setting!r} is not known: use one of {', '.join(SETTINGS)}")

    @property
    def perturbation(self) -> PerturbationSpec | None:
        if self.setting == "clean":
            return None
        return PerturbationSpec(
            rate=self.perturb_rate,
            min_len=self.perturb_min_len,
            max_len=self.perturb_max_len,
            magnitude=(self.perturb_magnitude_lo, self.perturb_magnitude_hi),
            max_joints=self.perturb_max_joints,
        )

    @property
    def gym_kwargs(self) -> dict:
        return {
            "task": self.task,
            "episode_length": self.episode_length,
            "perturbation": self.perturbation,
            "render_size": self.render_size,
        }

    def create_envs(
        self, n_envs: int, use_async_envs: bool = False
    ) -> dict[str, dict[int, gym.vector.VectorEnv]]:
        """One vector env of `n_envs` copies; finished sub-envs freeze until the next rollout."""
        register()
        kwargs = self.gym_kwargs

        def make_one() -> gym.Env:
            return gym.make(GYM_ID, disable_env_checker=self.disable_env_checker, **kwargs)

        fns = [freeze_after_episode_end(make_one) for _ in range(n_envs)]
        autoreset_mode = gym.vector.AutoresetMode.SAME_STEP
        vec: gym.vector.VectorEnv
        if use_async_envs and n_envs > 1:
            vec = gym.vector.AsyncVectorEnv(fns, autoreset_mode=autoreset_mode, context="forkserver")
        else:
            vec = gym.vector.SyncVectorEnv(fns, autoreset_mode=autoreset_mode)
        return {self.type: {0: vec}}
