"""`--policy.type=pacer_bc`: the BC baseline (Appendix A.1): the PACER MLP on raw actions, unit weights."""

from dataclasses import dataclass

from lerobot.configs import PreTrainedConfig

from .configuration_base import PacerBaseConfig


@PreTrainedConfig.register_subclass("pacer_bc")
@dataclass
class PacerBcConfig(PacerBaseConfig):
    """Same MLP and optimisation as `pacer`; loss (1/B) sum_i Huber(f(x_i) - a_i).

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
