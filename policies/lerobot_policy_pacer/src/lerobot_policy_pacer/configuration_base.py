"""Settings shared by every policy type of the plugin (paper Appendix B, Table 3)."""

from dataclasses import dataclass, field

from lerobot.configs import NormalizationMode, PreTrainedConfig
from lerobot.configs.types import FeatureType
from lerobot.optim import AdamConfig

# Recommended `--batch_size` for these policies (lerobot-train's own default is 8). The paper's 8192
# (Table 3) assumes large datasets; with a few thousand frames a batch of 256 still gives tens of
# updates per epoch. Policies cannot set lerobot-train's batch size, so this is documentation only.
RECOMMENDED_BATCH_SIZE = 256


@dataclass
class PacerBaseConfig(PreTrainedConfig):
    """State-based policy settings: MLP width, Adam 1e-3, global-norm gradient clip 1.0 (Table 3)."""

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

    def get_scheduler_preset(self) -> None:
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
