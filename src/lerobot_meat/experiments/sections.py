"""The plan's sections as typed specs: `dataset`, `train`, `eval`, `routing`, `chunk_error`, `models` and
`executor`, each checking its own values in `__post_init__` (what spans sections is `plan.Plan`'s).

Every error is a `PlanError` naming the plan field.
"""

from __future__ import annotations

import re
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from lerobot_meat.experiments.decoding import Bool, Int, Number, Str, fail

NAME_PATTERN = re.compile(r"^[A-Za-z0-9_.-]+$")
FLAG_NAME_PATTERN = re.compile(r"^[A-Za-z_][A-Za-z0-9_.]*$")
# Flags the harness sets itself; a plan setting them too would be silently overridden or clash.
RESERVED_POLICY_FLAGS = ("type", "path", "device", "push_to_hub")
# Env types whose config takes the plan's observation block (cameras, image size, environment state).
OBSERVED_ENV_TYPES = ("aloha_fast", "robomimic", "franka_kitchen", "mw_state")
# How Table 2's "highest | average" success is taken (`success_summary`; see `aggregate.table2_row`).
SUCCESS_SUMMARIES = ("seeds", "checkpoints")


def _at_least(section: str, spec: Any, **minimums: int) -> None:
    for name, minimum in minimums.items():
        value = getattr(spec, name)
        if value is not None and value < minimum:
            fail(f"{section}.{name}", f"must be >= {minimum}, got {value}")


def check_flags(field_name: str, flags: Mapping[str, Any]) -> None:
    """Flags are `name -> value`, rendered as `--policy.name=value` / `--env.name=value`."""
    for key, value in flags.items():
        if not FLAG_NAME_PATTERN.match(key):
            fail(field_name, f"has a bad flag name {key!r}")
        if isinstance(value, Mapping):
            fail(
                f"{field_name}.{key}",
                f"must not be a mapping (nested flags are not supported), got {value!r}",
            )


@dataclass
class DatasetSpec:
    """`dataset:` the demonstrations of each task: recorded once by `lerobot-meat-scripted`, or converted
    from a `source` file."""

    num_episodes: Int = 50
    episode_length: Int | None = None  # None: the task's demonstration length
    seed: Int = 0  # episode i uses seed + i
    only_success: Bool = False
    shadows: Bool = True
    # franka_kitchen: complete, partial or a comma-separated list (the recorder's `--subtasks`, a list
    # passed as one); None: the recorder's default
    subtasks: Str | None = None
    # task -> a robomimic HDF5 file, converted by `lerobot-meat-convert --format=robomimic` (its first
    # `num_episodes` demos of `filter_key`) instead of recording scripted demonstrations; RoboMimic tasks
    # need one.
    source: dict[str, Str] = field(default_factory=dict)
    filter_key: Str | None = None
    num_workers: Int = 0  # threads of the conversion (`lerobot-meat-convert --num_workers`)
    # MetaWorld: the task's one-hot code in the environment state, recorded and evaluated alike
    task_code: Bool = False

    def __post_init__(self) -> None:
        _at_least("dataset", self, num_episodes=1, episode_length=1, seed=0, num_workers=0)


@dataclass
class TrainSpec:
    """`train:` the `lerobot-train` settings shared by every run."""

    steps: Int
    batch_size: Int = 8
    num_workers: Int = 0
    log_freq: Int = 100
    device: Str = "cpu"
    flags: list[Str] = field(default_factory=list)  # extra `--name=value` arguments, verbatim

    def __post_init__(self) -> None:
        _at_least("train", self, steps=1, batch_size=1, num_workers=0, log_freq=1)
        if not all(flag.startswith("--") for flag in self.flags):
            fail("train.flags", f"must be a list of '--name=value' strings, got {self.flags!r}")


@dataclass
class EvalSpec:
    """`eval:` the `lerobot-eval` settings; `seed` is the same for every run, so every model meets the same
    evaluation episodes."""

    n_episodes: Int
    seed: Int
    batch_size: Int = 10
    env_type: Str = "aloha_fast"
    # One length for every task, or task -> length; None is the env's default.
    episode_length: Int | dict[str, Int | None] | None = None
    env_flags: dict[str, Any] = field(default_factory=dict)
    device: Str | None = None  # None: train.device
    # Also evaluate the checkpoints saved every this many training steps (None: the final one only).
    every: Int | None = None
    flags: list[Str] = field(default_factory=list)  # extra `--name=value` lerobot-eval arguments, verbatim

    def __post_init__(self) -> None:
        _at_least("eval", self, n_episodes=1, seed=0, batch_size=1, every=1)
        if not all(flag.startswith("--") for flag in self.flags):
            fail("eval.flags", f"must be a list of '--name=value' strings, got {self.flags!r}")
        if isinstance(self.episode_length, Mapping):
            for task, length in self.episode_length.items():
                if length is not None and length < 1:
                    fail(f"eval.episode_length.{task}", f"must be >= 1, got {length}")
        else:
            _at_least("eval", self, episode_length=1)
        check_flags("eval.env_flags", self.env_flags)
        # The observation block and the harness set these (dataset and env must agree), so setting them
        # here as well is an error rather than a silent override.
        managed = {"type", "task", "episode_length"}
        if self.env_type in OBSERVED_ENV_TYPES:
            managed |= {"cameras", "environment_state", "observation_height", "observation_width"}
        if self.env_type == "aloha_fast":
            managed |= {"shadows"}
        if self.env_type == "franka_kitchen":
            managed |= {"tasks_to_complete"}  # follows dataset.subtasks
        if self.env_type == "mw_state":
            managed |= {"task_code"}  # follows dataset.task_code
        clash = sorted(managed & set(self.env_flags))
        if clash:
            fail("eval.env_flags", f"sets {clash}, which the harness sets (observation / eval keys)")
        # lerobot-eval builds batch_size envs; more than n_episodes only costs memory.
        self.batch_size = min(self.batch_size, self.n_episodes)

    def episode_length_for(self, task: str) -> int | None:
        if isinstance(self.episode_length, Mapping):
            return self.episode_length.get(task)
        return self.episode_length


@dataclass
class RoutingSpec:
    """`routing:` the `lerobot-meat-routing` dataset replay of MEAT runs (Table 3)."""

    enabled: Bool = True
    episodes: Int = 5
    max_steps: Int | None = None

    def __post_init__(self) -> None:
        _at_least("routing", self, episodes=1, max_steps=1)


@dataclass
class ChunkErrorSpec:
    """`chunk_error:` held-out chunk error of every run's final checkpoint (`lerobot-meat-chunk-error`), on
    scripted episodes recorded once per task on seeds `seed .. seed + episodes - 1`, disjoint from the
    training and evaluation seeds."""

    enabled: Bool = False
    episodes: Int = 20
    seed: Int = 200_000
    batch_size: Int = 32

    def __post_init__(self) -> None:
        _at_least("chunk_error", self, episodes=1, seed=0, batch_size=1)


@dataclass
class ModelSpec:
    """`models.<name>:` a policy type and its own `--policy.*` flags (on top of the plan's `policy_flags`).

    `flop_match: <meat model>` makes a dense model as wide as that MEAT model's active experts.

    `start_from: <model>` trains from that model's final checkpoint of the same task and seed, for
    `train.steps` more steps with a fresh optimizer; the architecture is the checkpoint's. A model of the
    source's type continues it (`lerobot-train --policy.path`, no `flags`); a MEAT model starting from an ACT
    one upcycles it first (`lerobot-meat-upcycle`, with the model's `flags` as MEAT's options). The source
    must be listed earlier: its runs go first.

    Both are checked by `Plan.__post_init__`, which knows the model's name and the other models.
    """

    type: Str
    flags: dict[str, Any] = field(default_factory=dict)
    flop_match: Str | None = None
    start_from: Str | None = None
    description: Str = ""

    def upcycles(self, models: Mapping[str, ModelSpec]) -> bool:
        """Whether this model starts from a checkpoint of another policy type (a MEAT from an ACT)."""
        return self.start_from is not None and models[self.start_from].type != self.type


EXECUTOR_TYPES = ("local", "ray")


@dataclass
class ExecutorSpec:
    """`executor:` where the runs go by default; `lerobot-meat-experiment run`'s flags override it.

    `local` runs them one after another here; `ray` on a Ray cluster (the `ray` extra), every run reserving
    `cpus_per_run` CPUs and `gpus_per_run` GPUs (None: 1 when `train.device` is CUDA, else 0), at most
    `max_parallel` submitted at once (None: all).
    """

    type: Str = "local"
    ray_address: Str | None = None
    gpus_per_run: Number | None = None
    cpus_per_run: Number = 1
    max_parallel: Int | None = None

    def __post_init__(self) -> None:
        if self.type not in EXECUTOR_TYPES:
            fail("executor.type", f"must be one of {list(EXECUTOR_TYPES)}, got {self.type!r}")
        if self.gpus_per_run is not None and self.gpus_per_run < 0:
            fail("executor.gpus_per_run", f"must be >= 0, got {self.gpus_per_run}")
        if self.cpus_per_run <= 0:
            fail("executor.cpus_per_run", f"must be > 0, got {self.cpus_per_run}")
        _at_least("executor", self, max_parallel=1)
