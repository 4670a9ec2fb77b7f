"""What one training sample of ACT / MEAT costs LeRobot's dataset: `LeRobotDataset[i]` with the action chunk.

`lerobot-train` reads each sample as one frame's observation plus `chunk_size` future actions (the policy's
`action_delta_indices`). For a dataset whose camera frames are stored as images (not video), LeRobot 0.4.4
queries the action column of those frames through `datasets`' formatting, which applies LeRobot's transform to
the whole rows and so decodes every frame's image to read its action; 0.7 does not. This script times
`dataset[i]` for a recorded dataset, and the same rows read through `datasets` directly with and without the
image column, for the LeRobot found in the environment:

    HF_HUB_OFFLINE=1 MUJOCO_GL=egl .venv/bin/lerobot-meat-scripted --task=transfer_cube \\
        --dataset.root=/tmp/sample_cost --dataset.num_episodes=2 --cameras='[top]' --image_height=120 \\
        --image_width=160 --environment_state=false
    OMP_NUM_THREADS=1 HF_HUB_OFFLINE=1 .venv/bin/python benchmarks/dataset_sample_cost.py \\
        --dataset.root=/tmp/sample_cost --chunk_size=50
"""

import json
import statistics
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import lerobot
from lerobot.datasets.lerobot_dataset import LeRobotDataset, LeRobotDatasetMetadata

from datasets import Dataset
from lerobot_meat.command_line import Command, CommandError, DatasetConfig


@dataclass
class SampleCostConfig:
    dataset: DatasetConfig = field(default_factory=DatasetConfig)
    chunk_size: int = 50  # actions per sample, as the policy's chunk_size
    samples: int = 40  # timed samples, spread over the dataset
    repeats: int = 3  # passes over those samples; the median pass is reported

    def __post_init__(self) -> None:
        if min(self.chunk_size, self.samples, self.repeats) < 1:
            raise ValueError("--chunk_size, --samples and --repeats must be >= 1")


def _median_ms(call: Callable[[int], object], indices: list[int], repeats: int) -> float:
    passes = []
    for _ in range(repeats):
        start = time.perf_counter()
        for index in indices:
            call(index)
        passes.append((time.perf_counter() - start) / len(indices) * 1e3)
    return statistics.median(passes)


def measure(config: SampleCostConfig) -> None:
    if config.dataset.root is None:
        raise CommandError("--dataset.root is required: a recorded dataset to read")
    repo_id = config.dataset.resolved_repo_id()
    meta = LeRobotDatasetMetadata(repo_id, root=config.dataset.root)
    n_frames = meta.total_frames
    if n_frames <= config.chunk_size:
        raise CommandError(f"--dataset.root={config.dataset.root} has {n_frames} frames: it needs more than "
                           f"--chunk_size={config.chunk_size}")  # fmt: skip
    chunk = [i / meta.fps for i in range(config.chunk_size)]
    dataset = LeRobotDataset(repo_id, root=config.dataset.root, delta_timestamps={"action": chunk})
    image_keys = [key for key, feature in meta.features.items() if feature["dtype"] == "image"]
    step = max(1, (n_frames - config.chunk_size) // config.samples)
    indices = list(range(0, n_frames - config.chunk_size, step))[: config.samples]
    # warm-up (file handles, a first decode); 0.4.4 also loads hf_dataset here, so it comes first
    dataset[indices[0]]
    rows = dataset.hf_dataset
    without_images = rows.remove_columns(image_keys) if image_keys else rows

    def chunk_rows(table: Dataset) -> Callable[[int], object]:
        # chunk_size rows from i, across an episode's end where dataset[i] pads: as many rows either way
        return lambda i: table[list(range(i, i + config.chunk_size))]["action"]

    result = {
        "lerobot": lerobot.__version__,
        "frames": n_frames,
        "image_keys": image_keys,
        "video_keys": list(dataset.meta.video_keys),
        "chunk_size": config.chunk_size,
        "samples": len(indices),
        "dataset_getitem_ms": _median_ms(dataset.__getitem__, indices, config.repeats),
        "chunk_rows_ms": _median_ms(chunk_rows(rows), indices, config.repeats),
        "chunk_rows_without_images_ms": _median_ms(chunk_rows(without_images), indices, config.repeats),
    }
    print(json.dumps(result, indent=1))


COMMAND = Command(
    prog="benchmarks/dataset_sample_cost.py",
    config_class=SampleCostConfig,
    run=measure,
    description=__doc__.split("\n")[0],
)

if __name__ == "__main__":
    sys.exit(COMMAND.main())
