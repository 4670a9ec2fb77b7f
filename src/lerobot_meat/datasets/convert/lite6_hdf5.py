"""`lite6-hdf5`: the MEAT paper's UFactory Lite 6 recordings (its Appendix C), one HDF5 file per episode.

    /action   (T, 7) float   the leader's 6 servo angles + gripper  -> action
    /qpos     (T, 7) float   the follower's joint positions         -> observation.state
    /qangl    (T, 7) float   the follower's servo angles            -> qangl (kept, not a policy input)
    /<camera> (T, H, W, 3) uint8, one dataset per camera (every other top-level dataset of that shape)

The paper records at 20 Hz.
"""

from collections.abc import Iterator
from pathlib import Path

import numpy as np

from lerobot_meat.datasets.convert.hdf5 import dataset, finite, h5py, open_hdf5, same_length
from lerobot_meat.datasets.convert.source_format import (
    ConversionError,
    EpisodeInfo,
    SourceFormat,
    vector_feature,
)

VECTORS = {"action": "action", "qpos": "observation.state", "qangl": "qangl"}  # dataset -> feature
NAMES = [f"joint{i}" for i in range(1, 7)] + ["gripper"]


class Lite6Hdf5(SourceFormat):
    name = "lite6-hdf5"
    description = (
        "the paper's Lite 6 episodes: /action, /qpos, /qangl and one (T, H, W, 3) dataset per camera"
    )
    default_fps = 20
    robot_type = "lite6"

    def inspect(self, path: Path) -> EpisodeInfo:
        with open_hdf5(path) as file:
            vectors = {name: dataset(file, name, 2, "fiu") for name in VECTORS}
            for name, node in vectors.items():
                if node.shape[1:] != (len(NAMES),):
                    raise ConversionError(
                        f"{path}: '{name}' has shape {node.shape}; expected (T, {len(NAMES)}), {NAMES}"
                    )
            cameras = {name: node for name, node in file.items() if name not in VECTORS}
            for name, node in cameras.items():
                shape = getattr(node, "shape", None)
                if shape is None or len(shape) != 4 or shape[-1] != 3 or node.dtype != np.uint8:
                    found = "a group" if shape is None else f"{shape} {node.dtype}"
                    raise ConversionError(
                        f"{path}: '{name}' is {found}; every dataset besides {list(VECTORS)} must be a "
                        "camera, (T, H, W, 3) uint8"
                    )
            length = same_length(file, {**vectors, **cameras})
            for name, node in vectors.items():
                finite(file, name, node[()])
            return EpisodeInfo(
                path=Path(path),
                length=length,
                cameras={name: tuple(node.shape[1:]) for name, node in cameras.items()},
                shapes={name: tuple(node.shape[1:]) for name, node in vectors.items()},
            )

    def features(self, info: EpisodeInfo) -> dict[str, dict]:
        return {feature: vector_feature(info.shapes[name], NAMES) for name, feature in VECTORS.items()}

    def frames(self, info: EpisodeInfo, cameras: tuple[str, ...]) -> Iterator[dict[str, np.ndarray]]:
        with open_hdf5(info.path) as file:
            vectors = {feature: file[name][()] for name, feature in VECTORS.items()}
            for t in range(info.length):
                frame = {key: values[t].astype(np.float32) for key, values in vectors.items()}
                frame |= {camera: file[camera][t] for camera in cameras}
                yield frame


def write_episode(
    path: Path, action: np.ndarray, qpos: np.ndarray, qangl: np.ndarray, images: dict[str, np.ndarray]
) -> None:
    """Write one episode in this format: (T, 7) vectors and camera -> (T, H, W, 3) uint8 frames."""
    with h5py.File(path, "w") as file:
        for name, values in (("action", action), ("qpos", qpos), ("qangl", qangl)):
            file.create_dataset(name, data=values)
        for camera, frames in images.items():
            file.create_dataset(camera, data=frames)
