"""`lerobot-meat-scripted`: scripted ALOHA, Franka Kitchen or MetaWorld demonstrations as a LeRobotDataset.

    lerobot-meat-scripted --task=transfer_cube --dataset.root=data/transfer_cube --dataset.num_episodes=50 \\
        --cameras='[top]' --image_height=240 --image_width=320 --shadows=false
    lerobot-meat-scripted --tasks='[metaworld_reach,metaworld_push]' --task_code=true \\
        --dataset.root=data/mt2 --dataset.num_episodes=50
"""

from __future__ import annotations

import logging
import sys
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

from lerobot_meat.command_line import Command, CommandError, DatasetRecordConfig
from lerobot_meat.datasets.scripted.aloha import SCRIPTS
from lerobot_meat.datasets.scripted.aloha_recorder import RecordingConfig, record_scripted_dataset
from lerobot_meat.observation import ObservationSpec
from lerobot_meat.tasks import KITCHEN_TASK_SETS, METAWORLD_TASKS, kitchen_task_set, metaworld_task_name

if TYPE_CHECKING:
    from lerobot_meat.datasets.scripted.kitchen_recorder import KitchenRecordingConfig
    from lerobot_meat.datasets.scripted.metaworld_recorder import MetaworldRecordingConfig

KITCHEN = "franka_kitchen"  # its script and recorder load the kitchen simulation only when asked for
METAWORLD = tuple(metaworld_task_name(name) for name in METAWORLD_TASKS)  # MetaWorld's experts, likewise
TASK_CHOICES = (*sorted(SCRIPTS), KITCHEN, *METAWORLD)


@dataclass
class ScriptedDatasetConfig(DatasetRecordConfig):
    """The LeRobotDataset to write, spelled as lerobot-record spells it."""

    # scripted episodes to run (with --only_success=true, fewer may be kept); MetaWorld: successful episodes
    # per task
    num_episodes: int = 50


@dataclass
class ScriptedConfig:
    task: str | None = None  # an ALOHA task with a script (transfer_cube, ...), franka_kitchen or metaworld_*
    tasks: list[str] | None = None  # MetaWorld: several tasks in one dataset, instead of --task
    task_code: bool = False  # MetaWorld: append the task's one-hot code to the environment state
    dataset: ScriptedDatasetConfig = field(default_factory=ScriptedDatasetConfig)
    # ALOHA: from top, angle, front_close (default [top]); Kitchen: from overview, left_cap, right_cap
    # (default []); '[]' for none
    cameras: list[str] | None = None
    image_height: int = ObservationSpec.image_height  # rendered image height in pixels
    image_width: int = ObservationSpec.image_width  # rendered image width in pixels
    # also record object poses; default: ALOHA no, MetaWorld yes (false with a camera: what LeRobot's own
    # metaworld env observes), Kitchen always
    environment_state: bool | None = None
    episode_length: int | None = None  # control steps per episode (default: the task's demonstration length)
    seed: int = 0  # episode i uses seed + i
    only_success: bool = False  # keep only episodes that reach the last reward stage
    overwrite: bool = False  # replace an existing dataset at --dataset.root
    shadows: bool = True  # render shadows; false is much faster on CPU (Kitchen: always false)
    # Kitchen: complete (default; microwave, kettle, light switch, slide cabinet), partial (microwave,
    # kettle, bottom burner, light switch) or the subtasks in order, e.g. '[slide cabinet,light switch]'
    subtasks: list[str] | str | None = None

    def __post_init__(self) -> None:
        if (self.task is None) == (self.tasks is None):
            raise ValueError(
                "give --task (one task) or --tasks (several MetaWorld tasks), not both or neither"
            )
        if self.tasks is not None:
            unknown = [task for task in self.tasks if task not in METAWORLD]
            if unknown or not self.tasks:
                raise ValueError(f"--tasks must be MetaWorld tasks from {list(METAWORLD)}, got {self.tasks}")
        elif self.task not in TASK_CHOICES:
            raise ValueError(f"--task must be one of {list(TASK_CHOICES)}, got {self.task!r}")
        if self.task_code and not self.metaworld:
            raise ValueError(f"--task_code goes with MetaWorld tasks only, got --task={self.task}")
        if self.subtasks is not None and self.task != KITCHEN:
            raise ValueError(f"--subtasks goes with --task={KITCHEN} only, got --task={self.task}")
        if isinstance(self.subtasks, str) and self.subtasks.strip().lower() not in KITCHEN_TASK_SETS:
            raise ValueError(
                f"--subtasks must be one of {list(KITCHEN_TASK_SETS)} or a list of subtasks such as "
                f"'[microwave,kettle]', got {self.subtasks!r}"
            )

    @property
    def metaworld(self) -> bool:
        return self.tasks is not None or self.task in METAWORLD

    def observation(self) -> ObservationSpec:
        state_only_by_default = self.task == KITCHEN or self.metaworld
        cameras = self.cameras if self.cameras is not None else ([] if state_only_by_default else ["top"])
        environment_state = self.environment_state
        if environment_state is None:
            environment_state = state_only_by_default
        return ObservationSpec(
            cameras=cameras,
            image_height=self.image_height,
            image_width=self.image_width,
            environment_state=environment_state or self.task == KITCHEN,
            # Kitchen frames are rendered without shadows: with the model's defaults a frame costs seconds.
            shadows=self.shadows and not state_only_by_default,
        )


def recording_config(
    config: ScriptedConfig,
) -> RecordingConfig | KitchenRecordingConfig | MetaworldRecordingConfig:
    """The recorder's config (`RecordingConfig` for ALOHA, `KitchenRecordingConfig`,
    `MetaworldRecordingConfig`); `CommandError` for options the task refuses or a --dataset.root that would
    lose data."""
    dataset = config.dataset
    common = dict(
        root=dataset.root, num_episodes=dataset.num_episodes, observation=config.observation(),
        episode_length=config.episode_length, seed=config.seed, only_success=config.only_success,
        overwrite=config.overwrite, repo_id=dataset.resolved_repo_id(),
    )  # fmt: skip
    try:
        if config.metaworld:
            from lerobot_meat.datasets.scripted.metaworld_recorder import (  # noqa: PLC0415
                MetaworldRecordingConfig,
            )

            common.pop("only_success")  # MetaWorld keeps only successful episodes, always
            tasks = tuple(config.tasks or [config.task])
            return MetaworldRecordingConfig(tasks=tasks, task_code=config.task_code, **common)
        if config.task == KITCHEN:
            from lerobot_meat.datasets.scripted.kitchen_recorder import KitchenRecordingConfig  # noqa: PLC0415

            subtasks = config.subtasks
            tasks = kitchen_task_set(subtasks) if subtasks is None or isinstance(subtasks, str) else subtasks
            return KitchenRecordingConfig(**common, tasks=tuple(tasks))
        return RecordingConfig(task=config.task, **common)
    except (ValueError, FileExistsError) as error:
        raise CommandError(str(error)) from error


def record(config: ScriptedConfig) -> None:
    """Record the dataset `config` describes and print its summary line."""
    logging.basicConfig(level=logging.WARNING)
    cfg = recording_config(config)
    if config.metaworld:
        from lerobot_meat.datasets.scripted.metaworld_recorder import record_metaworld_dataset  # noqa: PLC0415

        summary = record_metaworld_dataset(cfg)
        rates = ", ".join(
            f"{task} {t['n_saved']}/{t['n_attempts']}" for task, t in summary["per_task"].items()
        )
        print(f"metaworld: successful expert episodes kept of those run: {rates}; saved to {cfg.root}")
        return
    if not isinstance(cfg, RecordingConfig):
        from lerobot_meat.datasets.scripted.kitchen_recorder import record_kitchen_dataset  # noqa: PLC0415

        summary = record_kitchen_dataset(cfg)
        rates = ", ".join(f"{task} {rate:.0%}" for task, rate in summary["subtask_rates"].items())
        print(
            f"{KITCHEN}: {summary['n_success']}/{summary['n_episodes']} scripted episodes completed every "
            f"subtask ({summary['success_rate']:.0%}; {rates}); {summary['n_saved']} saved to {cfg.root}"
        )
        return
    summary = record_scripted_dataset(cfg)
    print(
        f"{summary['task']}: {summary['n_success']}/{summary['n_episodes']} scripted episodes reached the "
        f"last reward stage ({summary['success_rate']:.0%}); {summary['n_saved']} saved to {cfg.root}"
    )


COMMAND = Command(
    prog="lerobot-meat-scripted",
    config_class=ScriptedConfig,
    run=record,
    description="Record scripted ALOHA, Franka Kitchen or MetaWorld demonstrations as a LeRobotDataset.",
    exit_status="exit status: 0 when the dataset is written, 2 for a bad flag or --dataset.root (one line), "
    "130 on Ctrl-C (nothing is left at --dataset.root, and an existing dataset there is kept)",
    # The recorder has already removed its partial output on the way out; a traceback would add nothing.
    interrupted="interrupted; nothing was written to --dataset.root (an existing dataset there is kept)",
)


def main(argv: list[str] | None = None) -> int:
    return COMMAND.main(argv)


if __name__ == "__main__":
    sys.exit(main())
