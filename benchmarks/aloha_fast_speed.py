"""Steps per second of gym-aloha vs aloha_fast, one process, the same seed and actions.

    MUJOCO_GL=egl .venv/bin/python benchmarks/aloha_fast_speed.py --steps=100

Also checks that aloha_fast's top-camera frames equal gym-aloha's at 480x640 (shadows on).
"""

import json
import sys
import time
from dataclasses import dataclass

import gym_aloha  # noqa: F401
import gymnasium as gym
import numpy as np

import lerobot_meat.envs.aloha_fast  # noqa: F401  (registers the lerobot_meat/ gym ids)
from lerobot_meat.command_line import Command


@dataclass
class AlohaSpeedConfig:
    steps: int = 100  # env steps per variant, the same actions for all
    seed: int = 0  # the reset seed

    def __post_init__(self) -> None:
        if self.steps < 1:
            raise ValueError(f"--steps must be at least 1, got {self.steps}")


def steps_per_second(env: gym.Env, actions: np.ndarray, seed: int) -> tuple[float, list[np.ndarray]]:
    env.reset(seed=seed)
    frames = []
    start = time.perf_counter()
    for action in actions:
        observation = env.step(action)[0]
        frames.append(observation.get("pixels", {}).get("top"))
    return len(actions) / (time.perf_counter() - start), frames


def compare(config: AlohaSpeedConfig) -> None:
    reference = gym.make("gym_aloha/AlohaTransferCube-v0", obs_type="pixels_agent_pos")
    start_pos = reference.reset(seed=config.seed)[0]["agent_pos"]
    rng = np.random.default_rng(0)
    actions = (start_pos + rng.normal(0, 0.02, (config.steps, 14))).astype(np.float32)
    variants = {
        "gym-aloha (3 cameras rendered, 480x640)": reference,
        "aloha_fast top 480x640": gym.make("lerobot_meat/AlohaTransferCube-v0"),
        "aloha_fast top 480x640, no shadows": gym.make("lerobot_meat/AlohaTransferCube-v0", shadows=False),
        "aloha_fast top 96x128, no shadows": gym.make(
            "lerobot_meat/AlohaTransferCube-v0", observation_height=96, observation_width=128, shadows=False
        ),
        "aloha_fast state + object poses (no camera)": gym.make(
            "lerobot_meat/AlohaTransferCube-v0", cameras=(), environment_state=True
        ),
    }
    results, frames = {}, {}
    for name, env in variants.items():
        results[name], frames[name] = steps_per_second(env, actions, config.seed)
    reference_frames = frames["gym-aloha (3 cameras rendered, 480x640)"]
    fast_frames = frames["aloha_fast top 480x640"]
    equal = all(np.array_equal(a, b) for a, b in zip(reference_frames, fast_frames, strict=True))
    base = results["gym-aloha (3 cameras rendered, 480x640)"]
    print("| env | steps/s | speed-up |\n|---|---|---|")
    for name, rate in results.items():
        print(f"| {name} | {rate:.1f} | {rate / base:.1f}x |")
    print(f"\ntop-camera frames identical to gym-aloha at 480x640 over {config.steps} steps: {equal}")
    print(json.dumps({"steps": config.steps, "steps_per_second": results, "frames_equal": equal}))


COMMAND = Command(
    prog="benchmarks/aloha_fast_speed.py",
    config_class=AlohaSpeedConfig,
    run=compare,
    description=__doc__.split("\n")[0],
)

if __name__ == "__main__":
    sys.exit(COMMAND.main())
