"""Configs of the five `--policy.type`s of the plugin, and the ILEED two-stage LR scheduler.

One module, as LeRobot's own `lerobot/policies/act/configuration_act.py`: LeRobot finds the policy class
and the processor factory of a config from this module's name (`configuration_pacer` -> `modeling_pacer`,
`processor_pacer`) and the class name (`PacerBcConfig` -> `PacerBcPolicy`).

    PacerBaseConfig            MLP size, normalisation, Adam + clip (Appendix B, Table 3), features
    +-- PacerMlpConfig         + huber_delta: the weighted-Huber MLP family
    |   +-- PacerConfig        pacer        (Sec. 3.5)
    |   +-- PacerBcConfig      pacer_bc     (Appendix A.1, BC)
    |   +-- PacerWbcConfig     pacer_wbc    (Appendix A.1, Weighted-BC / Traj-BC)
    +-- PacerBcrnnConfig       pacer_bcrnn  (Appendix A.1, BC-RNN)
    +-- PacerIleedConfig       pacer_ileed  (Appendix A.1, ILEED)
"""

from dataclasses import dataclass, field

from lerobot.configs import NormalizationMode, PreTrainedConfig
from lerobot.configs.types import FeatureType
from lerobot.optim import AdamConfig, LRSchedulerConfig
from torch.optim import Optimizer
from torch.optim.lr_scheduler import LambdaLR

RECOMMENDED_BATCH_SIZE = 256
"""Recommended `--batch_size` (lerobot-train's default is 8). The paper's 8192 (Table 3) assumes large
datasets; with a few thousand frames 256 still gives tens of updates per epoch. Policies cannot set
lerobot-train's batch size, so this is documentation only."""

CORRUPTION_SOURCES = ("auto", "ground_truth", "pacer")
"""Where `pacer_wbc` takes a demo's corruption mass from (see :class:`PacerWbcConfig`)."""


@LRSchedulerConfig.register_subclass("pacer_two_stage")
@dataclass
class TwoStageSchedulerConfig(LRSchedulerConfig):
    """lr = base lr for the first `switch_step` updates, then base lr * `factor` (ILEED, Appendix B)."""

    switch_step: int = 2000
    factor: float = 0.6
    num_warmup_steps: int | None = None  # required by LRSchedulerConfig; unused

    def build(self, optimizer: Optimizer, num_training_steps: int) -> LambdaLR:
        switch, factor = self.switch_step, self.factor
        return LambdaLR(optimizer, lambda step: 1.0 if step < switch else factor)


@dataclass
class PacerBaseConfig(PreTrainedConfig):
    """State-based policy settings: MLP width, Adam 1e-3, global-norm gradient clip 1.0 (Table 3).

    Args:
        hidden_dim: width of the hidden layers.
        n_hidden_layers: Linear+ReLU layers before the output layer.
    """

    hidden_dim: int = 128
    n_hidden_layers: int = 2

    normalization_mapping: dict[str, NormalizationMode] = field(
        default_factory=lambda: {
            "STATE": NormalizationMode.MEAN_STD,
            "ENV": NormalizationMode.MEAN_STD,
            "ACTION": NormalizationMode.MEAN_STD,
        }
    )

    optimizer_lr: float = 1e-3
    optimizer_weight_decay: float = 0.0
    optimizer_grad_clip_norm: float = 1.0

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.hidden_dim <= 0 or self.n_hidden_layers <= 0:
            raise ValueError(
                f"hidden_dim and n_hidden_layers must be positive (got {self.hidden_dim}, "
                f"{self.n_hidden_layers}): pass e.g. --policy.hidden_dim=128 --policy.n_hidden_layers=2"
            )

    def get_optimizer_preset(self) -> AdamConfig:
        return AdamConfig(
            lr=self.optimizer_lr,
            weight_decay=self.optimizer_weight_decay,
            grad_clip_norm=self.optimizer_grad_clip_norm,
        )

    def get_scheduler_preset(self) -> LRSchedulerConfig | None:
        return None

    def validate_features(self) -> None:
        if not self.state_keys:
            raise ValueError(
                f"--policy.type={self.type} needs a vector observation (observation.state or "
                "observation.environment_state); image-only datasets are not supported"
            )
        if self.action_feature is None:
            raise ValueError(f"--policy.type={self.type} needs an `action` feature in the dataset")

    @property
    def state_keys(self) -> list[str]:
        """Vector observation keys fed to the network, concatenated in sorted order."""
        return sorted(
            key
            for key, ft in (self.input_features or {}).items()
            if ft.type in (FeatureType.STATE, FeatureType.ENV)
        )

    @property
    def state_dim(self) -> int:
        return sum(int(self.input_features[key].shape[-1]) for key in self.state_keys)

    @property
    def action_dim(self) -> int:
        return int(self.action_feature.shape[-1])

    @property
    def observation_delta_indices(self) -> list[int] | None:
        return None

    @property
    def action_delta_indices(self) -> list[int] | None:
        return None

    @property
    def reward_delta_indices(self) -> None:
        return None


@dataclass
class PacerMlpConfig(PacerBaseConfig):
    """The MLP family trained with a per-frame weighted Huber loss (`pacer`, `pacer_bc`, `pacer_wbc`).

    Args:
        huber_delta: transition point of the Huber loss (normalised action units).
    """

    huber_delta: float = 1.0

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.huber_delta <= 0:
            raise ValueError(
                f"huber_delta must be > 0 (got {self.huber_delta}): pass --policy.huber_delta=1.0"
            )


@PreTrainedConfig.register_subclass("pacer")
@dataclass
class PacerConfig(PacerMlpConfig):
    """`pacer`: L = (1/B) sum_i w_i * Huber(f(x_i) - y*_i) (Sec. 3.5).

    w = `pacer.weight` or 1, y* = `pacer.action` (normalised with the `action` statistics), the Huber loss
    averaged over action dimensions in normalised units.

    Args:
        use_weights: weight frames by `pacer.weight` (True, the paper) or not (False). Unset (None), the
            training dataset's curation decides (not in the paper): unit weights on labels that the repair
            replaced outright (the default curation, whose distrusted labels are already the consensus's
            corrective commands), `pacer.weight` otherwise (`--preset paper`, raw targets, no
            curation.json); see `pacer_curate.config.repaired_labels_need_weights`. The checkpoint's
            config records the resolved value.
        use_repaired_targets: regress `pacer.action` (False: the raw `action`; ablation).
    """

    use_weights: bool | None = None
    use_repaired_targets: bool = True


@PreTrainedConfig.register_subclass("pacer_bc")
@dataclass
class PacerBcConfig(PacerMlpConfig):
    """`pacer_bc`, the BC baseline (Appendix A.1): same MLP, L = (1/B) sum_i Huber(f(x_i) - a_i)."""


@PreTrainedConfig.register_subclass("pacer_wbc")
@dataclass
class PacerWbcConfig(PacerMlpConfig):
    """`pacer_wbc`, Weighted-BC (Appendix A.1): each demo i weighted by w_i = max(1 - m_i, min_demo_weight).

    The corruption mass m_i of demo i is the mean over its frames of
      - `ground_truth.corrupted` (1 = perturbed frame) with corruption_source="ground_truth", the paper's
        synthetic protocol, or
      - 1 - `pacer.weight` (PACER's trust) with corruption_source="pacer".
    "auto" uses the ground truth when the dataset has it, else `pacer.weight`.
    Loss: (1/B) sum_i w_{demo(i)} * Huber(f(x_i) - a_i) on the raw `action`.

    Args:
        corruption_source: "auto", "ground_truth" or "pacer".
        min_demo_weight: floor of the demo weight (so a fully corrupted demo is not dropped outright).
    """

    corruption_source: str = "auto"
    min_demo_weight: float = 0.02

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.corruption_source not in CORRUPTION_SOURCES:
            raise ValueError(
                f"unknown corruption_source '{self.corruption_source}': use one of {CORRUPTION_SOURCES}"
            )
        if not 0.0 <= self.min_demo_weight <= 1.0:
            raise ValueError(f"min_demo_weight must be in [0, 1] (got {self.min_demo_weight})")


@PreTrainedConfig.register_subclass("pacer_bcrnn")
@dataclass
class PacerBcrnnConfig(PacerBaseConfig):
    """`pacer_bcrnn`, BC-RNN (Appendix A.1): a GRU over windows of `sequence_length` frames, MSE loss.

    lerobot-train draws every frame as the start of a window (frames t..t+L-1, padded frames past the
    episode end are masked out), i.e. stride 1: a superset of the paper's stride-16 windows (Table 3).
    Loss per window: mean squared error over its valid frames and the action dimensions (normalised
    units); the batch loss is the mean over windows. At inference the hidden state is carried across
    `select_action` calls and cleared by `reset()`.

    Args:
        rnn_hidden_dim: GRU hidden size.
        rnn_num_layers: stacked GRU layers.
        sequence_length: training window length L.
    """

    rnn_hidden_dim: int = 128
    rnn_num_layers: int = 1
    sequence_length: int = 32

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.sequence_length < 1 or self.rnn_hidden_dim < 1 or self.rnn_num_layers < 1:
            raise ValueError(
                "sequence_length, rnn_hidden_dim and rnn_num_layers must be >= 1 "
                f"(got {self.sequence_length}, {self.rnn_hidden_dim}, {self.rnn_num_layers})"
            )

    @property
    def observation_delta_indices(self) -> list[int]:
        return list(range(self.sequence_length))

    @property
    def action_delta_indices(self) -> list[int]:
        return list(range(self.sequence_length))


@PreTrainedConfig.register_subclass("pacer_ileed")
@dataclass
class PacerIleedConfig(PacerBaseConfig):
    """`pacer_ileed`, continuous-action ILEED (Beliaev et al.; Appendix A.1, Table 3).

    A mixture of `n_components` diagonal Gaussians with per-demo, per-state expertise
    rho(s, i) = clamp(sigmoid(<f_phi(s), omega_i>), rho_min, 1), which scales the covariance, Sigma / rho^2.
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
        min_log_std, max_log_std: clamp of the mixture's log standard deviations.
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
