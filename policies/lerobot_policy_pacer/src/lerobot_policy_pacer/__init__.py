"""PACER weighted-Huber BC policy and the paper's baselines as a LeRobot policy plugin.

Importing the package registers the `--policy.type`s `pacer`, `pacer_bc`, `pacer_wbc`, `pacer_bcrnn`
and `pacer_ileed` (LeRobot imports distributions named `lerobot_policy_*` at start-up).
"""

from .configuration_pacer import PacerConfig
from .configuration_pacer_bc import PacerBcConfig
from .configuration_pacer_bcrnn import PacerBcrnnConfig
from .configuration_pacer_ileed import PacerIleedConfig
from .configuration_pacer_wbc import PacerWbcConfig
from .schedule import TwoStageSchedulerConfig

POLICY_TYPES = ("pacer", "pacer_bc", "pacer_wbc", "pacer_bcrnn", "pacer_ileed")

__all__ = [
    "POLICY_TYPES",
    "PacerBcConfig",
    "PacerBcrnnConfig",
    "PacerConfig",
    "PacerIleedConfig",
    "PacerWbcConfig",
    "TwoStageSchedulerConfig",
]
