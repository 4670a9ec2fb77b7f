"""Converters from the formats users already have into LeRobotDatasets (`lerobot-meat-convert`).

- `source_format`: what a format is (`SourceFormat`, `EpisodeInfo`, `ConvertOptions`, `ConversionError`).
- `hdf5`: checked HDF5 access shared by the HDF5 formats.
- `aloha_hdf5`, `lite6_hdf5`, `robomimic`, `minari`: one module per format.
- `convert`: checks across episodes and writes the dataset; `cli`: the command.

A new format is one module in this package with a `SourceFormat` subclass: `source_formats()` finds it.
"""

import pkgutil
from functools import cache
from importlib import import_module

from lerobot_meat.datasets.convert.source_format import ConversionError, ConvertOptions, SourceFormat

# The modules of this package that are the machinery, not formats.
_MACHINERY = {"source_format", "hdf5", "convert", "cli", "__main__"}


@cache
def source_formats() -> dict[str, type[SourceFormat]]:
    """Every format of this package by name: the `SourceFormat` subclasses its modules define."""
    found: dict[str, type[SourceFormat]] = {}
    for info in pkgutil.iter_modules(__path__):
        if info.name in _MACHINERY:
            continue
        module = import_module(f"{__name__}.{info.name}")
        for value in vars(module).values():
            if (
                isinstance(value, type)
                and issubclass(value, SourceFormat)
                and value.__module__ == module.__name__
            ):
                found[value.name] = value
    return dict(sorted(found.items()))


def get_source_format(name: str) -> SourceFormat:
    """An instance of the format called `name`, or a ValueError listing the formats."""
    if name not in source_formats():
        raise ValueError(f"format must be one of {list(source_formats())}, got {name!r}")
    return source_formats()[name]()


__all__ = ["ConversionError", "ConvertOptions", "SourceFormat", "get_source_format", "source_formats"]
