"""MEAT: the Mixture-of-Experts Action Chunking Transformer as a LeRobot policy plugin."""

from lerobot_meat.aloha_fast import AlohaFastEnv, FastAlohaEnv, register_gym_envs
from lerobot_meat.configuration_meat import MEATConfig
from lerobot_meat.modeling_meat import MEATPolicy, parameter_counts
from lerobot_meat.moe import FeedForward, RoutingDecision, SparseMoE
from lerobot_meat.processor_meat import make_meat_pre_post_processors

register_gym_envs()

__all__ = [
    "AlohaFastEnv",
    "FastAlohaEnv",
    "FeedForward",
    "MEATConfig",
    "MEATPolicy",
    "RoutingDecision",
    "SparseMoE",
    "make_meat_pre_post_processors",
    "parameter_counts",
]
