"""Pre/post-processing for MEAT: exactly ACT's pipelines (normalization, batching, device placement)."""

from typing import Any

import torch
from lerobot.policies.act.processor_act import make_act_pre_post_processors
from lerobot.processor import PolicyAction, PolicyProcessorPipeline

from lerobot_meat.configuration_meat import MEATConfig


def make_meat_pre_post_processors(
    config: MEATConfig,
    dataset_stats: dict[str, dict[str, torch.Tensor]] | None = None,
) -> tuple[
    PolicyProcessorPipeline[dict[str, Any], dict[str, Any]],
    PolicyProcessorPipeline[PolicyAction, PolicyAction],
]:
    """ACT's processors; LeRobot finds this function by name (`make_<type>_pre_post_processors`)."""
    return make_act_pre_post_processors(config, dataset_stats=dataset_stats)
