"""Fixtures every test folder shares (a check that a figure has something drawn in it), and the order in which
pytest-xdist hands out the test files."""

from collections import Counter
from pathlib import Path

import pytest
from PIL import Image


def _assert_png(path: Path) -> None:
    assert path.stat().st_size > 0, path
    with Image.open(path) as image:
        image.load()
        assert image.width > 200 and image.height > 200, path
        extrema = image.convert("L").getextrema()
        assert extrema[0] < extrema[1], f"{path} is blank"


@pytest.fixture(scope="session")
def assert_png():
    """`assert_png(path)`: a non-empty PNG over 200 x 200 pixels that is not one flat colour."""
    return _assert_png


@pytest.hookimpl(trylast=True)  # after `-m` deselection: only the tests that will run are counted
def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    """Files with the most slow tests first, then those with the most tests; each file's tests in their order.

    `make test` hands whole files to two xdist workers (`--dist loadfile --no-loadscope-reorder`), each file
    to whichever worker is free, in this order. xdist's own order (the files with the most tests first) leaves
    the few long simulations and CLI runs for last, and one worker runs them while the other waits; started
    first, they are balanced by the many short files."""
    slow = Counter(item.path for item in items if item.get_closest_marker("slow") is not None)
    tests = Counter(item.path for item in items)
    first_seen = {path: index for index, path in enumerate(dict.fromkeys(item.path for item in items))}
    items.sort(key=lambda item: (-slow[item.path], -tests[item.path], first_seen[item.path]))
