"""BC baseline (Appendix A.1): the PACER MLP and loss on the raw `action` with unit weights."""

from .configuration_pacer_bc import PacerBcConfig
from .weighted_mlp import WeightedMlpPolicy


class PacerBcPolicy(WeightedMlpPolicy):
    """L = (1/B) sum_i Huber(f(x_i) - a_i); works on any dataset with a vector state and an action."""

    config_class = PacerBcConfig
    name = "pacer_bc"
