"""Converters from the layouts users already have into LeRobotDatasets (`lerobot-meat-convert`).

- `layout`: what a layout is (`Layout`, `EpisodeInfo`, `ConvertOptions`, `ConversionError`).
- `hdf5`: checked HDF5 access shared by the HDF5 layouts.
- `aloha_hdf5`, `lite6_hdf5`: one module per layout.
- `convert`: checks across episodes and writes the dataset; `cli`: the command.

A new layout is one module with a `Layout` subclass and one entry in `LAYOUTS`.
"""

from importlib import import_module

from lerobot_meat.datasets.convert.layout import ConversionError, ConvertOptions, Layout

# layout name -> "module:class"
LAYOUTS = {
    "aloha-hdf5": "lerobot_meat.datasets.convert.aloha_hdf5:AlohaHdf5",
    "lite6-hdf5": "lerobot_meat.datasets.convert.lite6_hdf5:Lite6Hdf5",
}


def get_layout(name: str) -> Layout:
    """An instance of the registered layout `name`, or a ValueError listing the registered ones."""
    if name not in LAYOUTS:
        raise ValueError(f"layout must be one of {sorted(LAYOUTS)}, got {name!r}")
    module, cls = LAYOUTS[name].split(":")
    return getattr(import_module(module), cls)()


__all__ = ["LAYOUTS", "ConversionError", "ConvertOptions", "Layout", "get_layout"]
