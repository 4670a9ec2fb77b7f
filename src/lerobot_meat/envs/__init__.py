"""The lab's simulated envs for `lerobot-eval --env.type=...`.

`configs` holds the light LeRobot `EnvConfig` classes (imported by the plugin); each simulator lives in its
own module (`aloha_fast`: gym-aloha's ALOHA tasks), imported only when one of its envs is made.
"""
