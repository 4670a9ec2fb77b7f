"""Frames per second of `lerobot-meat-convert --format=minari` on a D4RL-style Kitchen dataset: state-only,
and with one camera re-rendered at 96x128 and at 480x640. The dataset (random actions replayed in
gymnasium-robotics' FrankaKitchen-v1, stored with Minari) is written into a temporary Minari root:

    MUJOCO_GL=egl HF_HUB_OFFLINE=1 .venv/bin/python benchmarks/minari_kitchen_throughput.py \
        --episodes=4 --episode_length=280 --camera_episodes=1
"""

import json
import os
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path

import gymnasium
import gymnasium_robotics
import minari
import numpy as np
from minari.data_collector.episode_buffer import EpisodeBuffer

from lerobot_meat.command_line import Command
from lerobot_meat.datasets.convert import ConvertOptions, get_source_format
from lerobot_meat.datasets.convert.convert import convert
from lerobot_meat.tasks import KITCHEN_COMPLETE_TASKS


def write_dataset(dataset_id: str, episodes: int, length: int) -> None:
    """`episodes` episodes of `length` smooth random actions, recorded as D4RL's kitchen datasets are."""
    gymnasium.register_envs(gymnasium_robotics)
    env = gymnasium.make("FrankaKitchen-v1", tasks_to_complete=list(KITCHEN_COMPLETE_TASKS))
    rng = np.random.default_rng(0)
    buffers = []
    for seed in range(episodes):
        observation, _ = env.reset(seed=seed)
        observations, actions = [observation], []
        action = np.zeros(9)
        for _ in range(length):
            action = np.clip(0.8 * action + 0.2 * rng.uniform(-1, 1, 9), -1, 1)
            actions.append(action.astype(np.float32))
            observations.append(env.step(actions[-1])[0])
        stacked = {
            "observation": np.stack([obs["observation"] for obs in observations]),
            **{
                key: {task: np.stack([obs[key][task] for obs in observations]) for task in observation[key]}
                for key in ("achieved_goal", "desired_goal")
            },
        }
        ends = [False] * (length - 1) + [True]
        buffers.append(EpisodeBuffer(observations=stacked, actions=np.stack(actions), rewards=[0.0] * length,
                                     terminations=[False] * length, truncations=ends, infos={}))  # fmt: skip
    minari.create_dataset_from_buffers(dataset_id, buffers, env=env.spec, algorithm_name="random",
                                       author="benchmark", author_email="benchmark",
                                       description="random actions")  # fmt: skip
    env.close()


@dataclass
class KitchenThroughputConfig:
    episodes: int = 4  # random-action episodes in the Minari dataset
    episode_length: int = 280  # steps per episode
    camera_episodes: int = 1  # episodes converted with a camera

    def __post_init__(self) -> None:
        if min(self.episodes, self.episode_length, self.camera_episodes) < 1:
            raise ValueError("--episodes, --episode_length and --camera_episodes must be >= 1")


def measure(config: KitchenThroughputConfig) -> None:
    cases = [
        ("state only", None, None, 0),
        ("overview 96x128", ("overview",), (96, 128), 0),
        ("overview 96x128", ("overview",), (96, 128), 2),
        ("overview 480x640", ("overview",), (480, 640), 0),
    ]
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        os.environ["MINARI_DATASETS_PATH"] = str(Path(tmp) / "minari")
        write_dataset("D4RL/kitchen/random-v2", config.episodes, config.episode_length)
        for index, (label, cameras, size, workers) in enumerate(cases):
            options = ConvertOptions(
                cameras=cameras, image_size=size, max_episodes=config.camera_episodes if cameras else None
            )
            out = Path(tmp) / f"out_{index}"
            summary = convert(get_source_format("minari"), Path("D4RL/kitchen/random-v2"), out, options,
                              num_workers=workers, progress=False)  # fmt: skip
            rows.append(
                {
                    "case": label,
                    "num_workers": workers,
                    "frames": summary.frames,
                    "seconds": round(summary.seconds, 2),
                    "frames_per_second": round(summary.frames_per_second, 1),
                }
            )
            print(json.dumps(rows[-1]), flush=True)
    print("| source | --num_workers | frames | seconds | frames/s |\n|---|---|---|---|---|")
    for row in rows:
        cells = (row["case"], row["num_workers"], row["frames"], row["seconds"], row["frames_per_second"])
        print("| " + " | ".join(str(cell) for cell in cells) + " |")


COMMAND = Command(
    prog="benchmarks/minari_kitchen_throughput.py",
    config_class=KitchenThroughputConfig,
    run=measure,
    description=__doc__.split("\n")[0],
)

if __name__ == "__main__":
    sys.exit(COMMAND.main())
