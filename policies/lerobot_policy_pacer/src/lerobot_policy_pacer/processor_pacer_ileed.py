"""Pre/post-processors of `--policy.type=pacer_ileed`: LeRobot's defaults (dataset-stats normalisation)."""

from typing import Any

import torch
from lerobot.processor import PolicyAction, PolicyProcessorPipeline, make_default_pre_post_processors

from .configuration_pacer_ileed import PacerIleedConfig


def make_pacer_ileed_pre_post_processors(
    config: PacerIleedConfig,
    dataset_stats: dict[str, dict[str, torch.Tensor]] | None = None,
) -> tuple[
    PolicyProcessorPipeline[dict[str, Any], dict[str, Any]],
    PolicyProcessorPipeline[PolicyAction, PolicyAction],
]:
    """Rename -> batch -> device -> normalise; unnormalise -> cpu (as ACT)."""
    return make_default_pre_post_processors(config, dataset_stats)
