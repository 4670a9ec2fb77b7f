"""draccus decoding with strict scalars and field-named errors, on dataclasses of the test's own."""

import dataclasses
import re
from typing import Any

import draccus
import pytest

from lerobot_meat.experiments.decoding import Bool, Int, PlanError, Str, decode, fail


@dataclasses.dataclass
class Inner:
    count: Int
    label: Str = "x"
    limit: Int | None = None

    def __post_init__(self):
        if self.count < 0:
            fail("inner.count", f"must be >= 0, got {self.count}")


@dataclasses.dataclass
class Outer:
    inner: Inner
    items: list[list[Int]] = dataclasses.field(default_factory=list)
    named: dict[str, Inner] = dataclasses.field(default_factory=dict)
    flag: Bool = False
    extra: dict[str, Any] = dataclasses.field(default_factory=dict)


def test_a_valid_file_decodes_to_the_dataclasses():
    data = {"inner": {"count": 2}, "items": [[1, 2]], "named": {"a": {"count": 0, "limit": 3}}, "flag": True}
    assert decode(Outer, data) == Outer(Inner(2), [[1, 2]], {"a": Inner(0, limit=3)}, True)


@pytest.mark.parametrize(
    ("data", "message"),
    [
        ({"inner": {"count": "2"}}, "plan field 'inner.count' must be an integer, got '2'"),
        ({"inner": {"count": True}}, "plan field 'inner.count' must be an integer, got True"),
        ({"inner": {"count": 1, "limit": "3"}}, "plan field 'inner.limit' must be an integer, got '3'"),
        ({"inner": {"count": 1, "label": 5}}, "plan field 'inner.label' must be a string, got 5"),
        ({"inner": {"count": 1}, "flag": "true"}, "plan field 'flag' must be true or false, got 'true'"),
        ({"inner": {"count": 1}, "items": [[1], [2, "x"]]}, "plan field 'items[1][1]' must be an integer"),
        ({"inner": {"count": 1}, "items": [[1], 2]}, "plan field 'items[1]' must be a list, got 2"),
        (
            {"inner": {"cnt": 1}},
            "plan field 'inner': unknown key(s) ['cnt']; allowed: ['count', 'label', 'limit']",
        ),
        ({"inner": {}}, "plan field 'inner': missing required key(s) ['count']"),
        ({"inner": 3}, "plan field 'inner' must be a mapping, got 3"),
        ({"inner": {"count": 1}, "named": {"a": []}}, "plan field 'named.a' must be a mapping, got []"),
        (
            {"inner": {"count": 1}, "named": {"a": {"count": 1, "x": 1}}},
            "plan field 'named.a': unknown key(s)",
        ),
        ({"inner": {"count": -1}}, "plan field 'inner.count' must be >= 0, got -1"),  # from __post_init__
        ({}, "plan field '<plan>': missing required key(s) ['inner']"),
        ([], "plan field '<plan>' must be a mapping, got list"),
    ],
)
def test_errors_name_the_field(data, message):
    with pytest.raises(PlanError, match=re.escape(message)):
        decode(Outer, data)


def test_a_null_where_a_default_exists_means_the_default():
    assert decode(Outer, {"inner": {"count": 1, "label": None}, "items": None, "extra": None}) == Outer(
        Inner(1)
    )
    assert decode(Outer, {"inner": {"count": 1, "limit": None}}).inner.limit is None  # nullable: stays null
    with pytest.raises(PlanError, match="'inner'"):
        decode(Outer, {"inner": None})  # required: no default to fall back on


def test_strict_scalars_leave_draccus_own_decoding_alone():
    # LeRobot's command lines hand draccus strings for int fields; the plan's strict types leave that alone.
    @dataclasses.dataclass
    class Flags:
        steps: int = 0

    assert draccus.decode(Flags, {"steps": "5"}).steps == 5
