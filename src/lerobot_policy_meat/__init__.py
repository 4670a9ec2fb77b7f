"""Entry point for LeRobot's plugin discovery (it imports distributions named `lerobot_policy_*`).

Registers the "meat" policy type and the light env configs (`--env.type=aloha_fast`); no simulator is
imported until an env is made.
"""

import lerobot_meat  # noqa: F401
import lerobot_meat.envs.configs  # noqa: F401
