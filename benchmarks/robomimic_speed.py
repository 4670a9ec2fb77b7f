"""Step and reset times of the robomimic env, and frames per second of
`lerobot-meat-convert --format=robomimic` re-rendering a states-only file (one random-action demo per task,
recorded here):

    MUJOCO_GL=egl HF_HUB_OFFLINE=1 .venv/bin/python benchmarks/robomimic_speed.py --steps=10 \
        --episode_length=20
"""

import json
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import gymnasium as gym
import numpy as np

from lerobot_meat.command_line import Command
from lerobot_meat.datasets.convert import ConvertOptions
from lerobot_meat.datasets.convert.convert import convert
from lerobot_meat.datasets.convert.robomimic import Demo, RobomimicHdf5, rollout_demo, write_file
from lerobot_meat.envs.configs import RobomimicEnvConfig
from lerobot_meat.tasks import task_for_gym_id

TASKS = ("ToolHang", "TwoArmTransport")
OBSERVATIONS = [([], None), (["agentview"], (84, 84)), (["agentview"], (480, 640))]


def env_times(task: str, cameras: list[str], size: tuple[int, int] | None, steps: int) -> dict:
    height, width = size or (480, 640)
    config = RobomimicEnvConfig(task=task, cameras=cameras, observation_height=height,
                                observation_width=width, environment_state=not cameras)  # fmt: skip
    env = gym.make(config.gym_id, disable_env_checker=True, **config.gym_kwargs)
    start = time.perf_counter()
    env.reset(seed=0)
    reset_s = time.perf_counter() - start
    times = []
    for _ in range(steps):
        start = time.perf_counter()
        env.step(env.action_space.sample() * 0.2)
        times.append(time.perf_counter() - start)
    env.close()
    label = f"{cameras[0]} {height}x{width}" if cameras else "no camera"
    return {"task": task, "observation": label, "reset_s": round(reset_s, 2),
            "step_ms_median": round(1000 * float(np.median(times)), 1)}  # fmt: skip


def conversion(task: str, length: int, workers: int, tmp: Path) -> dict:
    source = tmp / f"{task}.hdf5"
    if not source.exists():
        demo = rollout_demo(task_for_gym_id(task), length, seed=0)[0]
        states_only = Demo(demo.actions, demo.states, demo.model_file, {})
        write_file(
            source, task, {"demo_0": states_only, "demo_1": states_only}, {"train": ["demo_0", "demo_1"]}
        )
    options = ConvertOptions(cameras=("agentview",), image_size=(480, 640))
    out = tmp / f"{task}_{workers}"
    summary = convert(RobomimicHdf5(), source, out, options, num_workers=workers, progress=False)
    rate = round(summary.frames_per_second, 2)
    return {"task": task, "num_workers": workers, "frames": summary.frames,
            "seconds": round(summary.seconds, 1), "frames_per_second": rate}  # fmt: skip


@dataclass
class RobomimicSpeedConfig:
    steps: int = 10  # env steps timed per task and observation
    episode_length: int = 20  # frames per converted demo (2 demos per task)

    def __post_init__(self) -> None:
        if self.steps < 1 or self.episode_length < 1:
            raise ValueError(
                f"--steps and --episode_length must be >= 1, got {self.steps}, {self.episode_length}"
            )


def measure(config: RobomimicSpeedConfig) -> None:
    rows = [env_times(task, cameras, size, config.steps) for task in TASKS for cameras, size in OBSERVATIONS]
    with tempfile.TemporaryDirectory() as tmp:
        rows += [
            conversion(task, config.episode_length, workers, Path(tmp))
            for task in TASKS
            for workers in (0, 2)
        ]
    for row in rows:
        print(json.dumps(row))


COMMAND = Command(
    prog="benchmarks/robomimic_speed.py",
    config_class=RobomimicSpeedConfig,
    run=measure,
    description=__doc__.split("\n")[0],
)

if __name__ == "__main__":
    sys.exit(COMMAND.main())
