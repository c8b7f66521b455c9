"""Pre/post-processors of `--policy.type=pacer_bcrnn`: LeRobot's defaults (dataset-stats normalisation)."""

from typing import Any

import torch
from lerobot.processor import PolicyAction, PolicyProcessorPipeline, make_default_pre_post_processors

from .configuration_pacer_bcrnn import PacerBcrnnConfig


def make_pacer_bcrnn_pre_post_processors(
    config: PacerBcrnnConfig,
    dataset_stats: dict[str, dict[str, torch.Tensor]] | None = None,
) -> tuple[
    PolicyProcessorPipeline[dict[str, Any], dict[str, Any]],
    PolicyProcessorPipeline[PolicyAction, PolicyAction],
]:
    """Rename -> batch -> device -> normalise; unnormalise -> cpu (as ACT)."""
    return make_default_pre_post_processors(config, dataset_stats)
