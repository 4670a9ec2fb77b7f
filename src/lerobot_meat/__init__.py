"""MEAT: the Mixture-of-Experts Action Chunking Transformer as a LeRobot policy plugin.

The policy core (`configuration_meat`, `modeling_meat`, `processor_meat`, `moe`, `routing_health`,
`model_card`, `checkpoints`, `compat`) needs only torch and LeRobot and imports nothing else of this package.
The lab around it lives in subpackages: `envs` (env configs and simulators), `datasets` (scripted
demonstrations), `evaluation` (stage-wise success), `routing` (routing statistics), `experiments` (plans and
runs), `bench` (speed and cost). The light lab names below (task registry, observation spec, env config) are
imported on first use; simulators are imported from their own modules (`lerobot_meat.envs.aloha_fast`), so
`from lerobot_meat import *` loads none.
"""

import sys
from importlib import import_module
from typing import Any

from lerobot_meat.checkpoints import CheckpointError
from lerobot_meat.configuration_meat import MEATConfig
from lerobot_meat.model_card import parameter_counts
from lerobot_meat.modeling_meat import MEATPolicy
from lerobot_meat.moe import FeedForward, RoutingDecision, SparseMoE
from lerobot_meat.processor_meat import make_meat_pre_post_processors

# LeRobot 0.7 makes envs in worker processes from a gym id alone, importing the id's namespace (this package)
# to register it (compat, item 14). Without gymnasium loaded no env is about to be made: nothing registers.
if "gymnasium" in sys.modules:
    from lerobot_meat.envs.configs import register_gym_envs

    register_gym_envs()

# Lab names re-exported lazily: name -> the module that defines it.
_LAZY_NAMES = {
    "AlohaFastEnvConfig": "lerobot_meat.envs.configs",
    "ObservationSpec": "lerobot_meat.observation",
    "TASKS": "lerobot_meat.tasks",
    "TaskSpec": "lerobot_meat.tasks",
}


def __getattr__(name: str) -> Any:
    if name in _LAZY_NAMES:
        return getattr(import_module(_LAZY_NAMES[name]), name)
    raise AttributeError(f"module 'lerobot_meat' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted({*globals(), *_LAZY_NAMES})


__all__ = [
    "AlohaFastEnvConfig",
    "CheckpointError",
    "FeedForward",
    "MEATConfig",
    "MEATPolicy",
    "ObservationSpec",
    "RoutingDecision",
    "SparseMoE",
    "TASKS",
    "TaskSpec",
    "make_meat_pre_post_processors",
    "parameter_counts",
]
