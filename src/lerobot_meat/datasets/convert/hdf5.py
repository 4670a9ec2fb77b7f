"""Checked access to HDF5 episode files: every error names the file, the dataset and what was expected."""

from pathlib import Path

import numpy as np

from lerobot_meat.datasets.convert.source_format import ConversionError

try:
    import h5py
except ImportError as error:  # a declared dependency; this only happens in a broken environment
    raise ImportError(f"the HDF5 converters need h5py ({error}): pip install h5py") from error


def open_hdf5(path: Path) -> "h5py.File":
    """The file opened read-only, or a ConversionError if it is not an HDF5 file."""
    if not h5py.is_hdf5(path):
        raise ConversionError(f"{path}: not an HDF5 file")
    try:
        return h5py.File(path, "r")
    except OSError as error:  # e.g. a truncated file: h5py's message does not name it
        raise ConversionError(f"{path}: cannot be read as HDF5 ({error})") from error


def dataset(file: "h5py.File", name: str, ndim: int, kind: str) -> "h5py.Dataset":
    """`file[name]`, which must be a dataset of `ndim` dimensions and a dtype kind in `kind` ("f", "u"...)."""
    node = file.get(name)
    if not isinstance(node, h5py.Dataset):
        found = "missing" if node is None else "a group"
        raise ConversionError(f"{file.filename}: dataset '{name}' is {found}; the format needs it")
    if node.ndim != ndim:
        raise ConversionError(f"{file.filename}: '{name}' has shape {node.shape}; expected {ndim} dimensions")
    if node.dtype.kind not in kind:
        raise ConversionError(f"{file.filename}: '{name}' has dtype {node.dtype}; expected kind {kind!r}")
    return node


def same_length(file: "h5py.File", datasets: dict[str, "h5py.Dataset"]) -> int:
    """The common first dimension of `datasets`, or a ConversionError naming the two that differ."""
    lengths = {name: node.shape[0] for name, node in datasets.items()}
    first, length = next(iter(lengths.items()))
    for name, other in lengths.items():
        if other != length:
            raise ConversionError(
                f"{file.filename}: '{name}' has {other} frames but '{first}' has {length}; they must match"
            )
    if length == 0:
        raise ConversionError(f"{file.filename}: '{first}' has no frames")
    return length


def finite(file: "h5py.File", name: str, values: np.ndarray) -> np.ndarray:
    """`values`, or a ConversionError naming the first frame with a NaN or an infinity."""
    bad = ~np.isfinite(values)
    if bad.any():
        frame = int(np.argwhere(bad)[0][0])
        raise ConversionError(
            f"{file.filename}: '{name}' has NaN or infinite values (first at frame {frame})"
        )
    return values
