"""Decoding a plan file with draccus: strict scalars, and errors that name the plan field.

`decode(cls, data)` is `draccus.decode` with two things added. A value draccus would coerce (`"50"` for an
integer, `true` for 1) is an error, through the scalar types below that plan dataclasses annotate their
fields with. And every error becomes a `PlanError` whose message names the field as the plan spells it
(`'eval.n_episodes'`, `'seeds[1]'`), with the allowed keys for an unknown one; a `PlanError` raised by a
dataclass's `__post_init__` comes through as it is.

Only what draccus 0.10 and 0.11 share is used: `draccus.decode` and its `register`, `draccus.ParsingError`,
and `draccus.utils.DecodingError` with its `key_path` and `message`.
"""

from __future__ import annotations

import types
import typing
from collections.abc import Mapping, Sequence
from dataclasses import MISSING, fields, is_dataclass
from typing import Any, NewType, TypeVar, Union

import draccus
from draccus.utils import DecodingError

T = TypeVar("T")


class PlanError(ValueError):
    """An invalid plan; the message names the offending field."""


def fail(field_name: str, message: str) -> typing.NoReturn:
    raise PlanError(f"plan field {field_name!r} {message}")


# draccus decodes `int` with int(value), so `steps: "50"` or `steps: true` would become 50 and 1, and `str`
# with str(value). The plan's scalars are types of their own, decoded strictly; draccus's `int` and `str`
# (which LeRobot's command lines rely on) stay as they are.
Int = NewType("Int", int)
Bool = NewType("Bool", bool)
Str = NewType("Str", str)
Number = NewType("Number", float)


def _strict_decoder(accepted: tuple[type, ...], noun: str):
    def decode(raw: Any, path: Sequence[str]) -> Any:
        # bool is an int subclass: `steps: true` is a mistake, not 1.
        if not isinstance(raw, accepted) or (isinstance(raw, bool) and bool not in accepted):
            raise DecodingError(path, f"must be {noun}, got {raw!r}")
        return raw

    return decode


draccus.decode.register(Int, _strict_decoder((int,), "an integer"))
draccus.decode.register(Bool, _strict_decoder((bool,), "true or false"))
draccus.decode.register(Str, _strict_decoder((str,), "a string"))
draccus.decode.register(Number, _strict_decoder((int, float), "a number"))


def decode(cls: type[T], data: Any) -> T:
    """`data` (what a YAML / JSON file holds) as a `cls`; raises `PlanError` naming the bad field."""
    if not isinstance(data, Mapping):
        fail("<plan>", f"must be a mapping, got {type(data).__name__}")
    data = _without_nulls(cls, data)
    try:
        return draccus.decode(cls, data)
    except draccus.ParsingError as error:
        raise _plan_error(error, cls, data) from error


def _plan_error(error: Exception, root: type, data: Mapping) -> PlanError:
    """The `PlanError` that a draccus error stands for, named by plan field."""
    cause: BaseException | None = error
    while cause is not None:  # a __post_init__ check: draccus wraps it as the cause of its own error
        if isinstance(cause, PlanError):
            return cause
        cause = cause.__cause__
    if not isinstance(error, DecodingError):
        return PlanError(str(error))
    # Union decoding re-raises the first member's error as the cause; that one has the plain message.
    while isinstance(error.__cause__, DecodingError) and len(error.__cause__.key_path) == len(error.key_path):
        error = error.__cause__
    path = tuple(str(key) for key in error.key_path)
    located = _locate(root, path, data)
    problem = None if located is None else _structure_problem(path, *located)
    return PlanError(problem or f"plan field {_field_name(path)!r} {' '.join(error.message.split())}")


def _structure_problem(path: tuple[str, ...], declared: Any, raw: Any) -> str | None:
    """The first place at or under `path` where the written value does not have the declared shape.

    draccus reports some of these as an exception of the enclosing field, without the inner path or the
    allowed keys; this names the innermost field and says what it should be.
    """
    name = _field_name(path)
    declared = _without_none(declared)
    origin = typing.get_origin(declared)
    if origin in (Union, types.UnionType):  # e.g. `Int | dict[str, Int | None]`: follow the written shape
        members = [member for member in typing.get_args(declared) if member is not type(None)]
        shaped = [member for member in members if _has_shape(member, raw)]
        return _structure_problem(path, shaped[0], raw) if len(shaped) == 1 else None
    if is_dataclass(declared) or origin is dict:
        if not isinstance(raw, Mapping):
            return f"plan field {name!r} must be a mapping, got {raw!r}"
        if origin is dict:
            value_type = typing.get_args(declared)[1]
            children = [((*path, str(key)), value_type, value) for key, value in raw.items()]
        else:
            allowed = [f.name for f in fields(declared) if f.init]
            unknown = sorted(str(key) for key in raw if key not in allowed)
            if unknown:
                return f"plan field {name!r}: unknown key(s) {unknown}; allowed: {sorted(allowed)}"
            missing = [f.name for f in fields(declared) if _required(f) and f.name not in raw]
            if missing:
                return f"plan field {name!r}: missing required key(s) {missing}"
            hints = typing.get_type_hints(declared)
            children = [((*path, key), hints[key], value) for key, value in raw.items()]
    elif origin is list:
        if not isinstance(raw, list):
            return f"plan field {name!r} must be a list, got {raw!r}"
        item_type = typing.get_args(declared)[0]
        children = [((*path, str(i)), item_type, value) for i, value in enumerate(raw)]
    else:
        return _leaf_problem(name, declared, raw)
    for child in children:
        problem = _structure_problem(*child)
        if problem:
            return problem
    return None


def _has_shape(declared: Any, raw: Any) -> bool:
    """Whether `raw` is a mapping where `declared` is one, a list where it is a list, a scalar otherwise."""
    declared = _without_none(declared)
    origin = typing.get_origin(declared)
    if is_dataclass(declared) or origin is dict:
        return isinstance(raw, Mapping)
    if origin is list:
        return isinstance(raw, list)
    return not isinstance(raw, (Mapping, list))


def _leaf_problem(name: str, declared: Any, raw: Any) -> str | None:
    """draccus's own complaint about one scalar, named by its full field name."""
    if raw is None and _nullable(declared):
        return None
    try:
        draccus.decode(declared, raw)
    except DecodingError as error:
        return f"plan field {name!r} {' '.join(error.message.split())}"
    except (draccus.ParsingError, TypeError, ValueError):
        return None
    return None


def _field_name(path: Sequence[str]) -> str:
    """('seeds', '1') -> "seeds[1]", ('eval', 'n_episodes') -> "eval.n_episodes"."""
    name = ""
    for key in path:
        name += f"[{key}]" if key.isdigit() else (f".{key}" if name else key)
    return name or "<plan>"


def _required(spec_field: Any) -> bool:
    return spec_field.init and spec_field.default is MISSING and spec_field.default_factory is MISSING


def _without_none(declared: Any) -> Any:
    """`X | None` -> X; other types as they are."""
    if typing.get_origin(declared) in (Union, types.UnionType):
        members = [arg for arg in typing.get_args(declared) if arg is not type(None)]
        if len(members) == 1:
            return members[0]
    return declared


def _nullable(declared: Any) -> bool:
    return declared is Any or (
        typing.get_origin(declared) in (Union, types.UnionType) and type(None) in typing.get_args(declared)
    )


def _locate(root: type, path: Sequence[str], data: Any) -> tuple[Any, Any] | None:
    """The declared type and the written value at a key path, or None where the path leaves the plan."""
    declared: Any = root
    raw = data
    for key in path:
        declared = _without_none(declared)
        origin = typing.get_origin(declared)
        try:
            if is_dataclass(declared):
                declared = typing.get_type_hints(declared)[key]
                raw = raw[key]
            elif origin is dict:
                declared = typing.get_args(declared)[1]
                raw = raw[key]
            elif origin is list:
                declared = typing.get_args(declared)[0]
                raw = raw[int(key)]
            else:
                return None
        except (KeyError, IndexError, TypeError, ValueError):
            return None
    return declared, raw


def _without_nulls(declared: Any, raw: Any) -> Any:
    """YAML reads a key with nothing under it (`routing:`) as null. Where a field cannot be null and has a
    default, a null means that default, so such keys are dropped before decoding."""
    declared = _without_none(declared)
    if typing.get_origin(declared) is dict and isinstance(raw, Mapping):
        value_type = typing.get_args(declared)[1]
        return {key: _without_nulls(value_type, value) for key, value in raw.items()}
    if not (is_dataclass(declared) and isinstance(raw, Mapping)):
        return raw
    hints = typing.get_type_hints(declared)
    defaults = {f.name for f in fields(declared) if f.init and not _required(f)}
    kept = {}
    for key, value in raw.items():
        if value is None and key in defaults and not _nullable(hints[key]):
            continue
        kept[key] = _without_nulls(hints[key], value) if key in hints else value
    return kept
