"""The command lines of a plan's stages: the real CLIs, run as subprocesses.

    lerobot-meat-scripted   once per task: the scripted dataset (lerobot-meat-convert: a `dataset.source`)
    lerobot-meat-upcycle    a MEAT model that starts from an ACT model's run (`start_from`)
    lerobot-train           --seed=<run seed>
    lerobot-eval            --seed=<plan eval seed>: the same evaluation episodes for every model
    lerobot-meat-routing    MEAT runs only, replaying a few dataset episodes

Each builder is a pure function of the plan, the output store and the run, so a dry run prints exactly
what a real one executes.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any

from lerobot_meat.compat import tracking_off_flags
from lerobot_meat.experiments.plan import Plan, Run
from lerobot_meat.experiments.sections import OBSERVED_ENV_TYPES
from lerobot_meat.experiments.store import RunStore
from lerobot_meat.tasks import KITCHEN_TASK_SETS, TASKS, kitchen_task_set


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


def record_command(plan: Plan, store: RunStore, task: str, heldout: bool = False) -> list[str]:
    """The scripted recorder for the task's training dataset, or with `heldout` for the chunk-error stage's
    held-out episodes (the same observation and recording options, other seeds)."""
    dataset, obs = plan.dataset, plan.observation
    root, repo_id = store.dataset_root(task), f"local/{task}"
    num_episodes, seed = dataset.num_episodes, dataset.seed
    if heldout:
        root, repo_id = store.heldout_root(task), f"local/{task}_heldout"
        num_episodes, seed = plan.chunk_error.episodes, plan.chunk_error.seed
    members = plan.members(task)
    cmd = [
        str(bin_dir() / "lerobot-meat-scripted"),
        f"--task={task}" if members == [task] else f"--tasks={flag_value(members)}",
        f"--dataset.root={root}",
        f"--dataset.repo_id={repo_id}",
        f"--dataset.num_episodes={num_episodes}",
        f"--cameras={flag_value(obs.cameras)}",
        f"--image_height={obs.image_height}",
        f"--image_width={obs.image_width}",
        f"--seed={seed}",
        "--overwrite=true",  # only reached when no complete dataset exists; replaces a broken leftover
    ]
    # Always given: the recorder's default is the task's (MetaWorld records it unless told otherwise).
    cmd.append(f"--environment_state={flag_value(obs.environment_state)}")
    if dataset.episode_length is not None:
        cmd.append(f"--episode_length={dataset.episode_length}")
    if dataset.only_success:
        cmd.append("--only_success=true")
    if not dataset.shadows:
        cmd.append("--shadows=false")
    if dataset.subtasks is not None:
        cmd.append(f"--subtasks={subtasks_value(dataset.subtasks)}")
    if dataset.task_code:
        cmd.append("--task_code=true")
    return cmd


def subtasks_value(subtasks: str) -> str:
    """A plan's `dataset.subtasks` as the recorder's `--subtasks` takes it: a named set as its name, a
    comma-separated list as a list."""
    if subtasks.strip().lower() in KITCHEN_TASK_SETS:
        return subtasks.strip()
    return flag_value(list(kitchen_task_set(subtasks)))


def convert_command(plan: Plan, store: RunStore, task: str) -> list[str]:
    """`lerobot-meat-convert --format=robomimic` of the task's `dataset.source` file, as the plan observes
    it."""
    dataset, obs = plan.dataset, plan.observation
    cmd = [
        sys.executable,
        "-m",
        "lerobot_meat.datasets.convert",
        "--format=robomimic",
        f"--source={dataset.source[task]}",
        f"--dataset.root={store.dataset_root(task)}",
        f"--dataset.repo_id=local/{task}",
        f"--dataset.num_episodes={dataset.num_episodes}",
        f"--cameras={flag_value(obs.cameras)}",
        f"--image_height={obs.image_height}",
        f"--image_width={obs.image_width}",
        "--overwrite=true",  # only reached when no complete dataset exists
        "--progress=false",
    ]
    if dataset.filter_key is not None:
        cmd.append(f"--filter_key={dataset.filter_key}")
    if dataset.num_workers:
        cmd.append(f"--num_workers={dataset.num_workers}")
    if not obs.environment_state:
        cmd.append("--environment_state=false")
    return cmd


def dataset_command(plan: Plan, store: RunStore, task: str) -> list[str]:
    """The command that makes the task's dataset: a conversion of its source, or the scripted recorder."""
    if task in plan.dataset.source:
        return convert_command(plan, store, task)
    return record_command(plan, store, task)


def source_run(plan: Plan, run: Run) -> Run | None:
    """The run whose final checkpoint `run` starts from (its model's `start_from`), or None."""
    source = plan.models[run.model].start_from
    return None if source is None else Run(run.task, source, run.seed)


def start_checkpoint(plan: Plan, store: RunStore, source: Run) -> Path:
    """The source run's checkpoint at its last step: `last` may point to an intermediate one while that run
    still trains, or after its training died."""
    return store.checkpoint_at(source, plan.train.steps, plan.train.steps)


def upcycle_command(plan: Plan, store: RunStore, run: Run) -> list[str]:
    """`lerobot-meat-upcycle` of the source run's ACT checkpoint into the run's `upcycled` MEAT checkpoint."""
    return [
        str(bin_dir() / "lerobot-meat-upcycle"),
        f"--act.path={start_checkpoint(plan, store, source_run(plan, run))}",
        f"--output_dir={store.run_dir(run) / 'upcycled'}",
        *(f"--policy.{key}={flag_value(value)}" for key, value in plan.models[run.model].flags.items()),
        f"--seed={run.seed}",
    ]


def train_command(plan: Plan, store: RunStore, run: Run) -> list[str]:
    """lerobot-train from scratch, or (`start_from`) from the upcycled or the source run's checkpoint, whose
    config then sets the architecture."""
    train, spec, source = plan.train, plan.models[run.model], source_run(plan, run)
    if source is None:
        policy = [
            f"--policy.type={spec.type}",
            *(f"--policy.{key}={flag_value(v)}" for key, v in plan.model_flags(run.model, run.task).items()),
        ]
    elif spec.upcycles(plan.models):
        policy = [f"--policy.path={store.run_dir(run) / 'upcycled'}"]
    else:
        policy = [f"--policy.path={start_checkpoint(plan, store, source)}"]
    return [
        str(bin_dir() / "lerobot-train"),
        *policy,
        f"--policy.device={train.device}",
        "--policy.push_to_hub=false",
        f"--dataset.repo_id=local/{run.task}",
        f"--dataset.root={store.dataset_root(run.task)}",
        f"--output_dir={store.run_dir(run) / 'train'}",
        f"--seed={run.seed}",
        f"--steps={train.steps}",
        # The checkpoints evaluation uses: the last, and every eval.every steps where the plan says so.
        f"--save_freq={plan.eval.every or train.steps}",
        f"--batch_size={train.batch_size}",
        f"--num_workers={train.num_workers}",
        f"--log_freq={train.log_freq}",
        *tracking_off_flags(),
        *train.flags,
    ]


def eval_dir_name(plan: Plan, run: Run, step: int | None = None, member: str | None = None) -> str:
    """The folder of one evaluation in the run's directory: `eval`, `eval_<step>` for an intermediate
    checkpoint, `eval.<task>` for one task of a task group."""
    if member is not None and plan.members(run.task) != [member]:
        return f"eval.{member}"
    return "eval" if step is None else f"eval_{step}"


def eval_command(
    plan: Plan, store: RunStore, run: Run, step: int | None = None, member: str | None = None
) -> list[str]:
    """lerobot-eval of the run's final checkpoint, or of the one saved at `step` (into `eval_<step>`), on
    the run's task or on `member`, one task of its group (into `eval.<member>`)."""
    evaluation, obs = plan.eval, plan.observation
    member = member or plan.members(run.task)[0]
    checkpoint = store.checkpoint(run) if step is None else store.checkpoint_at(run, step, plan.train.steps)
    cmd = [
        str(bin_dir() / "lerobot-eval"),
        f"--policy.path={checkpoint}",
        f"--policy.device={evaluation.device}",
        f"--env.type={evaluation.env_type}",
        f"--env.task={TASKS[member].gym_id}",
    ]
    if evaluation.env_type in OBSERVED_ENV_TYPES:
        # The env renders exactly what the dataset recorded (shadows included), so the policy gets the
        # features it trained on.
        cmd += [
            f"--env.cameras={flag_value(obs.cameras)}",
            f"--env.environment_state={flag_value(obs.environment_state)}",
            f"--env.observation_height={obs.image_height}",
            f"--env.observation_width={obs.image_width}",
        ]
    if evaluation.env_type == "aloha_fast":
        cmd.append(f"--env.shadows={flag_value(obs.shadows)}")
    if evaluation.env_type == "mw_state":  # the environment state the dataset recorded, code and all
        cmd.append(f"--env.task_code={flag_value(plan.dataset.task_code)}")
    if evaluation.env_type == "franka_kitchen":  # the subtasks the demonstrations did, in their order
        cmd.append(f"--env.tasks_to_complete={flag_value(list(kitchen_task_set(plan.dataset.subtasks)))}")
    episode_length = evaluation.episode_length_for(member)
    if episode_length is not None:
        cmd.append(f"--env.episode_length={episode_length}")
    cmd += [f"--env.{key}={flag_value(value)}" for key, value in evaluation.env_flags.items()]
    return cmd + [
        f"--eval.n_episodes={evaluation.n_episodes}",
        f"--eval.batch_size={evaluation.batch_size}",
        f"--seed={evaluation.seed}",  # the same for every model and seed: identical evaluation episodes
        f"--output_dir={store.run_dir(run) / eval_dir_name(plan, run, step, member)}",
        *evaluation.flags,
    ]


def routing_command(plan: Plan, store: RunStore, run: Run) -> list[str]:
    routing = plan.routing
    members = plan.members(run.task)
    episodes: int | list[int] = routing.episodes
    if members != [run.task]:  # the first episodes of each of its tasks (recorded one task after another)
        per_task = max(1, routing.episodes // len(members))
        n = plan.dataset.num_episodes
        episodes = [i * n + j for i in range(len(members)) for j in range(min(per_task, n))]
    cmd = [
        str(bin_dir() / "lerobot-meat-routing"),
        f"--policy.path={store.checkpoint(run)}",
        "--source=dataset",
        f"--dataset.repo_id=local/{run.task}",
        f"--dataset.root={store.dataset_root(run.task)}",
        f"--episodes={flag_value(episodes)}",
        f"--policy.device={plan.eval.device}",
        f"--output_dir={store.run_dir(run) / 'routing'}",
        "--progress=false",
    ]
    if routing.max_steps is not None:
        cmd.append(f"--max_steps={routing.max_steps}")
    if members != [run.task]:  # a group's frames labelled by their task: usage by task, expert-task NMI
        cmd += ["--dataset.phase_column=task_index", f"--dataset.phase_names={flag_value(members)}"]
    return cmd


def chunk_error_command(plan: Plan, store: RunStore, run: Run) -> list[str]:
    return [
        str(bin_dir() / "lerobot-meat-chunk-error"),
        "measure",
        f"--policy.path={store.checkpoint(run)}",
        f"--dataset.root={store.heldout_root(run.task)}",
        f"--dataset.repo_id=local/{run.task}_heldout",
        f"--batch_size={plan.chunk_error.batch_size}",
        f"--policy.device={plan.eval.device}",
        f"--output_dir={store.run_dir(run)}",  # it writes <run dir>/chunk_error.json
    ]


def run_commands(plan: Plan, store: RunStore, run: Run) -> dict[str, list[str]]:
    """The run's commands by stage name, in execution order (upcycle for a MEAT model started from an ACT
    one, routing for MEAT runs only)."""
    commands = {}
    if plan.models[run.model].upcycles(plan.models):
        commands["upcycle"] = upcycle_command(plan, store, run)
    commands["train"] = train_command(plan, store, run)
    for step in plan.eval_steps()[:-1]:  # the intermediate checkpoints, where the plan evaluates them
        commands[f"eval_{step}"] = eval_command(plan, store, run, step)
    members = plan.members(run.task)
    if members == [run.task]:
        commands["eval"] = eval_command(plan, store, run)
    else:  # one evaluation per task of the group
        for member in members:
            commands[eval_dir_name(plan, run, member=member)] = eval_command(plan, store, run, member=member)
    if plan.chunk_error.enabled:
        commands["chunk_error"] = chunk_error_command(plan, store, run)
    if plan.records_routing(run):
        commands["routing"] = routing_command(plan, store, run)
    return commands
