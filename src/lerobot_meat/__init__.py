"""MEAT: the Mixture-of-Experts Action Chunking Transformer as a LeRobot policy plugin.

The policy needs only torch and LeRobot. The `aloha_fast` simulation env (MuJoCo, dm_control, gym-aloha) is
imported on first use of its names, or by `import lerobot_meat.aloha_fast`, which also registers its gym
ids and the `aloha_fast` LeRobot env type. LeRobot's plugin discovery imports `lerobot_policy_meat`, which
does both.
"""

from typing import Any

from lerobot_meat.configuration_meat import MEATConfig
from lerobot_meat.modeling_meat import MEATPolicy, parameter_counts
from lerobot_meat.moe import FeedForward, RoutingDecision, SparseMoE
from lerobot_meat.processor_meat import make_meat_pre_post_processors

_ENV_NAMES = ("AlohaFastEnv", "FastAlohaEnv", "register_gym_envs")


def __getattr__(name: str) -> Any:
    if name in _ENV_NAMES:
        from lerobot_meat import aloha_fast  # noqa: PLC0415 - MuJoCo and dm_control only when asked for

        return getattr(aloha_fast, name)
    raise AttributeError(f"module 'lerobot_meat' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted({*globals(), *_ENV_NAMES})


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
