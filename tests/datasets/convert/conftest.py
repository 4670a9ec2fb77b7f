"""Small episode files of each format, written by the formats' own writers (as their recorders write them)."""

from pathlib import Path

import numpy as np
import pytest

from lerobot_meat.datasets.convert import aloha_hdf5, lite6_hdf5

IMAGE = (24, 32, 3)


def _images(rng: np.random.Generator, length: int, shape=IMAGE) -> np.ndarray:
    # Smooth images (a gradient plus a little noise) so that JPEG keeps them recognisable.
    base = np.linspace(0, 200, shape[0] * shape[1] * 3).reshape(shape)
    return np.stack([(base + rng.integers(0, 40, shape)).astype(np.uint8) for _ in range(length)])


@pytest.fixture
def aloha_episode():
    """Write one ALOHA episode; returns the (action, qpos, images by camera) a reader gets back."""

    def write(path: Path, length: int = 12, seed: int = 0, compress: bool = False,
              cameras=("cam_high", "cam_low"), qvel: bool = True, image_shape=IMAGE):  # fmt: skip
        rng = np.random.default_rng(seed)
        action = rng.standard_normal((length, 14)).astype(np.float32)
        qpos = rng.standard_normal((length, 14))
        images = {camera: _images(rng, length, image_shape) for camera in cameras}
        decoded = aloha_hdf5.write_episode(path, action, qpos, images, qvel=qpos * 2 if qvel else None,
                                           compress=compress)  # fmt: skip
        return action, qpos, decoded

    return write


@pytest.fixture
def lite6_episode():
    """Write one Lite 6 episode (the paper's Appendix C format); returns (action, qpos, qangl, images)."""

    def write(path: Path, length: int = 10, seed: int = 0, cameras=("wrist", "top")):
        rng = np.random.default_rng(seed)
        action, qpos, qangl = (rng.standard_normal((length, 7)) for _ in range(3))
        images = {camera: _images(rng, length) for camera in cameras}
        lite6_hdf5.write_episode(path, action, qpos, qangl, images)
        return action, qpos, qangl, images

    return write


@pytest.fixture
def dest(tmp_path_factory) -> Path:
    """A destination outside `tmp_path`, for tests whose source is the whole `tmp_path` folder (a destination
    inside the source is refused)."""
    return tmp_path_factory.mktemp("dest") / "out"
