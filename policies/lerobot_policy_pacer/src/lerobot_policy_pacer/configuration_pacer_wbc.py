"""`--policy.type=pacer_wbc`: Weighted-BC (Traj-BC, Appendix A.1), one scalar weight per demonstration."""

from dataclasses import dataclass

from lerobot.configs import PreTrainedConfig

from .configuration_base import PacerBaseConfig

CORRUPTION_SOURCES = ("auto", "ground_truth", "pacer")


@PreTrainedConfig.register_subclass("pacer_wbc")
@dataclass
class PacerWbcConfig(PacerBaseConfig):
    """Same MLP as `pacer` on the raw `action`, each demo i weighted by w_i = max(1 - m_i, min_demo_weight).

    The corruption mass m_i of demo i is the mean over its frames of
      - `ground_truth.corrupted` (1 = perturbed frame) with corruption_source="ground_truth", the paper's
        synthetic protocol, or
      - 1 - `pacer.weight` (PACER's trust) with corruption_source="pacer".
    "auto" uses the ground truth when the dataset has it, else `pacer.weight`.
    Loss: (1/B) sum_i w_{demo(i)} * Huber(f(x_i) - a_i).

    Args:
        huber_delta: transition point of the Huber loss (normalised action units).
        corruption_source: "auto", "ground_truth" or "pacer".
        min_demo_weight: floor of the demo weight (so a fully corrupted demo is not dropped outright).
    """

    huber_delta: float = 1.0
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
        if self.huber_delta <= 0:
            raise ValueError(
                f"huber_delta must be > 0 (got {self.huber_delta}): pass --policy.huber_delta=1.0"
            )
