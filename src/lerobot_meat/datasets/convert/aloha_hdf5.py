"""`aloha-hdf5`: the original ACT / ALOHA format, one HDF5 file per episode.

    /action                      (T, A) float   joint-space action
    /observations/qpos           (T, S) float   -> observation.state
    /observations/qvel           (T, S) float   -> observation.velocity (optional)
    /observations/effort         (T, S) float   -> observation.effort   (optional, real robots)
    /observations/images/<cam>   (T, H, W, 3) uint8, or with the root attribute `compress` true (ALOHA's
                                 recorder): (T, N) uint8 JPEG bytes padded with zeros to N
    /compress_len                (C, T) the JPEG lengths (written by ALOHA's recorder; not needed to read)
    root attribute `sim`         true for simulated episodes (the default rate is 50 Hz either way)

Compressed frames are decoded from the whole padded buffer with OpenCV, as ACT's own loader does (the
zeros after the JPEG's end are ignored, so the order of `/compress_len`'s rows does not matter); OpenCV
returns the array that was encoded (channel order as recorded).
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

IMAGES = "observations/images"
# Optional per-frame vectors beside qpos, and the LeRobot feature each becomes (LeRobot's own ALOHA datasets).
OPTIONAL = {"observations/qvel": "observation.velocity", "observations/effort": "observation.effort"}
ARM_JOINTS = ("waist", "shoulder", "elbow", "forearm_roll", "wrist_angle", "wrist_rotate", "gripper")
BIMANUAL_NAMES = [f"{side}_{joint}" for side in ("left", "right") for joint in ARM_JOINTS]


def _decode_jpeg(path: Path, camera: str, frame: int, buffer: np.ndarray) -> np.ndarray:
    import cv2  # noqa: PLC0415 - OpenCV comes with LeRobot; only compressed files need it

    image = cv2.imdecode(np.asarray(buffer, dtype=np.uint8), cv2.IMREAD_COLOR)
    if image is None:
        raise ConversionError(f"{path}: '{IMAGES}/{camera}' frame {frame} is not a decodable JPEG")
    return image


class AlohaHdf5(SourceFormat):
    name = "aloha-hdf5"
    description = (
        "ACT / ALOHA episodes: /action, /observations/{qpos,qvel,images/<cam>}, JPEG-compressed or not"
    )
    default_fps = 50
    robot_type = "aloha"

    def inspect(self, path: Path) -> EpisodeInfo:
        with open_hdf5(path) as file:
            names = ["action", "observations/qpos", *(name for name in OPTIONAL if name in file)]
            vectors = {name: dataset(file, name, 2, "fiu") for name in names}
            images = file.get(IMAGES)
            if images is not None and not isinstance(images, h5py.Group):
                raise ConversionError(
                    f"{path}: '{IMAGES}' is a dataset; expected a group with one per camera"
                )
            compressed = bool(file.attrs.get("compress", False))
            cameras = {
                name: dataset(file, f"{IMAGES}/{name}", 2 if compressed else 4, "u")
                for name in (images if images is not None else [])
            }
            length = same_length(file, {**vectors, **{f"{IMAGES}/{c}": n for c, n in cameras.items()}})
            for name, node in vectors.items():
                finite(file, name, node[()])
            shapes = {}
            for camera, node in cameras.items():
                if compressed:
                    shapes[camera] = _decode_jpeg(path, camera, 0, node[0]).shape
                else:
                    if node.shape[-1] != 3 or node.dtype != np.uint8:
                        raise ConversionError(
                            f"{path}: '{IMAGES}/{camera}' has shape {node.shape} {node.dtype}; expected "
                            "(T, H, W, 3) uint8"
                        )
                    shapes[camera] = tuple(node.shape[1:])
            return EpisodeInfo(
                path=Path(path),
                length=length,
                cameras=shapes,
                shapes={name: tuple(node.shape[1:]) for name, node in vectors.items()},
            )

    def features(self, info: EpisodeInfo) -> dict[str, dict]:
        features = {"observation.state": "observations/qpos", "action": "action"}
        features |= {feature: name for name, feature in OPTIONAL.items() if name in info.shapes}
        return {
            feature: vector_feature(info.shapes[name], BIMANUAL_NAMES) for feature, name in features.items()
        }

    def frames(self, info: EpisodeInfo, cameras: tuple[str, ...]) -> Iterator[dict[str, np.ndarray]]:
        with open_hdf5(info.path) as file:
            compressed = bool(file.attrs.get("compress", False))
            vectors = {"observation.state": file["observations/qpos"][()], "action": file["action"][()]}
            vectors |= {feature: file[name][()] for name, feature in OPTIONAL.items() if name in info.shapes}
            for t in range(info.length):
                frame = {key: values[t].astype(np.float32) for key, values in vectors.items()}
                for camera in cameras:
                    if compressed:
                        image = _decode_jpeg(info.path, camera, t, file[f"{IMAGES}/{camera}"][t])
                    else:
                        image = file[f"{IMAGES}/{camera}"][t]
                    if image.shape != info.cameras[camera]:
                        raise ConversionError(
                            f"{info.path}: '{IMAGES}/{camera}' frame {t} is {image.shape}; frame 0 is "
                            f"{info.cameras[camera]} (every frame must have the same size)"
                        )
                    frame[camera] = image
                yield frame


def write_episode(
    path: Path,
    action: np.ndarray,
    qpos: np.ndarray,
    images: dict[str, np.ndarray],
    qvel: np.ndarray | None = None,
    compress: bool = False,
    sim: bool = True,
) -> dict[str, np.ndarray]:
    """Write one episode in this format (as ACT's and ALOHA's recorders do), e.g. to export or for tests.

    Args:
        action: (T, A); qpos, qvel: (T, S); images: camera -> (T, H, W, 3) uint8.
        compress: JPEG-encode the frames (OpenCV), padded, with `/compress_len` (one row per camera, in the
            order of `images`), as ALOHA's recorder does.

    Returns:
        Camera -> the (T, H, W, 3) frames a reader gets back (the JPEG-decoded ones when compressed).
    """
    decoded = dict(images)
    with h5py.File(path, "w") as file:
        file.attrs["sim"] = sim
        file.create_dataset("action", data=action)
        file.create_dataset("observations/qpos", data=qpos)
        if qvel is not None:
            file.create_dataset("observations/qvel", data=qvel)
        if not compress:
            for camera, frames in images.items():
                file.create_dataset(f"{IMAGES}/{camera}", data=frames)
            return decoded
        import cv2  # noqa: PLC0415

        file.attrs["compress"] = True
        cameras = list(images)
        encoded = {
            camera: [cv2.imencode(".jpg", frame)[1].ravel() for frame in images[camera]] for camera in cameras
        }
        padded = max(len(buffer) for buffers in encoded.values() for buffer in buffers)
        lengths = np.zeros((len(cameras), len(action)))
        for row, camera in enumerate(cameras):
            data = np.zeros((len(action), padded), dtype=np.uint8)
            for t, buffer in enumerate(encoded[camera]):
                data[t, : len(buffer)] = buffer
                lengths[row, t] = len(buffer)
            file.create_dataset(f"{IMAGES}/{camera}", data=data)
            decoded[camera] = np.stack([cv2.imdecode(buffer, cv2.IMREAD_COLOR) for buffer in encoded[camera]])
        file.create_dataset("compress_len", data=lengths)
    return decoded
