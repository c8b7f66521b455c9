"""PACER weighted-Huber BC policy and the paper's baselines as a LeRobot policy plugin.

Importing the package (LeRobot imports distributions named `lerobot_policy_*` at start-up):

- registers the `--policy.type`s `pacer`, `pacer_bc`, `pacer_wbc`, `pacer_bcrnn`, `pacer_ileed` and the LR
  scheduler `pacer_two_stage` (:mod:`.configuration_pacer`);
- teaches `lerobot-train` `--sample_weighting.type=pacer`, PACER's per-frame weights for any policy
  (:mod:`.sample_weighting`).
"""

from . import sample_weighting
from .configuration_pacer import (
    PacerBcConfig,
    PacerBcrnnConfig,
    PacerConfig,
    PacerIleedConfig,
    PacerWbcConfig,
    TwoStageSchedulerConfig,
)
from .sample_weighting import PacerWeighter

POLICY_TYPES = ("pacer", "pacer_bc", "pacer_wbc", "pacer_bcrnn", "pacer_ileed")

sample_weighting.install()

__all__ = [
    "POLICY_TYPES",
    "PacerBcConfig",
    "PacerBcrnnConfig",
    "PacerConfig",
    "PacerIleedConfig",
    "PacerWbcConfig",
    "PacerWeighter",
    "TwoStageSchedulerConfig",
]
