"""`--policy.type=pacer`: weighted Huber behavioural cloning on the repaired targets (paper Sec. 3.5)."""

from dataclasses import dataclass

from lerobot.configs import PreTrainedConfig

from .configuration_base import PacerBaseConfig


@PreTrainedConfig.register_subclass("pacer")
@dataclass
class PacerConfig(PacerBaseConfig):
    """MLP f(x) trained with L = (1/B) sum_i w_i * Huber(f(x_i) - y*_i) (Sec. 3.5).

    w = `pacer.weight`, y* = `pacer.action` (normalised with the `action` statistics), the Huber loss
    averaged over action dimensions in normalised units.

    Args:
        huber_delta: transition point of the Huber loss (normalised action units).
        use_weights: weight frames by `pacer.weight` (False: unit weights; ablation).
        use_repaired_targets: regress `pacer.action` (False: the raw `action`; ablation).
    """

    huber_delta: float = 1.0
    use_weights: bool = True
    use_repaired_targets: bool = True

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.huber_delta <= 0:
            raise ValueError(
                f"huber_delta must be > 0 (got {self.huber_delta}): pass --policy.huber_delta=1.0"
            )
