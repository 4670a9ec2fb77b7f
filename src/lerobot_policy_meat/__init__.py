"""Entry point for LeRobot's plugin discovery (it imports distributions named `lerobot_policy_*`)."""

import lerobot_meat  # noqa: F401  (registers the "meat" policy)
