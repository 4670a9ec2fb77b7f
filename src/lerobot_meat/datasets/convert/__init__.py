"""Converters from the layouts users already have into LeRobotDatasets (`lerobot-meat-convert`).

- `layout`: what a layout is (`Layout`, `EpisodeInfo`, `ConvertOptions`, `ConversionError`).
- `hdf5`: checked HDF5 access shared by the HDF5 layouts.
- `aloha_hdf5`, `lite6_hdf5`: one module per layout.
- `convert`: checks across episodes and writes the dataset; `cli`: the command.

A new layout is one module in this package with a `Layout` subclass: `layouts()` finds it.
"""

import pkgutil
from functools import cache
from importlib import import_module

from lerobot_meat.datasets.convert.layout import ConversionError, ConvertOptions, Layout

# The modules of this package that are the machinery, not layouts.
_MACHINERY = {"layout", "hdf5", "convert", "cli", "__main__"}


@cache
def layouts() -> dict[str, type[Layout]]:
    """Every layout of this package by name: the `Layout` subclasses its modules define."""
    found: dict[str, type[Layout]] = {}
    for info in pkgutil.iter_modules(__path__):
        if info.name in _MACHINERY:
            continue
        module = import_module(f"{__name__}.{info.name}")
        for value in vars(module).values():
            if isinstance(value, type) and issubclass(value, Layout) and value.__module__ == module.__name__:
                found[value.name] = value
    return dict(sorted(found.items()))


def get_layout(name: str) -> Layout:
    """An instance of the layout called `name`, or a ValueError listing the layouts."""
    if name not in layouts():
        raise ValueError(f"layout must be one of {list(layouts())}, got {name!r}")
    return layouts()[name]()


__all__ = ["ConversionError", "ConvertOptions", "Layout", "get_layout", "layouts"]
