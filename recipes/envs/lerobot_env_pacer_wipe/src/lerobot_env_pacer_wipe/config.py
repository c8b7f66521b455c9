"""LeRobot env config ``pacer_wipe``: ``lerobot-eval --env.type=pacer_wipe`` rolls out the wiping task."""

from __future__ import annotations

from dataclasses import dataclass, field

from lerobot.configs import FeatureType, PolicyFeature
from lerobot.envs.configs import EnvConfig
from lerobot.utils.constants import ACTION, OBS_STATE

GYM_NAMESPACE = "lerobot_env_pacer_wipe"
TASK = "FrankaWipe-v0"


@EnvConfig.register_subclass("pacer_wipe")
@dataclass
class PacerWipeEnvConfig(EnvConfig):
    """Franka wiping (paper Sec. 4): state = EE (x, y), action = EE velocity (x_dot, y_dot).

    ``lerobot-eval`` reports ``pc_success`` (arc completed) and ``avg_sum_reward`` (minus the summed radial
    deviation); the Table 2 metrics (RMSE, MaxDev, progress) of every episode are written as JSON lines to
    ``metrics_path`` when it is set (e.g. ``--env.metrics_path=outputs/eval/metrics.jsonl``).
    """

    task: str | None = TASK
    fps: int = 20
    episode_length: int = 300
    """Control steps before truncation (15 s at 20 Hz; demonstrations last 6.5-9.5 s)."""
    start_noise: float = 0.005
    """Std (m) of the start position around the circle's start point (the demos' start distribution)."""
    arc_fraction: float = 0.9
    """Share of the circle a demonstration sweeps (the episode ends when it is swept): 0.9 = the open arc of
    the recipe's main table, 1.0 = the full circle (``--env.arc_fraction=1.0``)."""
    metrics_path: str | None = None
    render_mode: str = "rgb_array"
    features: dict[str, PolicyFeature] = field(
        default_factory=lambda: {
            ACTION: PolicyFeature(type=FeatureType.ACTION, shape=(2,)),
            "agent_pos": PolicyFeature(type=FeatureType.STATE, shape=(2,)),
        }
    )
    features_map: dict[str, str] = field(default_factory=lambda: {ACTION: ACTION, "agent_pos": OBS_STATE})

    @property
    def package_name(self) -> str:
        return GYM_NAMESPACE

    @property
    def gym_kwargs(self) -> dict:
        return {
            "fps": self.fps,
            "episode_length": self.episode_length,
            "start_noise": self.start_noise,
            "arc_fraction": self.arc_fraction,
            "metrics_path": self.metrics_path,
            "render_mode": self.render_mode,
        }
