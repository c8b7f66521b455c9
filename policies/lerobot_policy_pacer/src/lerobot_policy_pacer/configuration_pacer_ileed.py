"""`--policy.type=pacer_ileed`: continuous-action ILEED (Beliaev et al.; paper Appendix A.1, Table 3)."""

from dataclasses import dataclass

from lerobot.configs import PreTrainedConfig

from .configuration_base import PacerBaseConfig
from .schedule import TwoStageSchedulerConfig


@PreTrainedConfig.register_subclass("pacer_ileed")
@dataclass
class PacerIleedConfig(PacerBaseConfig):
    """Mixture of `n_components` diagonal Gaussians with per-demo, per-state expertise rho(s, i).

    rho(s, i) = clamp(sigmoid(<f_phi(s), omega_i>), rho_min, 1) scales the covariance, Sigma / rho^2.
    Stage 1 (`warmup_steps` updates, lr `optimizer_lr`): rho = 1, mixture NLL only.
    Stage 2 (lr `joint_lr`): NLL with rho plus `aux_weight` * Smooth-L1(g(z_t, a_t), z_{t+1}), z = f_phi(s).
    The deterministic action is the mixture mean. Per-sample loss: NLL / d_a (+ aux in stage 2).

    Args:
        n_components: mixture components M.
        embed_dim: state embedding size k of f_phi.
        rho_min: expertise floor.
        aux_weight: weight of the latent-dynamics loss.
        warmup_steps: updates with rho = 1 (paper: 80 of 240 epochs; set about steps / 3).
        joint_lr: learning rate of stage 2.
        num_demos: number of demonstration identities omega_i (set from the dataset at first training).
    """

    n_components: int = 5
    embed_dim: int = 16
    rho_min: float = 0.05
    aux_weight: float = 0.01
    warmup_steps: int = 2000
    joint_lr: float = 6e-4
    min_log_std: float = -5.0
    max_log_std: float = 2.0
    num_demos: int | None = None

    def __post_init__(self) -> None:
        super().__post_init__()
        if not 0.0 < self.rho_min <= 1.0:
            raise ValueError(f"rho_min must be in (0, 1] (got {self.rho_min})")
        if self.n_components < 1 or self.embed_dim < 1 or self.warmup_steps < 0:
            raise ValueError(
                "n_components and embed_dim must be >= 1 and warmup_steps >= 0 "
                f"(got {self.n_components}, {self.embed_dim}, {self.warmup_steps})"
            )

    def get_scheduler_preset(self) -> TwoStageSchedulerConfig:
        return TwoStageSchedulerConfig(
            switch_step=self.warmup_steps, factor=self.joint_lr / self.optimizer_lr
        )

    @property
    def observation_delta_indices(self) -> list[int]:
        """The current and the next state (for the latent-dynamics loss)."""
        return [0, 1]
