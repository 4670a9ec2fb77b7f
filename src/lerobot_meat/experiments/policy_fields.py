"""A plan's policy types and `--policy.*` flag names checked against the installed LeRobot's policy configs.

Kept out of `plan`, which reads a plan without importing LeRobot's policies: this imports their config
classes (no weights, no model), so `validate`, `run` and `--dry_run=true` refuse a misspelt type or flag
before anything is recorded, instead of the train stage failing hours later.
"""

from __future__ import annotations

import contextlib
import dataclasses
import difflib
import logging
import re
from collections.abc import Iterable, Iterator

from lerobot_meat.experiments.commands import flag_value
from lerobot_meat.experiments.decoding import fail
from lerobot_meat.experiments.plan import Plan


def _hint(word: str, allowed: Iterable[str]) -> str:
    close = difflib.get_close_matches(word, list(allowed), n=1)
    return f"; did you mean {close[0]!r}?" if close else "."


@contextlib.contextmanager
def _quiet_warnings() -> Iterator[None]:
    # Building a config warns about the device it would pick; here nothing runs on it.
    previous = logging.root.manager.disable
    logging.disable(logging.WARNING)
    try:
        yield
    finally:
        logging.disable(previous)


def _flag_source(plan: Plan, model: str, task: str, message: str) -> str:
    """The plan field that set the flag a config's error names in backticks (its last setter wins, as in
    `Plan.model_flags`), else the model."""
    for key in re.findall(r"`(\w+)`", message):
        for where, flags in (
            (f"models.{model}.flags", plan.models[model].flags),
            (f"task_policy_flags.{task}", plan.task_policy_flags.get(task, {})),
            ("policy_flags", plan.policy_flags),
        ):
            if key in flags:
                return f"{where}.{key}"
    return f"models.{model}"


def _check_values(plan: Plan, name: str, config_class: type) -> None:
    """Parse the model's flags of every task as `lerobot-train` parses `--policy.*` (draccus, then the
    config's own checks), so a bad value fails here."""
    import draccus  # noqa: PLC0415

    for task in plan.tasks:
        args = [f"--{key}={flag_value(value)}" for key, value in plan.model_flags(name, task).items()]
        try:
            with _quiet_warnings():
                draccus.parse(config_class, args=args)
        except (Exception, SystemExit) as error:
            # A ParsingError says only that the class could not be built; the config's own ValueError,
            # which names the field, is its cause. A DecodingError names the field itself.
            wrapped = isinstance(error, draccus.utils.ParsingError) and not isinstance(
                error, draccus.utils.DecodingError
            )
            cause = error.__cause__ if wrapped and error.__cause__ is not None else error
            message = " ".join(str(cause).split())
            fail(
                _flag_source(plan, name, task, message),
                f"is refused by {config_class.__name__} (model {name!r}, task {task}): {message}",
            )


def check_policy_fields(plan: Plan) -> None:
    """Raise `PlanError` naming the plan field of the first model type LeRobot does not know, the first
    `--policy.*` flag its model's config class has no field for (a flag of `policy_flags` or
    `task_policy_flags` reaches every model, so it must fit each one's type), or the first value that
    config refuses."""
    from lerobot.configs.policies import PreTrainedConfig  # noqa: PLC0415

    import lerobot_meat  # noqa: F401, PLC0415 - registers the "meat" type

    known = sorted(PreTrainedConfig.get_known_choices())
    for name, model in plan.models.items():
        if model.type not in known:
            fail(
                f"models.{name}.type",
                f"must be a policy type of the installed LeRobot, one of {known}; got {model.type!r}"
                + _hint(model.type, known).removesuffix("."),
            )
        config_class = PreTrainedConfig.get_choice_class(model.type)
        fields = sorted(field.name for field in dataclasses.fields(config_class) if field.init)
        sources = [
            ("policy_flags", plan.policy_flags),
            *((f"task_policy_flags.{task}", flags) for task, flags in plan.task_policy_flags.items()),
            (f"models.{name}.flags", model.flags),
        ]
        for where, flags in sources:
            for key in flags:
                if key.split(".")[0] not in fields:
                    fail(
                        f"{where}.{key}",
                        f"is not a field of {config_class.__name__} (--policy.type={model.type}, model "
                        f"{name!r}){_hint(key, fields)} Its fields: {', '.join(fields)}",
                    )
        continued = model.start_from is not None and plan.models[model.start_from].type == model.type
        if not continued:  # a continued run takes its checkpoint's config, not these flags
            _check_values(plan, name, config_class)
