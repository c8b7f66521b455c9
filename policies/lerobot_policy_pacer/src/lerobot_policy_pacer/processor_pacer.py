"""Pre/post-processors of the five policy types: LeRobot's defaults (normalise with the dataset stats).

`lerobot.policies.factory.make_pre_post_processors` looks a config's factory up by name:
`make_<type>_pre_post_processors` in the config's sibling `processor_*` module. The one factory below is
therefore bound under each type's name.
"""

from typing import Any

import torch
from lerobot.processor import PolicyAction, PolicyProcessorPipeline, make_default_pre_post_processors

from .configuration_pacer import PacerBaseConfig


def make_pacer_pre_post_processors(
    config: PacerBaseConfig,
    dataset_stats: dict[str, dict[str, torch.Tensor]] | None = None,
) -> tuple[
    PolicyProcessorPipeline[dict[str, Any], dict[str, Any]],
    PolicyProcessorPipeline[PolicyAction, PolicyAction],
]:
    """Rename -> batch -> device -> normalise; unnormalise -> cpu (as ACT)."""
    return make_default_pre_post_processors(config, dataset_stats)


make_pacer_bc_pre_post_processors = make_pacer_pre_post_processors
make_pacer_wbc_pre_post_processors = make_pacer_pre_post_processors
make_pacer_bcrnn_pre_post_processors = make_pacer_pre_post_processors
make_pacer_ileed_pre_post_processors = make_pacer_pre_post_processors
