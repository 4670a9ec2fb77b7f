"""`lerobot-meat-experiment`: a resumable experiment harness for MEAT against ACT (paper Tables 1 and 3).

A declarative plan (YAML or JSON) names tasks, the scripted dataset to record, the observation setup,
models (policy type + `--policy.*` overrides), seeds, training and evaluation settings. For every
(task, model, seed) run the harness calls LeRobot's real CLIs as subprocesses:

    lerobot-meat-scripted   once per task (skipped when the dataset exists)
    lerobot-train           --seed=<run seed>
    lerobot-eval            --seed=<plan eval seed>: the same evaluation episodes for every model
    lerobot-meat-routing    MEAT runs only, replaying a few dataset episodes

Each run has its own directory (`<output_dir>/runs/<task>/<model>/seed_<seed>/`) with the resolved
commands (`commands.json`), the stdout/stderr of every command, `eval_info.json`, `routing/` and a
`status.json` (done / failed with the error). A run whose `status.json` says done is skipped, and inside a
failed run every stage whose output exists is skipped, so a plan can be finished across several sittings.
A failing run is recorded and the plan goes on.

    lerobot-meat-experiment run examples/plans/cpu_transfer_cube.yaml [--only 'transfer_cube/meat*/*']
    lerobot-meat-experiment run PLAN --dry-run          # print the commands, run nothing
    lerobot-meat-experiment aggregate PLAN              # results.md / results.json from what exists
    lerobot-meat-experiment validate PLAN

Aggregation (`aggregate_results`, a pure function) gives Table 1 (stage rates, mean ± std over seeds,
via `evaluation.stage_success.aggregate_runs`), Table 3 (routing figures of MEAT runs, mean ± std over
seeds) and, for every comparison, the difference in final-stage success with a bootstrap 95% interval
(`bootstrap_difference`).
"""

from __future__ import annotations

import argparse
import dataclasses
import fnmatch
import json
import os
import re
import shlex
import shutil
import subprocess
import sys
import time
from collections.abc import Callable, Mapping, Sequence
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

import numpy as np

from lerobot_meat.evaluation.stage_success import aggregate_runs, max_rewards_from_eval_info
from lerobot_meat.tasks import ALOHA_CAMERAS, TASKS

# Plan task name -> gym task id; the plan's task names are the scripted recorder's and Table 1's.
TASK_IDS = {name: spec.gym_id for name, spec in TASKS.items()}
CAMERA_NAMES = ALOHA_CAMERAS
MAX_STAGE = 4
NAME_PATTERN = re.compile(r"^[A-Za-z0-9_.-]+$")
BOOTSTRAP_SAMPLES = 10_000
BOOTSTRAP_SEED = 0
CHECKPOINT = Path("train") / "checkpoints" / "last" / "pretrained_model"
# MEATConfig's defaults for the fields the FLOP match needs, used when a plan leaves them out. Checked
# against MEATConfig by tests/test_experiment.py, so the plan loader need not import LeRobot.
MEAT_DEFAULTS = {"dim_feedforward": 3200, "top_k": 2, "n_shared_experts": 1}


class PlanError(ValueError):
    """An invalid plan; the message names the offending field."""


# --- the plan ------------------------------------------------------------------------------------------
@dataclasses.dataclass
class Observation:
    cameras: list[str]
    image_height: int
    image_width: int
    environment_state: bool


@dataclasses.dataclass
class DatasetSpec:
    num_episodes: int
    episode_length: int | None
    seed: int
    only_success: bool
    shadows: bool


@dataclasses.dataclass
class TrainSpec:
    steps: int
    batch_size: int
    num_workers: int
    log_freq: int
    device: str
    flags: list[str]


@dataclasses.dataclass
class EvalSpec:
    n_episodes: int
    batch_size: int
    seed: int
    env_type: str
    episode_length: dict[str, int | None]  # per task; None = the env's default
    env_flags: dict[str, Any]
    device: str


@dataclasses.dataclass
class RoutingSpec:
    enabled: bool
    episodes: int
    max_steps: int | None


@dataclasses.dataclass
class ModelSpec:
    name: str
    type: str
    flags: dict[str, Any]  # resolved: plan-wide policy_flags, then the model's, then the FLOP match
    flop_match: str | None = None


@dataclasses.dataclass
class Plan:
    name: str
    output_dir: Path
    tasks: list[str]
    seeds: list[int]
    observation: Observation
    dataset: DatasetSpec
    train: TrainSpec
    eval: EvalSpec
    routing: RoutingSpec
    models: dict[str, ModelSpec]
    baseline: str | None
    comparisons: list[tuple[str, str]]
    timeout_s: float | None
    source: dict  # the plan as written, kept next to the results for provenance


def _check_keys(section: Mapping, field: str, allowed: Sequence[str], required: Sequence[str] = ()) -> None:
    """Unknown keys are errors: a typo (`n_episode`) must not silently fall back to a default."""
    if not isinstance(section, Mapping):
        raise PlanError(f"plan field {field!r} must be a mapping, got {type(section).__name__}")
    unknown = sorted(set(section) - set(allowed))
    if unknown:
        raise PlanError(f"plan field {field!r}: unknown key(s) {unknown}; allowed: {sorted(allowed)}")
    missing = [key for key in required if key not in section]
    if missing:
        raise PlanError(f"plan field {field!r}: missing required key(s) {missing}")


def _int(value: Any, field: str, minimum: int | None = None, optional: bool = False) -> int | None:
    if value is None and optional:
        return None
    # bool is an int subclass; `steps: true` is a mistake, not 1.
    if isinstance(value, bool) or not isinstance(value, int):
        raise PlanError(f"plan field {field!r} must be an integer, got {value!r}")
    if minimum is not None and value < minimum:
        raise PlanError(f"plan field {field!r} must be >= {minimum}, got {value}")
    return value


def _bool(value: Any, field: str) -> bool:
    if not isinstance(value, bool):
        raise PlanError(f"plan field {field!r} must be true or false, got {value!r}")
    return value


def _str(value: Any, field: str) -> str:
    if not isinstance(value, str) or not value:
        raise PlanError(f"plan field {field!r} must be a non-empty string, got {value!r}")
    return value


def _flags(value: Any, field: str) -> dict[str, Any]:
    """A mapping `name -> value` rendered later as `--policy.name=value` / `--env.name=value`."""
    if value is None:
        return {}
    if not isinstance(value, Mapping):
        raise PlanError(f"plan field {field!r} must be a mapping of flag name -> value, got {value!r}")
    for key, item in value.items():
        if not isinstance(key, str) or not re.fullmatch(r"[A-Za-z_][A-Za-z0-9_.]*", key):
            raise PlanError(f"plan field {field!r}: bad flag name {key!r}")
        if isinstance(item, Mapping):
            raise PlanError(f"plan field '{field}.{key}': nested mappings are not supported, got {item!r}")
    return dict(value)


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
    """Validate a plan given as a dict (what `load_plan` reads) and resolve the models' flags."""
    top_keys = (
        "name",
        "description",
        "output_dir",
        "tasks",
        "seeds",
        "observation",
        "dataset",
        "train",
        "eval",
        "routing",
        "policy_flags",
        "models",
        "baseline",
        "comparisons",
        "timeout_s",
    )
    _check_keys(data, "<plan>", top_keys, required=("name", "tasks", "seeds", "models", "train", "eval"))
    name = _str(data["name"], "name")
    if not NAME_PATTERN.match(name):
        raise PlanError(f"plan field 'name' may hold only letters, digits, '_', '.', '-', got {name!r}")

    tasks = data["tasks"]
    if not isinstance(tasks, list) or not tasks:
        raise PlanError(f"plan field 'tasks' must be a non-empty list, got {tasks!r}")
    for task in tasks:
        if task not in TASK_IDS:
            raise PlanError(f"plan field 'tasks': {task!r} is not one of {sorted(TASK_IDS)}")
    if len(set(tasks)) != len(tasks):
        raise PlanError(f"plan field 'tasks' has duplicates: {tasks}")

    seeds = data["seeds"]
    if not isinstance(seeds, list) or not seeds:
        raise PlanError(f"plan field 'seeds' must be a non-empty list of integers, got {seeds!r}")
    seeds = [_int(seed, f"seeds[{i}]", minimum=0) for i, seed in enumerate(seeds)]
    if len(set(seeds)) != len(seeds):
        raise PlanError(f"plan field 'seeds' has duplicates: {seeds}")

    obs = data.get("observation", {}) or {}
    _check_keys(obs, "observation", ("cameras", "image_height", "image_width", "environment_state"))
    cameras = obs.get("cameras", ["top"])
    if not isinstance(cameras, list) or any(camera not in CAMERA_NAMES for camera in cameras):
        raise PlanError(
            f"plan field 'observation.cameras' must be a list from {list(CAMERA_NAMES)}, got {cameras!r}"
        )
    observation = Observation(
        cameras=list(cameras),
        image_height=_int(obs.get("image_height", 480), "observation.image_height", 1),
        image_width=_int(obs.get("image_width", 640), "observation.image_width", 1),
        environment_state=_bool(obs.get("environment_state", False), "observation.environment_state"),
    )
    if not observation.cameras and not observation.environment_state:
        # ACT needs an image or the environment state; robot state alone is rejected by ACTConfig.
        raise PlanError(
            "plan field 'observation': no cameras and environment_state false; the policy would see "
            "no image and no object pose (set observation.environment_state: true or add a camera)"
        )

    ds = data.get("dataset", {}) or {}
    _check_keys(ds, "dataset", ("num_episodes", "episode_length", "seed", "only_success", "shadows"))
    dataset = DatasetSpec(
        num_episodes=_int(ds.get("num_episodes", 50), "dataset.num_episodes", 1),
        episode_length=_int(ds.get("episode_length"), "dataset.episode_length", 1, optional=True),
        seed=_int(ds.get("seed", 0), "dataset.seed", 0),
        only_success=_bool(ds.get("only_success", False), "dataset.only_success"),
        shadows=_bool(ds.get("shadows", True), "dataset.shadows"),
    )

    tr = data["train"]
    _check_keys(
        tr, "train", ("steps", "batch_size", "num_workers", "log_freq", "device", "flags"), ("steps",)
    )
    extra = tr.get("flags", []) or []
    if not isinstance(extra, list) or not all(
        isinstance(flag, str) and flag.startswith("--") for flag in extra
    ):
        raise PlanError(f"plan field 'train.flags' must be a list of '--name=value' strings, got {extra!r}")
    train = TrainSpec(
        steps=_int(tr["steps"], "train.steps", 1),
        batch_size=_int(tr.get("batch_size", 8), "train.batch_size", 1),
        num_workers=_int(tr.get("num_workers", 0), "train.num_workers", 0),
        log_freq=_int(tr.get("log_freq", 100), "train.log_freq", 1),
        device=_str(tr.get("device", "cpu"), "train.device"),
        flags=list(extra),
    )

    ev = data["eval"]
    eval_keys = ("n_episodes", "batch_size", "seed", "env_type", "episode_length", "env_flags", "device")
    _check_keys(ev, "eval", eval_keys, required=("n_episodes", "seed"))
    n_episodes = _int(ev["n_episodes"], "eval.n_episodes", 1)
    length = ev.get("episode_length")
    if isinstance(length, Mapping):
        unknown = sorted(set(length) - set(tasks))
        if unknown:
            raise PlanError(f"plan field 'eval.episode_length': task(s) {unknown} are not in 'tasks'")
        lengths = {t: _int(length.get(t), f"eval.episode_length.{t}", 1, optional=True) for t in tasks}
    else:
        value = _int(length, "eval.episode_length", 1, optional=True)
        lengths = {t: value for t in tasks}
    env_type = _str(ev.get("env_type", "aloha_fast"), "eval.env_type")
    env_flags = _flags(ev.get("env_flags"), "eval.env_flags")
    # The observation block sets these (dataset and env must agree), so setting them twice is an error.
    managed = {"type", "task", "episode_length"}
    if env_type == "aloha_fast":
        managed |= {"cameras", "environment_state", "observation_height", "observation_width"}
    clash = sorted(managed & set(env_flags))
    if clash:
        raise PlanError(
            f"plan field 'eval.env_flags': {clash} are set by the harness (observation / eval keys)"
        )
    evaluation = EvalSpec(
        n_episodes=n_episodes,
        # lerobot-eval builds batch_size envs; more than n_episodes only wastes memory.
        batch_size=min(_int(ev.get("batch_size", 10), "eval.batch_size", 1), n_episodes),
        seed=_int(ev["seed"], "eval.seed", 0),
        env_type=env_type,
        episode_length=lengths,
        env_flags=env_flags,
        device=_str(ev.get("device", train.device), "eval.device"),
    )

    rt = data.get("routing", {}) or {}
    _check_keys(rt, "routing", ("enabled", "episodes", "max_steps"))
    routing = RoutingSpec(
        enabled=_bool(rt.get("enabled", True), "routing.enabled"),
        episodes=_int(rt.get("episodes", 5), "routing.episodes", 1),
        max_steps=_int(rt.get("max_steps"), "routing.max_steps", 1, optional=True),
    )

    models = _parse_models(data["models"], _flags(data.get("policy_flags"), "policy_flags"))

    baseline = data.get("baseline", "act" if "act" in models else None)
    if baseline is not None and baseline not in models:
        raise PlanError(f"plan field 'baseline': {baseline!r} is not a model (models: {sorted(models)})")
    comparisons = [(name, baseline) for name in models if baseline is not None and name != baseline]
    extra_pairs = data.get("comparisons", []) or []
    if not isinstance(extra_pairs, list):
        raise PlanError(
            f"plan field 'comparisons' must be a list of [model, reference] pairs, got {extra_pairs!r}"
        )
    for i, pair in enumerate(extra_pairs):
        if not (
            isinstance(pair, list)
            and len(pair) == 2
            and all(p in models for p in pair)
            and pair[0] != pair[1]
        ):
            raise PlanError(
                f"plan field 'comparisons[{i}]' must be [model, reference] of two different models "
                f"from {sorted(models)}, got {pair!r}"
            )
        if tuple(pair) not in comparisons:
            comparisons.append((pair[0], pair[1]))

    timeout = data.get("timeout_s")
    if timeout is not None and (
        isinstance(timeout, bool) or not isinstance(timeout, (int, float)) or timeout <= 0
    ):
        raise PlanError(f"plan field 'timeout_s' must be a positive number of seconds, got {timeout!r}")

    return Plan(
        name=name,
        output_dir=Path(data.get("output_dir") or f"outputs/experiments/{name}"),
        tasks=list(tasks),
        seeds=seeds,
        observation=observation,
        dataset=dataset,
        train=train,
        eval=evaluation,
        routing=routing,
        models=models,
        baseline=baseline,
        comparisons=comparisons,
        timeout_s=timeout,
        source=json.loads(json.dumps(data, default=str)),
    )


def _parse_models(raw: Any, common: dict[str, Any]) -> dict[str, ModelSpec]:
    if not isinstance(raw, Mapping) or not raw:
        raise PlanError(f"plan field 'models' must be a non-empty mapping name -> model, got {raw!r}")
    models: dict[str, ModelSpec] = {}
    for name, entry in raw.items():
        field = f"models.{name}"
        if not isinstance(name, str) or not NAME_PATTERN.match(name):
            raise PlanError(
                f"plan field 'models': name {name!r} may hold only letters, digits, '_', '.', '-'"
            )
        _check_keys(entry, field, ("type", "flags", "flop_match", "description"), required=("type",))
        flags = {**common, **_flags(entry.get("flags"), f"{field}.flags")}
        for reserved in ("type", "path", "device", "push_to_hub"):
            if reserved in flags:
                raise PlanError(f"plan field '{field}.flags': {reserved!r} is set by the harness")
        models[name] = ModelSpec(name, _str(entry["type"], f"{field}.type"), flags, entry.get("flop_match"))
    # FLOP-matched dense models, after every model is read so the target's own flags are known.
    for model in models.values():
        if model.flop_match is None:
            continue
        field = f"models.{model.name}.flop_match"
        target = models.get(model.flop_match)
        if target is None or target.type != "meat":
            raise PlanError(f"plan field {field!r} must name a meat model, got {model.flop_match!r}")
        if model.type == "meat":
            raise PlanError(f"plan field {field!r}: a FLOP-matched dense model must not be of type meat")
        if "dim_feedforward" in (raw[model.name].get("flags") or {}):
            raise PlanError(f"plan field {field!r}: set either flop_match or flags.dim_feedforward, not both")
        model.flags["dim_feedforward"] = flop_matched_feedforward(target.flags)
    return models


def flop_matched_feedforward(meat_flags: Mapping[str, Any]) -> int:
    """A dense FFN as wide as MEAT's active experts: ff * (top_k + n_shared_experts).

    Each token runs top_k routed experts and the shared ones, all `dim_feedforward` wide, so a dense FFN of
    that total width has the same multiply-accumulates per token (router excluded, it is dim x n_experts).
    """
    values = {key: int(meat_flags.get(key, default)) for key, default in MEAT_DEFAULTS.items()}
    return values["dim_feedforward"] * (values["top_k"] + values["n_shared_experts"])


# --- commands -------------------------------------------------------------------------------------------
def flag_value(value: Any) -> str:
    """A YAML/JSON value as draccus reads it on LeRobot's command line."""
    if value is None:
        return "null"
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (list, tuple)):
        return json.dumps(list(value))
    return str(value)


def bin_dir() -> Path:
    """The running interpreter's scripts: the CLIs of this very environment, whatever PATH says."""
    return Path(sys.executable).parent


@dataclasses.dataclass(frozen=True)
class Run:
    task: str
    model: str
    seed: int

    @property
    def id(self) -> str:
        return f"{self.task}/{self.model}/seed_{self.seed}"


def plan_runs(plan: Plan) -> list[Run]:
    """Every (task, model, seed), task-major so that one task's dataset serves its runs back to back."""
    return [Run(task, model, seed) for task in plan.tasks for model in plan.models for seed in plan.seeds]


def dataset_root(plan: Plan, output_dir: Path, task: str) -> Path:
    return output_dir / "data" / task


def run_dir(output_dir: Path, run: Run) -> Path:
    return output_dir / "runs" / run.task / run.model / f"seed_{run.seed}"


def record_command(plan: Plan, output_dir: Path, task: str) -> list[str]:
    d, obs = plan.dataset, plan.observation
    cmd = [
        str(bin_dir() / "lerobot-meat-scripted"),
        f"--task={task}",
        f"--root={dataset_root(plan, output_dir, task)}",
        f"--repo-id=local/{task}",
        f"--num-episodes={d.num_episodes}",
        f"--cameras={','.join(obs.cameras) or 'none'}",
        f"--image-height={obs.image_height}",
        f"--image-width={obs.image_width}",
        f"--seed={d.seed}",
        "--overwrite",  # only reached when no complete dataset exists; replaces a broken leftover
    ]
    if obs.environment_state:
        cmd.append("--environment-state")
    if d.episode_length is not None:
        cmd.append(f"--episode-length={d.episode_length}")
    if d.only_success:
        cmd.append("--only-success")
    if not d.shadows:
        cmd.append("--no-shadows")
    return cmd


def train_command(plan: Plan, output_dir: Path, run: Run) -> list[str]:
    model, t = plan.models[run.model], plan.train
    return [
        str(bin_dir() / "lerobot-train"),
        f"--policy.type={model.type}",
        *(f"--policy.{key}={flag_value(value)}" for key, value in model.flags.items()),
        f"--policy.device={t.device}",
        "--policy.push_to_hub=false",
        f"--dataset.repo_id=local/{run.task}",
        f"--dataset.root={dataset_root(plan, output_dir, run.task)}",
        f"--output_dir={run_dir(output_dir, run) / 'train'}",
        f"--seed={run.seed}",
        f"--steps={t.steps}",
        f"--save_freq={t.steps}",  # one checkpoint, the last: evaluation uses nothing else
        f"--batch_size={t.batch_size}",
        f"--num_workers={t.num_workers}",
        f"--log_freq={t.log_freq}",
        "--wandb.enable=false",
        *t.flags,
    ]


def eval_command(plan: Plan, output_dir: Path, run: Run) -> list[str]:
    e, obs = plan.eval, plan.observation
    cmd = [
        str(bin_dir() / "lerobot-eval"),
        f"--policy.path={run_dir(output_dir, run) / CHECKPOINT}",
        f"--policy.device={e.device}",
        f"--env.type={e.env_type}",
        f"--env.task={TASK_IDS[run.task]}",
    ]
    if e.env_type == "aloha_fast":
        # The env renders exactly what the dataset recorded, so the policy gets the features it trained on.
        cmd += [
            f"--env.cameras={flag_value(obs.cameras)}",
            f"--env.environment_state={flag_value(obs.environment_state)}",
            f"--env.observation_height={obs.image_height}",
            f"--env.observation_width={obs.image_width}",
        ]
    if e.episode_length[run.task] is not None:
        cmd.append(f"--env.episode_length={e.episode_length[run.task]}")
    cmd += [f"--env.{key}={flag_value(value)}" for key, value in e.env_flags.items()]
    return cmd + [
        f"--eval.n_episodes={e.n_episodes}",
        f"--eval.batch_size={e.batch_size}",
        f"--seed={e.seed}",  # the same for every model and seed: identical evaluation episodes
        f"--output_dir={run_dir(output_dir, run) / 'eval'}",
    ]


def routing_command(plan: Plan, output_dir: Path, run: Run) -> list[str]:
    r = plan.routing
    cmd = [
        str(bin_dir() / "lerobot-meat-routing"),
        f"--policy.path={run_dir(output_dir, run) / CHECKPOINT}",
        "--source=dataset",
        f"--dataset.repo_id=local/{run.task}",
        f"--dataset.root={dataset_root(plan, output_dir, run.task)}",
        f"--episodes={r.episodes}",
        f"--device={plan.eval.device}",
        f"--output-dir={run_dir(output_dir, run) / 'routing'}",
        "--no-progress",
    ]
    if r.max_steps is not None:
        cmd.append(f"--max-steps={r.max_steps}")
    return cmd


def wants_routing(plan: Plan, run: Run) -> bool:
    return plan.routing.enabled and plan.models[run.model].type == "meat"


def run_commands(plan: Plan, output_dir: Path, run: Run) -> dict[str, list[str]]:
    commands = {"train": train_command(plan, output_dir, run), "eval": eval_command(plan, output_dir, run)}
    if wants_routing(plan, run):
        commands["routing"] = routing_command(plan, output_dir, run)
    return commands


# --- execution ------------------------------------------------------------------------------------------
# An executor runs one command, writing its stdout / stderr to the two files, and returns the exit code.
# Tests swap in a fake one to check the bookkeeping without LeRobot.
Executor = Callable[[list[str], Path, Path, float | None], int]


def subprocess_executor(cmd: list[str], stdout: Path, stderr: Path, timeout: float | None) -> int:
    env = {**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}
    with stdout.open("w") as out, stderr.open("w") as err:
        try:
            return subprocess.run(
                cmd, stdout=out, stderr=err, env=env, timeout=timeout, check=False
            ).returncode
        except subprocess.TimeoutExpired:
            err.write(f"\n[lerobot-meat-experiment] killed after {timeout} s\n")
            return 124


class StageError(RuntimeError):
    """A command of a run (or the dataset recording) failed; the message holds its stderr tail."""


def _now() -> str:
    return datetime.now(timezone.utc).isoformat(timespec="seconds")


def _tail(path: Path, n: int = 2000) -> str:
    try:
        return path.read_text(errors="replace")[-n:]
    except OSError:
        return ""


def _write_json(path: Path, data: Any) -> None:
    # Written next to the target and renamed, so an interrupted sitting never leaves half a status file.
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(data, indent=2, default=str) + "\n")
    tmp.replace(path)


def _stage(name: str, cmd: list[str], log_dir: Path, executor: Executor, timeout: float | None) -> float:
    start = time.monotonic()
    stderr = log_dir / f"{name}.stderr.log"
    code = executor(cmd, log_dir / f"{name}.stdout.log", stderr, timeout)
    if code != 0:
        raise StageError(f"{name} exited with code {code}; stderr tail:\n{_tail(stderr)}")
    return round(time.monotonic() - start, 1)


def read_status(path: Path) -> dict | None:
    try:
        return json.loads((path / "status.json").read_text())
    except (OSError, json.JSONDecodeError):
        return None


def ensure_dataset(plan: Plan, output_dir: Path, task: str, executor: Executor) -> dict:
    """Record the task's scripted dataset unless it exists. Returns its status (never raises for a failed
    recording: the caller marks that task's runs failed and goes on with the other tasks)."""
    root = dataset_root(plan, output_dir, task)
    logs = output_dir / "data" / f"{task}.logs"
    status_path = output_dir / "data" / f"{task}.status.json"
    summary_path = root / "scripted_summary.json"
    if summary_path.is_file():  # the recorder writes it last, then renames the folder: a complete dataset
        summary = json.loads(summary_path.read_text())
        return {"status": "done", "skipped": True, **_dataset_summary(summary)}
    logs.mkdir(parents=True, exist_ok=True)
    cmd = record_command(plan, output_dir, task)
    (logs / "command.txt").write_text(shlex.join(cmd) + "\n")
    status: dict[str, Any] = {"task": task, "command": cmd, "started_at": _now()}
    try:
        status["duration_s"] = _stage("record", cmd, logs, executor, plan.timeout_s)
        summary = json.loads(summary_path.read_text())
        status.update(status="done", **_dataset_summary(summary))
    except (StageError, OSError, json.JSONDecodeError) as error:
        status.update(status="failed", error=str(error))
    status["finished_at"] = _now()
    _write_json(status_path, status)
    return status


def _dataset_summary(summary: dict) -> dict:
    keys = ("n_episodes", "n_success", "n_saved", "success_rate")
    return {key: summary.get(key) for key in keys}


def execute_run(
    plan: Plan, output_dir: Path, run: Run, executor: Executor, dataset_error: str | None
) -> dict:
    """Train, evaluate (and analyse the routing of) one run; write and return its status."""
    directory = run_dir(output_dir, run)
    directory.mkdir(parents=True, exist_ok=True)
    commands = run_commands(plan, output_dir, run)
    _write_json(
        directory / "commands.json",
        {stage: {"argv": cmd, "shell": shlex.join(cmd)} for stage, cmd in commands.items()},
    )
    previous = read_status(directory) or {}
    status: dict[str, Any] = {
        "run": run.id,
        "task": run.task,
        "model": run.model,
        "policy_type": plan.models[run.model].type,
        "seed": run.seed,
        "eval_seed": plan.eval.seed,
        "started_at": _now(),
        "attempts": previous.get("attempts", 0) + 1,
        "durations_s": {},
        "skipped_stages": [],
    }
    stage = "dataset"
    try:
        if dataset_error is not None:
            raise StageError(f"dataset recording failed: {dataset_error}")
        stage = "train"
        if (directory / CHECKPOINT / "config.json").is_file():
            status["skipped_stages"].append("train")
        else:
            # lerobot-train refuses an existing output_dir without --resume; a leftover is incomplete.
            shutil.rmtree(directory / "train", ignore_errors=True)
            status["durations_s"]["train"] = _stage(
                "train", commands["train"], directory, executor, plan.timeout_s
            )
            if not (directory / CHECKPOINT / "config.json").is_file():
                raise StageError(
                    f"lerobot-train exited 0 but wrote no checkpoint at {directory / CHECKPOINT}"
                )
        stage = "eval"
        if (directory / "eval_info.json").is_file():
            status["skipped_stages"].append("eval")
        else:
            shutil.rmtree(directory / "eval", ignore_errors=True)
            status["durations_s"]["eval"] = _stage(
                "eval", commands["eval"], directory, executor, plan.timeout_s
            )
            produced = directory / "eval" / "eval_info.json"
            max_rewards_from_eval_info(produced)  # fails loudly on a file without per-episode rewards
            shutil.copyfile(produced, directory / "eval_info.json")
        if "routing" in commands:
            stage = "routing"
            if (directory / "routing" / "table3.json").is_file():
                status["skipped_stages"].append("routing")
            else:
                shutil.rmtree(directory / "routing", ignore_errors=True)
                status["durations_s"]["routing"] = _stage(
                    "routing", commands["routing"], directory, executor, plan.timeout_s
                )
                if not (directory / "routing" / "table3.json").is_file():
                    raise StageError("lerobot-meat-routing exited 0 but wrote no routing/table3.json")
        status.update(status="done")
    except (StageError, OSError, ValueError, KeyError) as error:
        status.update(status="failed", failed_stage=stage, error=str(error))
    status["finished_at"] = _now()
    _write_json(directory / "status.json", status)
    return status


def select_runs(runs: Sequence[Run], only: Sequence[str] | None) -> list[Run]:
    """Runs whose id (`task/model/seed_N`) matches any of the glob patterns (all when none are given)."""
    if not only:
        return list(runs)
    return [run for run in runs if any(fnmatch.fnmatchcase(run.id, pattern) for pattern in only)]


def execute_plan(
    plan: Plan,
    output_dir: Path | None = None,
    only: Sequence[str] | None = None,
    dry_run: bool = False,
    retry_failed: bool = True,
    executor: Executor = subprocess_executor,
    progress: bool = True,
    log: Callable[[str], None] = print,
) -> dict[str, dict]:
    """Execute the plan's runs (skipping finished ones); returns {run id: status}."""
    output_dir = Path(output_dir or plan.output_dir)
    runs = select_runs(plan_runs(plan), only)
    if dry_run:
        for task in dict.fromkeys(run.task for run in runs):
            log(f"# dataset {task}\n{shlex.join(record_command(plan, output_dir, task))}")
        for run in runs:
            for stage, cmd in run_commands(plan, output_dir, run).items():
                log(f"# {run.id} {stage}\n{shlex.join(cmd)}")
        return {}
    output_dir.mkdir(parents=True, exist_ok=True)
    _write_json(output_dir / "plan.json", plan.source)

    from tqdm import tqdm

    statuses: dict[str, dict] = {}
    datasets: dict[str, dict] = {}
    bar = tqdm(runs, desc=f"experiment {plan.name}", unit="run", disable=not progress)
    for run in bar:
        bar.set_postfix_str(run.id)
        previous = read_status(run_dir(output_dir, run))
        if previous and previous.get("status") == "done":
            statuses[run.id] = {**previous, "skipped": True}
            continue
        if previous and previous.get("status") == "failed" and not retry_failed:
            statuses[run.id] = {**previous, "skipped": True}
            continue
        if run.task not in datasets:
            datasets[run.task] = ensure_dataset(plan, output_dir, run.task, executor)
            dataset = datasets[run.task]
            if dataset["status"] == "done":
                log(f"dataset {run.task}: {dataset.get('n_saved')} episodes saved, "
                    f"{dataset.get('n_success')}/{dataset.get('n_episodes')} scripted successes")  # fmt: skip
            else:
                log(f"dataset {run.task}: recording FAILED, its runs are marked failed")
        dataset = datasets[run.task]
        error = None if dataset["status"] == "done" else dataset.get("error", "unknown error")
        statuses[run.id] = execute_run(plan, output_dir, run, executor, error)
        if statuses[run.id]["status"] == "failed":
            log(f"{run.id}: FAILED at {statuses[run.id]['failed_stage']} (see {run_dir(output_dir, run)})")
    return statuses


# --- aggregation ----------------------------------------------------------------------------------------
def bootstrap_difference(
    runs_a: Sequence[Sequence[float]],
    runs_b: Sequence[Sequence[float]],
    stage: int = MAX_STAGE,
    n_boot: int = BOOTSTRAP_SAMPLES,
    seed: int = BOOTSTRAP_SEED,
    level: float = 0.95,
) -> dict:
    """Difference in stage-`stage` success (percentage points, A - B) with a percentile bootstrap interval.

    The estimate is the difference of the Table 1 means (mean over seeds of each seed's success rate).
    Each bootstrap replicate resamples, for each model independently, its seeds with replacement and then
    the episodes within every drawn seed with replacement. Episodes are 0/1, so drawing n of them with
    replacement from a seed with rate p is exactly Binomial(n, p) / n, which is what is drawn (fast, and
    the same distribution). With 3 seeds the seed level has little to resample: the interval is then
    mostly episode noise and understates training-seed spread, which the ± std in Table 1 shows instead.
    """
    rng = np.random.default_rng(seed)

    def replicate(runs: Sequence[Sequence[float]]) -> tuple[float, np.ndarray]:
        if not runs or any(len(r) == 0 for r in runs):
            raise ValueError("every run needs at least one episode")
        n = np.array([len(r) for r in runs])
        p = np.array([float((np.asarray(r, dtype=float) >= stage).mean()) for r in runs])
        picks = rng.integers(0, len(runs), size=(n_boot, len(runs)))
        rates = rng.binomial(n[picks], p[picks]) / n[picks]
        return float(p.mean()), rates.mean(axis=1)

    mean_a, boot_a = replicate(runs_a)
    mean_b, boot_b = replicate(runs_b)
    diffs = (boot_a - boot_b) * 100
    alpha = (1 - level) / 2
    low, high = np.quantile(diffs, [alpha, 1 - alpha])
    return {
        "stage": stage,
        "difference_pp": (mean_a - mean_b) * 100,
        "ci_low_pp": float(low),
        "ci_high_pp": float(high),
        "level": level,
        "n_boot": n_boot,
        "rng_seed": seed,
        "n_seeds": [len(runs_a), len(runs_b)],
        "n_episodes": [sum(len(r) for r in runs_a), sum(len(r) for r in runs_b)],
    }


def aggregate_results(
    max_rewards: Mapping[str, Mapping[str, Mapping[int, Sequence[float]]]],
    routing: Mapping[str, Mapping[str, Mapping[int, Mapping[str, float]]]],
    comparisons: Sequence[tuple[str, str]],
    failed: Sequence[dict] = (),
    pending: Sequence[str] = (),
    n_boot: int = BOOTSTRAP_SAMPLES,
) -> dict:
    """The experiment's tables from finished runs only.

    Args:
        max_rewards: task -> model -> seed -> per-episode max rewards (finished runs only).
        routing: task -> model -> seed -> Table 3 row (`routing/table3.json`'s first row).
        comparisons: (model, reference) pairs; a pair is reported per task when both have runs.
        failed: status dicts of failed runs, listed as they are and otherwise ignored.
        pending: ids of runs that have not been executed yet.
    """
    from lerobot_meat.routing.report import TABLE3_COLUMNS

    tables: dict[str, Any] = {}
    for task, models in max_rewards.items():
        table1 = {}
        for model, seeds in models.items():
            if seeds:
                ordered = sorted(seeds)
                table1[model] = {
                    "seeds": ordered,
                    **aggregate_runs([list(seeds[s]) for s in ordered], task).to_dict(),
                }
        table3 = {}
        for model, seeds in routing.get(task, {}).items():
            if not seeds:
                continue
            figures = {}
            for _, key, _ in TABLE3_COLUMNS:
                values = [row.get(key) for row in seeds.values()]
                values = np.array([np.nan if v is None else float(v) for v in values])
                finite = values[np.isfinite(values)]
                figures[key] = {
                    "mean": float(finite.mean()) if finite.size else None,
                    "std": float(finite.std(ddof=1)) if finite.size > 1 else (0.0 if finite.size else None),
                    "per_seed": [None if not np.isfinite(v) else float(v) for v in values],
                }
            table3[model] = {"seeds": sorted(seeds), "figures": figures}
        diffs = []
        for model, reference in comparisons:
            if table1.get(model) and table1.get(reference):
                runs_a = [list(models[model][s]) for s in sorted(models[model])]
                runs_b = [list(models[reference][s]) for s in sorted(models[reference])]
                diffs.append(
                    {
                        "model": model,
                        "reference": reference,
                        **bootstrap_difference(runs_a, runs_b, n_boot=n_boot),
                    }
                )
        tables[task] = {"table1": table1, "table3": table3, "differences": diffs}
    return {"tasks": tables, "failed": list(failed), "pending": list(pending)}


def _pm(mean: float | None, std: float | None, n: int, spec: str = "{:.1f}") -> str:
    if mean is None:
        return "n/a"
    return spec.format(mean) + (f" ± {spec.format(std)}" if n > 1 and std is not None else "")


def results_markdown(results: dict, title: str = "") -> str:
    """Markdown of `aggregate_results`' output: Table 1, Table 3 and the differences for every task."""
    from lerobot_meat.routing.report import TABLE3_COLUMNS

    lines = [f"# {title}\n" if title else ""]
    for task, data in results["tasks"].items():
        columns = list(TASKS[task].table_columns)
        lines.append(f"## {task}\n\n### Table 1: stage-wise success (%)\n")
        lines.append("| model | " + " | ".join(columns) + " | seeds | episodes/seed |")
        lines.append("|---|" + "---|" * (len(columns) + 2))
        for model, table in data["table1"].items():
            cells = [
                _pm(table["columns"][c]["mean"], table["columns"][c]["std"], table["n_runs"]) for c in columns
            ]
            episodes = "/".join(str(n) for n in sorted(set(table["n_episodes"])))
            lines.append(f"| {model} | " + " | ".join(cells) + f" | {table['n_runs']} | {episodes} |")
        lines.append(
            "\nMean ± sample std over training seeds; every model is evaluated on the same episodes.\n"
        )
        if data["table3"]:
            lines.append("### Table 3: routing (dataset replay)\n")
            lines.append("| model | " + " | ".join(name for name, _, _ in TABLE3_COLUMNS) + " | seeds |")
            lines.append("|---|" + "---|" * (len(TABLE3_COLUMNS) + 1))
            for model, table in data["table3"].items():
                cells = []
                for _, key, spec in TABLE3_COLUMNS:
                    figure = table["figures"][key]
                    if spec == "pct":
                        mean = None if figure["mean"] is None else 100 * figure["mean"]
                        std = None if figure["std"] is None else 100 * figure["std"]
                        cells.append(_pm(mean, std, len(table["seeds"])) + ("%" if mean is not None else ""))
                    else:
                        cells.append(_pm(figure["mean"], figure["std"], len(table["seeds"]), spec))
                lines.append(f"| {model} | " + " | ".join(cells) + f" | {len(table['seeds'])} |")
            lines.append("")
        if data["differences"]:
            lines.append(f"### Final-stage (reward {MAX_STAGE}) success: differences\n")
            lines.append("| model | reference | difference (pp) | 95% bootstrap CI (pp) | seeds | episodes |")
            lines.append("|---|---|---|---|---|---|")
            for d in data["differences"]:
                lines.append(
                    f"| {d['model']} | {d['reference']} | {d['difference_pp']:+.1f} | "
                    f"[{d['ci_low_pp']:+.1f}, {d['ci_high_pp']:+.1f}] | "
                    f"{d['n_seeds'][0]} vs {d['n_seeds'][1]} | "
                    f"{d['n_episodes'][0]} vs {d['n_episodes'][1]} |"
                )
            lines.append(
                f"\nPercentile bootstrap ({data['differences'][0]['n_boot']} replicates, numpy RNG seed "
                f"{data['differences'][0]['rng_seed']}) resampling seeds, then episodes within seeds.\n"
            )
    if results["failed"]:
        lines.append("## Failed runs (excluded from every table)\n")
        lines.append("| run | stage | error |\n|---|---|---|")
        for status in results["failed"]:
            error = " ".join(str(status.get("error", "")).split())[:300].replace("|", "\\|")
            lines.append(f"| {status.get('run')} | {status.get('failed_stage', '')} | {error} |")
        lines.append("")
    if results["pending"]:
        lines.append(f"## Not run yet ({len(results['pending'])})\n")
        lines.append(", ".join(results["pending"]) + "\n")
    return "\n".join(lines)


def collect(plan: Plan, output_dir: Path) -> dict:
    """Read every run's files into `aggregate_results`' inputs; only runs whose status is done count."""
    max_rewards: dict = {task: {model: {} for model in plan.models} for task in plan.tasks}
    routing: dict = {task: {} for task in plan.tasks}
    failed, pending = [], []
    for run in plan_runs(plan):
        directory = run_dir(output_dir, run)
        status = read_status(directory)
        if status is None:
            pending.append(run.id)
            continue
        if status.get("status") != "done":
            failed.append(status)
            continue
        try:
            max_rewards[run.task][run.model][run.seed] = max_rewards_from_eval_info(
                directory / "eval_info.json"
            )
            if wants_routing(plan, run):
                rows = json.loads((directory / "routing" / "table3.json").read_text())
                routing[run.task].setdefault(run.model, {})[run.seed] = rows[0]
        except (OSError, ValueError, KeyError, IndexError) as error:
            # A "done" run with unreadable files is reported, not silently dropped or allowed to crash.
            max_rewards[run.task][run.model].pop(run.seed, None)
            failed.append({**status, "failed_stage": "aggregate", "error": f"unreadable results: {error}"})
    return {"max_rewards": max_rewards, "routing": routing, "failed": failed, "pending": pending}


def aggregate_plan(plan: Plan, output_dir: Path | None = None, n_boot: int = BOOTSTRAP_SAMPLES) -> dict:
    """Aggregate what exists; writes `<output_dir>/results.{md,json}` and returns the results."""
    output_dir = Path(output_dir or plan.output_dir)
    data = collect(plan, output_dir)
    results = aggregate_results(
        data["max_rewards"], data["routing"], plan.comparisons, data["failed"], data["pending"], n_boot
    )
    results["plan"] = plan.name
    results["datasets"] = {}
    for task in plan.tasks:
        status_path = output_dir / "data" / f"{task}.status.json"
        if status_path.is_file():
            results["datasets"][task] = json.loads(status_path.read_text())
    output_dir.mkdir(parents=True, exist_ok=True)
    _write_json(output_dir / "results.json", results)
    text = results_markdown(results, f"Experiment {plan.name}")
    for task, status in results["datasets"].items():
        text += (
            f"\nDataset {task}: {status.get('status')}, {status.get('n_saved')} episodes saved, "
            f"{status.get('n_success')}/{status.get('n_episodes')} scripted successes.\n"
        )
    (output_dir / "results.md").write_text(text)
    return results


# --- CLI ------------------------------------------------------------------------------------------------
def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="lerobot-meat-experiment", description=__doc__.split("\n")[0])
    commands = parser.add_subparsers(dest="command", required=True)
    run_parser = commands.add_parser(
        "run", help="execute the plan's runs (finished ones are skipped), then aggregate"
    )
    run_parser.add_argument("plan", type=Path)
    run_parser.add_argument("--output-dir", type=Path, default=None, help="default: the plan's output_dir")
    run_parser.add_argument(
        "--only",
        nargs="+",
        default=None,
        metavar="GLOB",
        help="run ids to execute, e.g. 'transfer_cube/meat*/*'",
    )
    run_parser.add_argument("--dry-run", action="store_true", help="print the commands, execute nothing")
    run_parser.add_argument("--skip-failed", action="store_true", help="do not retry runs that failed before")
    run_parser.add_argument("--no-progress", action="store_true")
    agg_parser = commands.add_parser("aggregate", help="tables from the runs that exist")
    agg_parser.add_argument("plan", type=Path)
    agg_parser.add_argument("--output-dir", type=Path, default=None)
    val_parser = commands.add_parser("validate", help="check a plan and print its runs")
    val_parser.add_argument("plan", type=Path)
    args = parser.parse_args(argv)

    try:
        plan = load_plan(args.plan)
    except (PlanError, OSError) as error:
        print(f"lerobot-meat-experiment: invalid plan {args.plan}: {error}", file=sys.stderr)
        return 2
    if args.command == "validate":
        runs = plan_runs(plan)
        print(f"plan {plan.name}: {len(runs)} runs ({len(plan.tasks)} tasks x {len(plan.models)} models x "
              f"{len(plan.seeds)} seeds)")  # fmt: skip
        for model in plan.models.values():
            print(
                f"  {model.name}: --policy.type={model.type} "
                + " ".join(f"{k}={flag_value(v)}" for k, v in model.flags.items())
            )
        return 0
    if args.command == "run":
        statuses = execute_plan(
            plan,
            args.output_dir,
            only=args.only,
            dry_run=args.dry_run,
            retry_failed=not args.skip_failed,
            progress=not args.no_progress,
        )
        if args.dry_run:
            return 0
        done = sum(s.get("status") == "done" for s in statuses.values())
        skipped = sum(bool(s.get("skipped")) for s in statuses.values())
        print(f"{len(statuses)} runs: {done} done ({skipped} skipped as finished or failed before), "
              f"{len(statuses) - done} failed")  # fmt: skip
    aggregate_plan(plan, args.output_dir)
    output_dir = Path(args.output_dir or plan.output_dir)
    print((output_dir / "results.md").read_text())
    print(f"written: {output_dir / 'results.md'}, {output_dir / 'results.json'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
