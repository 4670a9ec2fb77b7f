"""Entry point for LeRobot's plugin discovery (it imports distributions named `lerobot_policy_*`).

Registers the "meat" policy type, the light env configs (`--env.type=aloha_fast`) and the Lite 6 robot and
teleoperator configs (`--robot.type=lite6_follower`, `--teleop.type=lite6_leader`, cameras `type: lite6_sim`);
no simulator or robot SDK is imported until an env is made or a device connects.
"""

import lerobot_meat.envs.configs  # noqa: F401
import lerobot_meat.robots.lite6_follower.config_lite6_follower  # noqa: F401
import lerobot_meat.teleoperators.lite6_leader.config_lite6_leader  # noqa: F401
from lerobot_meat import MEATPolicy
from lerobot_meat.model_card import install_meat_model_card

# `lerobot-train` holds LeRobot 0.7's publishing module when it imports plugins: MEAT's card from the start.
install_meat_model_card(MEATPolicy)
