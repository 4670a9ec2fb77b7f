"""The experiment plan: typed dataclasses that draccus decodes from a YAML or JSON file.

A plan names tasks (from `lerobot_meat.tasks`), seeds, what the policy observes
(`lerobot_meat.observation.ObservationSpec`), the scripted dataset to record, the training and evaluation
settings, the routing replay, and the models (policy type + `--policy.*` overrides).

draccus checks the structure (unknown and missing keys, types; see `decoding`); each section's
`__post_init__` checks the values, and `Plan.__post_init__` what spans sections (tasks against observation,
models against each other). Every error is a `PlanError` whose message names the plan field:
"plan field 'eval.n_episodes' must be ...".
"""

from __future__ import annotations

import fnmatch
import json
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from lerobot_meat.experiments.decoding import Int, Number, PlanError, Str, decode, fail
from lerobot_meat.experiments.sections import (
    NAME_PATTERN,
    RESERVED_POLICY_FLAGS,
    SUCCESS_SUMMARIES,
    ChunkErrorSpec,
    DatasetSpec,
    EvalSpec,
    ExecutorSpec,
    ModelSpec,
    RoutingSpec,
    TrainSpec,
    check_flags,
)
from lerobot_meat.observation import ObservationSpec
from lerobot_meat.tasks import TASKS

# MEATConfig's defaults for the fields the FLOP match needs, used when a plan leaves them out. Checked
# against MEATConfig by the tests, so that reading a plan does not import LeRobot's policies.
MEAT_DEFAULTS = {"dim_feedforward": 3200, "top_k": 2, "n_shared_experts": 1}
# The baseline a plan gets when it names none: "act" when that is one of its models. A written
# `baseline: null` means no baseline, so "not written" needs a value of its own; model names cannot hold
# spaces, so this one never names a model.
AUTO_BASELINE = "act if it is a model"


def flop_matched_feedforward(meat_flags: Mapping[str, Any]) -> int:
    """A dense FFN as wide as MEAT's active experts: ff * (top_k + n_shared_experts).

    Each token runs top_k routed experts and the shared ones, all `dim_feedforward` wide, so a dense FFN of
    that total width has the same multiply-accumulates per token (router excluded, it is dim x n_experts).
    """
    values = {key: int(meat_flags.get(key, default)) for key, default in MEAT_DEFAULTS.items()}
    return values["dim_feedforward"] * (values["top_k"] + values["n_shared_experts"])


@dataclass(frozen=True)
class Run:
    """One (task, model, seed) of a plan: the unit an executor runs."""

    task: str
    model: str
    seed: int

    @property
    def id(self) -> str:
        return f"{self.task}/{self.model}/seed_{self.seed}"


def select_runs(runs: Sequence[Run], only: Sequence[str] | None) -> list[Run]:
    """Runs whose id (`task/model/seed_N`) matches any of the glob patterns (all when none are given)."""
    if not only:
        return list(runs)
    return [run for run in runs if any(fnmatch.fnmatchcase(run.id, pattern) for pattern in only)]


# --- the plan ---------------------------------------------------------------------------------------------
@dataclass
class Plan:
    """A whole plan file. After construction the defaults that depend on other fields are filled in."""

    name: Str
    tasks: list[Str]
    seeds: list[Int]
    train: TrainSpec
    eval: EvalSpec
    models: dict[str, ModelSpec]
    description: Str = ""
    output_dir: Path | None = None  # None: outputs/experiments/<name>
    # `observation.shadows` follows `dataset.shadows`, where plans spell the recorder's render option.
    observation: ObservationSpec = field(default_factory=ObservationSpec)
    dataset: DatasetSpec = field(default_factory=DatasetSpec)
    routing: RoutingSpec = field(default_factory=RoutingSpec)
    chunk_error: ChunkErrorSpec = field(default_factory=ChunkErrorSpec)
    policy_flags: dict[str, Any] = field(default_factory=dict)  # every model's `--policy.*` flags
    baseline: Str | None = AUTO_BASELINE  # compared with every other model
    comparisons: list[list[Str]] = field(default_factory=list)  # more [model, reference] pairs
    timeout_s: Number | None = None  # per command
    # Table 2's "highest | average" success: over the seeds' final checkpoints ("seeds"), or over each seed's
    # evaluated checkpoints ("checkpoints", needs eval.every); None: no Table 2.
    success_summary: Str | None = None
    # task -> `--policy.*` flags of that task's runs, over `policy_flags` and under a model's own (e.g. the
    # paper's Table 9 chunk size per task).
    task_policy_flags: dict[str, dict[str, Any]] = field(default_factory=dict)
    executor: ExecutorSpec = field(default_factory=ExecutorSpec)
    # group name -> registry tasks recorded into one dataset, trained on together and evaluated one by one;
    # a group's name stands in `tasks` for its runs (MetaWorld tasks only: their recorder takes several).
    task_groups: dict[str, list[Str]] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if not NAME_PATTERN.match(self.name):
            fail("name", f"may hold only letters, digits, '_', '.', '-', got {self.name!r}")
        self.output_dir = Path(self.output_dir or f"outputs/experiments/{self.name}")
        self._check_task_groups()
        self._check_tasks_and_seeds()
        self.observation.shadows = self.dataset.shadows
        for task in self.evaluated_tasks():
            try:
                self.observation.validate(TASKS[task], prefix="observation.")
            except ValueError as error:
                raise PlanError(f"plan field 'observation' does not fit task {task!r}: {error}") from error
        if isinstance(self.eval.episode_length, Mapping):
            unknown = sorted(set(self.eval.episode_length) - set(self.evaluated_tasks()))
            if unknown:
                fail("eval.episode_length", f"names task(s) {unknown} that are not evaluated")
        if self.eval.device is None:
            self.eval.device = self.train.device
        self._check_models()
        self._check_chunk_error()
        if self.dataset.subtasks is not None and set(self.tasks) != {"franka_kitchen"}:
            fail("dataset.subtasks", f"is for franka_kitchen plans only; this plan's tasks are {self.tasks}")
        if self.baseline == AUTO_BASELINE:
            self.baseline = "act" if "act" in self.models else None
        if self.baseline is not None and self.baseline not in self.models:
            fail("baseline", f"must name a model, got {self.baseline!r} (models: {sorted(self.models)})")
        for i, pair in enumerate(self.comparisons):
            if not (len(pair) == 2 and all(p in self.models for p in pair) and pair[0] != pair[1]):
                fail(
                    f"comparisons[{i}]",
                    f"must be [model, reference] of two different models from {sorted(self.models)}, "
                    f"got {pair!r}",
                )
        if self.timeout_s is not None and self.timeout_s <= 0:
            fail("timeout_s", f"must be a positive number of seconds, got {self.timeout_s!r}")
        if self.success_summary is not None and self.success_summary not in SUCCESS_SUMMARIES:
            fail(
                "success_summary",
                f"must be one of {list(SUCCESS_SUMMARIES)} or null, got {self.success_summary!r}",
            )
        if self.success_summary == "checkpoints" and self.eval.every is None:
            fail("success_summary", "is 'checkpoints', which needs eval.every (the checkpoints to evaluate)")
        if self.eval.every is not None and self.train.steps % self.eval.every:
            fail("eval.every", f"must divide train.steps ({self.train.steps}), got {self.eval.every}")
        self._check_sources()
        self._check_task_flags()

    def _check_task_groups(self) -> None:
        for name, members in self.task_groups.items():
            where = f"task_groups.{name}"
            if name in TASKS or not NAME_PATTERN.match(name):
                fail("task_groups", f"has the name {name!r}: a group's name is not a registry task's, and "
                     "holds only letters, digits, '_', '.', '-'")  # fmt: skip
            unknown = [task for task in members if task not in TASKS]
            if unknown or len(members) < 2 or len(set(members)) != len(members):
                fail(where, f"must list two or more distinct registry tasks, got {members}")
            env_types = {TASKS[task].env_type for task in members}
            if env_types != {"mw_state"}:
                fail(where, f"must hold MetaWorld tasks (env type mw_state) only, got {sorted(env_types)}")
        if self.task_groups and self.eval.every is not None:
            fail("eval.every", "evaluates intermediate checkpoints, which task groups do not support yet")
        if self.dataset.task_code and any(
            TASKS[member].env_type != "mw_state" for task in self.tasks for member in self.members(task)
            if member in TASKS
        ):  # fmt: skip
            fail("dataset.task_code", "is for MetaWorld tasks (env type mw_state) only")

    def members(self, task: str) -> list[str]:
        """The registry tasks a plan task stands for: a group's members, or the task itself."""
        return list(self.task_groups.get(task, [task]))

    def evaluated_tasks(self) -> list[str]:
        """Every registry task some run is evaluated on, in plan order."""
        return list(dict.fromkeys(member for task in self.tasks for member in self.members(task)))

    def member_key(self, task: str, member: str) -> str:
        """The results key of the episodes of plan task `task`'s runs evaluated on `member`: the task itself,
        or `<group>/<member>` for a group's member, since the same registry task may also be a plan task of
        its own, or a member of another group, whose runs trained on other data."""
        return member if member == task else f"{task}/{member}"

    def result_keys(self) -> list[str]:
        """The keys of the plan's results, in order: each task's own; each group's members
        (`<group>/<member>`), then the group itself (its members' episodes pooled)."""
        return [
            key
            for task in self.tasks
            for key in dict.fromkeys([*(self.member_key(task, m) for m in self.members(task)), task])
        ]

    def task_spec(self, key: str):
        """The registry task whose stages a results key uses: a task's own, a group member's, a group's first
        member's (the members of a group share their stages)."""
        group, _, member = key.partition("/")
        return TASKS[member] if member else TASKS[self.members(group)[0]]

    def _check_task_flags(self) -> None:
        unknown = sorted(set(self.task_policy_flags) - set(self.tasks))
        if unknown:
            fail("task_policy_flags", f"names task(s) {unknown} that are not in 'tasks'")
        for task, flags in self.task_policy_flags.items():
            check_flags(f"task_policy_flags.{task}", flags)
            for reserved in RESERVED_POLICY_FLAGS:
                if reserved in flags:
                    fail(f"task_policy_flags.{task}", f"sets {reserved!r}, which the harness sets")

    def _check_sources(self) -> None:
        unknown = sorted(set(self.dataset.source) - set(self.tasks))
        if unknown:
            fail("dataset.source", f"names task(s) {unknown} that are not in 'tasks'")
        for task in self.tasks:
            if task in TASKS and TASKS[task].env_type == "robomimic" and task not in self.dataset.source:
                fail(
                    "dataset.source", f"has no file for {task!r}: RoboMimic tasks are converted, not scripted"
                )

    def eval_steps(self) -> list[int]:
        """The training steps whose checkpoints are evaluated, the final one last."""
        every = self.eval.every or self.train.steps
        return list(range(every, self.train.steps + 1, every))

    def _check_chunk_error(self) -> None:
        if not self.chunk_error.enabled:
            return
        converted = sorted(set(self.tasks) & set(self.dataset.source))
        if converted:
            fail("chunk_error.enabled", f"needs scripted demonstrations; tasks {converted} are converted")
        heldout = range(self.chunk_error.seed, self.chunk_error.seed + self.chunk_error.episodes)
        for name, used in (
            ("dataset", range(self.dataset.seed, self.dataset.seed + self.dataset.num_episodes)),
            ("eval", range(self.eval.seed, self.eval.seed + self.eval.n_episodes)),
        ):
            if heldout.start < used.stop and used.start < heldout.stop:
                fail(
                    "chunk_error.seed",
                    f"gives held-out seeds {heldout.start}..{heldout.stop - 1}, which overlap the {name} "
                    f"seeds {used.start}..{used.stop - 1}",
                )

    def _check_tasks_and_seeds(self) -> None:
        if not self.tasks:
            fail("tasks", "must be a non-empty list")
        for task in self.tasks:
            if task not in TASKS and task not in self.task_groups:
                fail("tasks", f"holds {task!r}, neither a task of {sorted(TASKS)} nor one of task_groups")
        if len(set(self.tasks)) != len(self.tasks):
            fail("tasks", f"has duplicates: {self.tasks}")
        if not self.seeds:
            fail("seeds", "must be a non-empty list of integers")
        for i, seed in enumerate(self.seeds):
            if seed < 0:
                fail(f"seeds[{i}]", f"must be >= 0, got {seed}")
        if len(set(self.seeds)) != len(self.seeds):
            fail("seeds", f"has duplicates: {self.seeds}")

    def _check_models(self) -> None:
        if not self.models:
            fail("models", "must be a non-empty mapping name -> model")
        check_flags("policy_flags", self.policy_flags)
        for reserved in RESERVED_POLICY_FLAGS:
            if reserved in self.policy_flags:
                fail("policy_flags", f"sets {reserved!r}, which the harness sets")
        for name, model in self.models.items():
            where = f"models.{name}"
            if not NAME_PATTERN.match(name):
                fail("models", f"has the name {name!r}; names may hold only letters, digits, '_', '.', '-'")
            if not model.type:
                fail(f"{where}.type", "must be a non-empty string")
            check_flags(f"{where}.flags", model.flags)
            for reserved in RESERVED_POLICY_FLAGS:
                if reserved in model.flags:
                    fail(f"{where}.flags", f"sets {reserved!r}, which the harness sets")
            if model.start_from is not None:
                self._check_start_from(name, model)
            if model.flop_match is None:
                continue
            target = self.models.get(model.flop_match)
            if target is None:
                fail(f"{where}.flop_match", f"must name a meat model, got {model.flop_match!r}")
            if target.type != "meat":
                fail(
                    f"{where}.flop_match",
                    f"must name a meat model, got {model.flop_match!r} (a {target.type!r} model)",
                )
            if model.type == "meat":
                fail(f"{where}.flop_match", "is for dense models; a meat model must not set it")
            if target.start_from is not None:
                fail(f"{where}.flop_match", f"names {model.flop_match!r}, whose width is its checkpoint's")
            if "dim_feedforward" in model.flags:
                fail(f"{where}.flop_match", "and flags.dim_feedforward are both set; set one of them")

    def _check_start_from(self, name: str, model: ModelSpec) -> None:
        where, names = f"models.{name}.start_from", list(self.models)
        source = self.models.get(model.start_from)
        if source is None or names.index(model.start_from) >= names.index(name):
            fail(
                where,
                f"must name a model listed before {name!r} (its runs go first), got {model.start_from!r}",
            )
        if model.type != source.type and (model.type, source.type) != ("meat", "act"):
            fail(
                where,
                f"names a {source.type} model; a {model.type} model continues one of its own type, and a "
                "meat model may also start from an act one (upcycling)",
            )
        if model.flop_match is not None:
            fail(
                where,
                "and flop_match are both set; a model that starts from a checkpoint has its architecture",
            )
        if not model.upcycles(self.models) and model.flags:
            fail(
                f"models.{name}.flags",
                "must be empty: a continued checkpoint keeps its architecture and options",
            )
        if model.upcycles(self.models):
            from lerobot_meat.upcycling.cli import MEAT_FLAGS  # noqa: PLC0415 - only for upcycling models

            unknown = sorted(set(model.flags) - set(MEAT_FLAGS))
            if unknown:
                fail(
                    f"models.{name}.flags",
                    f"sets {unknown}, which upcycling takes from the ACT checkpoint; lerobot-meat-upcycle "
                    f"sets {list(MEAT_FLAGS)}",
                )

    def model_flags(self, model: str, task: str | None = None) -> dict[str, Any]:
        """A model's `--policy.*` flags: the plan's `policy_flags`, the task's `task_policy_flags`, the
        model's own, then the FLOP match."""
        spec = self.models[model]
        flags = {**self.policy_flags, **self.task_policy_flags.get(task, {}), **spec.flags}
        if spec.flop_match is not None:
            flags["dim_feedforward"] = flop_matched_feedforward(self.model_flags(spec.flop_match, task))
        return flags

    def comparison_pairs(self) -> list[tuple[str, str]]:
        """(model, reference) pairs: every model against the baseline, then the listed comparisons."""
        pairs = [(name, self.baseline) for name in self.models if self.baseline and name != self.baseline]
        for model, reference in self.comparisons:
            if (model, reference) not in pairs:
                pairs.append((model, reference))
        return pairs

    def runs(self) -> list[Run]:
        """Every (task, model, seed), task-major so that one task's dataset serves its runs back to back."""
        return [Run(task, model, seed) for task in self.tasks for model in self.models for seed in self.seeds]

    def records_routing(self, run: Run) -> bool:
        return self.routing.enabled and self.models[run.model].type == "meat"

    def to_dict(self) -> dict[str, Any]:
        """The plan with every default written out; `parse_plan` reads it back to an equal plan."""
        # asdict, not draccus.encode: encode's handling of postponed annotations differs between versions.
        data = asdict(self)
        data["output_dir"] = str(self.output_dir)
        del data["observation"]["shadows"]  # written as dataset.shadows
        return data


# --- reading a plan ---------------------------------------------------------------------------------------
def load_plan(path: Path | str) -> Plan:
    """Read a YAML (.yaml/.yml) or JSON plan and validate it; `PlanError` names the bad field."""
    path = Path(path)
    text = path.read_text()
    if path.suffix in (".yaml", ".yml"):
        import yaml

        try:
            data = yaml.safe_load(text)
        except yaml.YAMLError as error:
            raise PlanError(f"{path}: not valid YAML: {error}") from error
    else:
        try:
            data = json.loads(text)
        except json.JSONDecodeError as error:
            raise PlanError(f"{path}: not valid JSON: {error}") from error
    return parse_plan(data)


def parse_plan(data: Any) -> Plan:
    """Decode and validate a plan given as a dict (what `load_plan` reads)."""
    observation = data.get("observation") if isinstance(data, Mapping) else None
    if isinstance(observation, Mapping) and "shadows" in observation:
        fail("observation.shadows", "is not a plan field: the recorder's shadows are 'dataset.shadows'")
    return decode(Plan, data)
