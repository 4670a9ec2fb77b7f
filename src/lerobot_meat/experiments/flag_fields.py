"""A plan's verbatim `lerobot-train` / `lerobot-eval` flags and its `--env.*` fields checked by name against
the installed LeRobot's config classes.

`train.flags`, `eval.flags` and `eval.env_flags` go onto the command lines as written (`commands`), so a
misspelt name used to fail only at the train or eval stage, after the dataset was recorded. Here each name
is walked through the dataclass fields of the class the command parses (`TrainPipelineConfig`,
`EvalPipelineConfig`), a registry field (`policy`, `env`, `optimizer`, ...) standing for the class its
`type` picks. Only the fields are read, no list of them is kept here, so the check follows whichever LeRobot
line is installed. Values are not parsed, except a registry's `type`, which picks the class to walk.
"""

from __future__ import annotations

import dataclasses
import functools
import types
import typing
from collections.abc import Mapping, Sequence
from typing import Any

from lerobot_meat.experiments.commands import flag_value
from lerobot_meat.experiments.decoding import fail
from lerobot_meat.experiments.plan import Plan
from lerobot_meat.experiments.policy_fields import _hint

# LeRobot's parser takes these itself, before draccus sees the rest: a whole config from a file, a plugin to
# import (any flag ending so), and `--<field>.path` of the fields a config names in `__get_path_fields__`.
CONFIG_PATH = "config_path"
PLUGIN_SUFFIX = "discover_packages_path"
PATH_KEY = "path"
TYPE_KEY = "type"


class FieldError(ValueError):
    """A flag name the config class has no field for, or a registry type it does not know."""


def flag_path(flag: str) -> str:
    """`--a.b=value` -> `a.b`: the field path a verbatim flag sets."""
    return flag.removeprefix("--").partition("=")[0]


def flag_types(flags: Sequence[str]) -> dict[str, str]:
    """The registry choices a flag list makes itself (`--optimizer.type=sgd` -> {"optimizer": "sgd"}); the
    last one wins, as on draccus's command line."""
    chosen = {}
    for flag in flags:
        path, _, value = flag.removeprefix("--").partition("=")
        prefix, _, key = path.rpartition(".")
        if prefix and key == TYPE_KEY:
            chosen[prefix] = value
    return chosen


@functools.cache
def _field_types(cls: type) -> dict[str, Any]:
    """The type of each field draccus builds (`init` ones), resolved; a field whose annotation does not
    resolve keeps its string, which `_dataclasses_in` treats as "not known"."""
    try:
        hints = typing.get_type_hints(cls)
    except Exception:  # an annotation naming what the module imports only for type checkers
        hints = {}
    return {field.name: hints.get(field.name, field.type) for field in dataclasses.fields(cls) if field.init}


def _dataclasses_in(annotation: Any) -> list[type] | None:
    """The dataclasses a field can hold: itself, or the dataclass members of an optional / union; None when
    the annotation did not resolve."""
    if isinstance(annotation, str):
        return None
    union = typing.get_origin(annotation) in (typing.Union, types.UnionType)
    members = typing.get_args(annotation) if union else (annotation,)
    return [m for m in members if isinstance(m, type) and dataclasses.is_dataclass(m)]


def _is_registry(cls: type) -> bool:
    """A draccus choice type: `--<field>.type=<name>` picks its subclass."""
    return all(callable(getattr(cls, name, None)) for name in ("get_choice_class", "get_known_choices"))


def _choose(base: type, prefix: str, chosen: Mapping[str, str]) -> str:
    """The type name of registry `base` that the field at `prefix` holds: the one the flags or the harness
    give it, else the registry's default, as draccus decodes it."""
    known = sorted(base.get_known_choices())
    default = getattr(base, "default_choice_name", lambda: None)()
    name = chosen.get(prefix, default)
    if name is None:
        raise FieldError(
            f"--{prefix}.* fields need --{prefix}.type: {base.__name__} has no default type (one of {known})"
        )
    if name not in known:
        raise FieldError(
            f"--{prefix}.type={name}: the installed LeRobot's {base.__name__} types are {known}"
            f"{_hint(name, known)}"
        )
    return name


def _where(cls: type, prefix: str, chosen: Mapping[str, str]) -> str:
    if not prefix:
        return cls.__name__
    if prefix in chosen:
        return f"{cls.__name__} (--{prefix}.type={chosen[prefix]})"
    return f"{cls.__name__} (--{prefix}.*)"


def _walk(cls: type, parts: Sequence[str], prefix: str, chosen: Mapping[str, str], registry: bool) -> None:
    name, rest = parts[0], parts[1:]
    if registry and name == TYPE_KEY and not rest:
        return  # the choice itself, checked when it was resolved
    fields = _field_types(cls)
    if name not in fields:
        raise FieldError(f"{_where(cls, prefix, chosen)} has no field {name!r}{_hint(name, fields)}")
    if not rest:
        return
    here = f"{prefix}.{name}" if prefix else name
    options = _dataclasses_in(fields[name])
    if options is None:
        return  # an annotation that did not resolve: nothing to check below it
    if not options:
        raise FieldError(
            f"{_where(cls, prefix, chosen)}'s field {name!r} takes a value, not fields (--{here}.{rest[0]})"
        )
    errors = []
    for option in options:  # a union of dataclasses: draccus takes the flag if any member has the field
        try:
            if _is_registry(option):
                choice = _choose(option, here, chosen)
                _walk(option.get_choice_class(choice), rest, here, {**chosen, here: choice}, registry=True)
            else:
                _walk(option, rest, here, chosen, registry=False)
            return
        except FieldError as error:
            errors.append(error)
    raise errors[0]


def check_path(root: type, path: str, chosen: Mapping[str, str] | None = None) -> None:
    """Raise `FieldError` unless LeRobot's parser of `root` takes `--<path>=...`.

    `chosen` maps a registry field's dotted path to its type ("policy": "act", "env": "aloha_fast"); a
    registry field not in it is walked as its registry's default type.
    """
    chosen = chosen or {}
    parts = path.split(".")
    if path == CONFIG_PATH or (len(parts) > 1 and parts[-1] == PLUGIN_SUFFIX):
        return
    path_fields = getattr(root, "__get_path_fields__", list)()
    if len(parts) == 2 and parts[1] == PATH_KEY and parts[0] in path_fields:
        return
    if not all(parts):
        raise FieldError(f"{path!r} is not a field path")
    _walk(root, parts, "", chosen, registry=False)


def _check_flags(where: str, flags: Sequence[str], root: type, chosen: list[dict[str, str]]) -> None:
    """Each flag against `root`, once per set of registry choices (one per policy type of the plan's models:
    a `--policy.*` flag reaches every model)."""
    for i, flag in enumerate(flags):
        path = flag_path(flag)
        for choices in chosen if path.split(".")[0] == "policy" else chosen[:1]:
            try:
                check_path(root, path, choices)
            except FieldError as error:
                fail(f"{where}[{i}]", f"({flag}): {error}")


def check_flag_fields(plan: Plan) -> None:
    """Raise `PlanError` naming the plan field of the first `train.flags` / `eval.flags` entry or
    `eval.env_flags` key that the installed `lerobot-train` / `lerobot-eval` has no field for, or an
    `eval.env_type` it does not know.

    A `--policy.*` flag is walked in the config class of each model's type (`check_policy_fields` reports
    an unknown type); `--env.*` in the env type the harness passes to `lerobot-eval` (`eval.env_type`,
    unless the flags pick another), and in `lerobot-train`, which gets no env from the harness, in the type
    the flags pick.
    """
    from lerobot.configs.eval import EvalPipelineConfig  # noqa: PLC0415
    from lerobot.configs.policies import PreTrainedConfig  # noqa: PLC0415
    from lerobot.configs.train import TrainPipelineConfig  # noqa: PLC0415
    from lerobot.envs.configs import EnvConfig  # noqa: PLC0415

    import lerobot_meat  # noqa: F401, PLC0415 - registers the "meat" policy type
    import lerobot_meat.envs.configs  # noqa: F401, PLC0415 - registers the lab's env types

    env_types = sorted(EnvConfig.get_known_choices())
    if plan.eval.env_type not in env_types:
        fail(
            "eval.env_type",
            f"must be an env type of the installed LeRobot, one of {env_types}; got {plan.eval.env_type!r}"
            + _hint(plan.eval.env_type, env_types).removesuffix("."),
        )
    known = set(PreTrainedConfig.get_known_choices())
    policy_types = list(dict.fromkeys(m.type for m in plan.models.values() if m.type in known)) or [None]

    def choices(flags: Sequence[str], harness: Mapping[str, str]) -> list[dict[str, str]]:
        # The flags come after the harness's own on the command line, except the policy's type (or path).
        picked = {**harness, **flag_types(flags)}
        return [{**picked, "policy": t} if t else picked for t in policy_types]

    _check_flags("train.flags", plan.train.flags, TrainPipelineConfig, choices(plan.train.flags, {}))
    eval_choices = choices(plan.eval.flags, {"env": plan.eval.env_type})
    for key, value in plan.eval.env_flags.items():
        flag = f"--env.{key}={flag_value(value)}"
        try:
            check_path(EvalPipelineConfig, f"env.{key}", eval_choices[0])
        except FieldError as error:
            fail(f"eval.env_flags.{key}", f"({flag}): {error}")
    _check_flags("eval.flags", plan.eval.flags, EvalPipelineConfig, eval_choices)
