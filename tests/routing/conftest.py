"""Fixtures of the routing tests: the files a model's routing report holds, and a check that a figure has
something drawn in it (used by test_report.py and test_cli.py)."""

from pathlib import Path
from typing import NamedTuple

import pytest
from PIL import Image


class ReportFiles(NamedTuple):
    """What `report.write_report` writes to a model's directory; every figure as .png, .csv and .json."""

    figures: tuple[str, ...] = ("fig6_gating", "fig7_timeline", "fig8_timeline_mean", "fig10_pca")
    tables: tuple[str, ...] = (
        "metrics.json", "table3.md", "table3.csv", "table3.json", "layers.md", "layers.csv", "layers.json"
    )  # fmt: skip
    other: tuple[str, ...] = ("usage_by_role.csv", "usage_by_role.json", "records.csv", "report.md")


def _assert_png(path: Path) -> None:
    assert path.stat().st_size > 0, path
    with Image.open(path) as image:
        image.load()
        assert image.width > 200 and image.height > 200, path
        extrema = image.convert("L").getextrema()
        assert extrema[0] < extrema[1], f"{path} is blank"


@pytest.fixture(scope="session")
def report_files() -> ReportFiles:
    return ReportFiles()


@pytest.fixture(scope="session")
def assert_png():
    """`assert_png(path)`: a non-empty PNG over 200 x 200 pixels that is not one flat colour."""
    return _assert_png
