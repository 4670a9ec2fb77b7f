"""A plan's policy types and `--policy.*` flag names checked against the installed LeRobot's policy configs.

Kept out of `plan`, which reads a plan without importing LeRobot's policies: this imports their config
classes (no weights, no model), so `validate`, `run` and `--dry-run` refuse a misspelt type or flag before
anything is recorded, instead of the train stage failing hours later.
"""

from __future__ import annotations

import dataclasses
import difflib
from collections.abc import Iterable

from lerobot_meat.experiments.decoding import fail
from lerobot_meat.experiments.plan import Plan


def _hint(word: str, allowed: Iterable[str]) -> str:
    close = difflib.get_close_matches(word, list(allowed), n=1)
    return f"; did you mean {close[0]!r}?" if close else "."


def check_policy_fields(plan: Plan) -> None:
    """Raise `PlanError` naming the plan field of the first model type LeRobot does not know, or the first
    `--policy.*` flag its model's config class has no field for (a flag of `policy_flags` or
    `task_policy_flags` reaches every model, so it must fit each one's type)."""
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
