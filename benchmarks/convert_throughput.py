"""Frames per second of `lerobot-meat-convert --format=aloha-hdf5`, without and with a camera, plain and JPEG,
and with read-ahead workers. Synthetic episodes (smooth 480x640 images with a little noise) written by the
format's own writer into a temporary folder:

    HF_HUB_OFFLINE=1 .venv/bin/python benchmarks/convert_throughput.py --episodes=5 --episode_length=200
"""

import json
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from lerobot_meat.command_line import Command
from lerobot_meat.datasets.convert import get_source_format
from lerobot_meat.datasets.convert.aloha_hdf5 import write_episode
from lerobot_meat.datasets.convert.convert import convert


def write_source(folder: Path, episodes: int, length: int, cameras: tuple[str, ...], compress: bool) -> None:
    rng = np.random.default_rng(0)
    base = np.linspace(0, 200, 480 * 640 * 3).reshape(480, 640, 3)
    folder.mkdir(parents=True)
    for index in range(episodes):
        frames = np.stack([(base + rng.integers(0, 40, base.shape)).astype(np.uint8) for _ in range(length)])
        images = {camera: frames for camera in cameras}
        action, qpos = rng.standard_normal((2, length, 14))
        write_episode(folder / f"episode_{index}.hdf5", action, qpos, images, qvel=qpos, compress=compress)


@dataclass
class ConvertThroughputConfig:
    episodes: int = 5  # synthetic episodes in each source folder
    episode_length: int = 200  # frames per episode

    def __post_init__(self) -> None:
        if self.episodes < 1 or self.episode_length < 1:
            raise ValueError(f"--episodes and --episode_length must be >= 1, got {self.episodes}, "
                             f"{self.episode_length}")  # fmt: skip


def measure(config: ConvertThroughputConfig) -> None:
    camera = ("cam_high",)
    cases = [
        ("no camera", (), False, 0),
        ("1 camera 480x640", camera, False, 0),
        ("1 camera 480x640", camera, False, 2),
        ("1 camera 480x640, JPEG", camera, True, 0),
        ("1 camera 480x640, JPEG", camera, True, 2),
    ]
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for index, (label, cameras, compress, workers) in enumerate(cases):
            source = Path(tmp) / f"source_{label}".replace(" ", "_")
            if not source.exists():
                write_source(source, config.episodes, config.episode_length, cameras, compress)
            out = Path(tmp) / f"out_{index}"
            summary = convert(
                get_source_format("aloha-hdf5"), source, out, num_workers=workers, progress=False
            )
            rows.append(
                {
                    "case": label,
                    "num_workers": workers,
                    "frames": summary.frames,
                    "seconds": round(summary.seconds, 2),
                    "frames_per_second": round(summary.frames_per_second, 1),
                }
            )
            print(json.dumps(rows[-1]))
    print("| source | --num_workers | frames | seconds | frames/s |\n|---|---|---|---|---|")
    for row in rows:
        cells = (row["case"], row["num_workers"], row["frames"], row["seconds"], row["frames_per_second"])
        print("| " + " | ".join(str(cell) for cell in cells) + " |")


COMMAND = Command(
    prog="benchmarks/convert_throughput.py",
    config_class=ConvertThroughputConfig,
    run=measure,
    description=__doc__.split("\n")[0],
)

if __name__ == "__main__":
    sys.exit(COMMAND.main())
