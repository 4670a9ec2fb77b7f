"""Entry point for LeRobot's plugin discovery (it imports distributions named `lerobot_policy_*`).

Registers the "meat" policy type and the "aloha_fast" env type (with its gym ids).
"""

import lerobot_meat  # noqa: F401
import lerobot_meat.aloha_fast  # noqa: F401
