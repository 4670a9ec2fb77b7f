"""`lerobot-meat-policy-server`: LeRobot 0.4's own async-inference policy server, serving MEAT.

LeRobot 0.4's `lerobot.async_inference.policy_server` refuses every policy type outside its hard-coded
`SUPPORTED_POLICIES` and never loads plugins (its robot client does). This entry point registers the
installed plugins, admits `meat` into that list, and runs LeRobot's `serve` with LeRobot's own flags
(`--host`, `--port`, `--fps`, `--inference_latency`, `--obs_queue_timeout`); the robot side is LeRobot's
`python -m lerobot.async_inference.robot_client --policy_type=meat ...`. LeRobot 0.7 replaced that server
with `lerobot-policy-server`, which loads plugins itself: there this command says so and exits 2.
"""

import sys

POLICY_TYPE = "meat"
LEROBOT_0_7_WAY = (
    "this LeRobot has no lerobot.async_inference (LeRobot 0.7 replaced it): serve MEAT with LeRobot's own "
    "lerobot-policy-server, which loads plugins, and drive the robot with lerobot-rollout "
    "--inference.type=remote (docs/real_robot.md)"
)


def admit_meat() -> object:
    """Register the plugins and add MEAT to LeRobot 0.4's supported policies; LeRobot's server module."""
    from lerobot.async_inference import policy_server  # noqa: PLC0415 - LeRobot 0.4 only
    from lerobot.utils.import_utils import register_third_party_plugins  # noqa: PLC0415

    register_third_party_plugins()
    # The server module holds the same list object as its constants module: one in-place append admits MEAT.
    if POLICY_TYPE not in policy_server.SUPPORTED_POLICIES:
        policy_server.SUPPORTED_POLICIES.append(POLICY_TYPE)
    return policy_server


def main() -> None:
    try:
        policy_server = admit_meat()
    except ModuleNotFoundError as error:
        if not (error.name or "").startswith("lerobot.async_inference"):
            raise
        print(f"lerobot-meat-policy-server: {LEROBOT_0_7_WAY}", file=sys.stderr)
        raise SystemExit(2) from None
    try:
        policy_server.serve()
    except KeyboardInterrupt:  # LeRobot's server runs until it is stopped: Ctrl-C is its normal end
        print("lerobot-meat-policy-server: stopped", file=sys.stderr)
        raise SystemExit(130) from None


if __name__ == "__main__":
    main()
