"""`minari`: D4RL's Franka Kitchen datasets in Minari's format (`D4RL/kitchen/complete-v2`, `partial-v2`,
`mixed-v2`), state-only or with images re-rendered from the recorded states.

`--source` is a dataset id looked up under the local Minari root (`--minari_root`, else
`MINARI_DATASETS_PATH`, else Minari's `~/.minari/datasets`) or the path of a dataset folder (the one holding
`data/`). Minari's default format is one HDF5 file, `data/main_data.hdf5`:

    episode_N/observations/observation         (T+1, 59) the kitchen's observation (robot qpos 9, qvel 9,
                                                object qpos 21, qvel 20)
    episode_N/observations/achieved_goal/<task> (T+1, k) the task's object joints (exact, no noise)
    episode_N/observations/desired_goal/<task>  (T+1, k) their goal
    episode_N/actions                           (T, 9) joint velocities in [-1, 1]

Frame t is the observation before action t, with the `franka_kitchen` env's keys: `observation.state` (9,) =
the robot's joint positions, `observation.environment_state` (21,) = the objects' joint positions, `action`
(9,); `phase_index` = the subtask being worked on and `reward_stage` = subtasks completed so far, derived from
the step each subtask completes (the kitchen's own check: achieved goal within `BONUS_THRESH` of the desired
one) exactly as the scripted Kitchen recorder labels its frames; the phase names are the dataset env's
`tasks_to_complete`. A camera is rendered by setting the kitchen's joints to the recorded observation (which
carries the kitchen's small observation noise) with the `franka_kitchen` env's fast renderer; each read-ahead
worker thread renders in its own kitchen.
"""

import os
import threading
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from lerobot_meat.datasets.convert.hdf5 import open_hdf5
from lerobot_meat.datasets.convert.source_format import (
    ConversionError,
    ConvertOptions,
    EpisodeInfo,
    SourceFormat,
)
from lerobot_meat.extras import missing_extra
from lerobot_meat.observation import ENV_STATE_KEY, STATE_KEY, ObservationSpec
from lerobot_meat.tasks import (
    KITCHEN_CAMERAS,
    KITCHEN_COMPLETE_TASKS,
    KITCHEN_SUBTASKS,
    get_task,
    kitchen_instruction,
    kitchen_subtasks,
)

KITCHEN_ENV_ID = "FrankaKitchen-v1"
D4RL_KITCHEN = ("D4RL/kitchen/complete-v2", "D4RL/kitchen/partial-v2", "D4RL/kitchen/mixed-v2")
DATA_FILE = "main_data.hdf5"
OBSERVATION_SIZE = 59
TASK = "franka_kitchen"


def _minari():
    try:
        import minari  # noqa: PLC0415 - Minari (and gymnasium) only when a Minari dataset is converted
    except ImportError as error:
        raise missing_extra("kitchen", error) from error
    return minari


def _kitchen():
    """The kitchen's env module and gymnasium-robotics' task checks, imported when first needed."""
    try:
        from gymnasium_robotics.envs.franka_kitchen import kitchen_env  # noqa: PLC0415

        from lerobot_meat.datasets.scripted import kitchen  # noqa: PLC0415 - the phase labels
        from lerobot_meat.envs import franka_kitchen  # noqa: PLC0415
    except ImportError as error:
        raise missing_extra("kitchen", error) from error
    return franka_kitchen, kitchen_env, kitchen


def minari_root(options: ConvertOptions | None = None) -> Path:
    """The local Minari root: `options.minari_root`, else `MINARI_DATASETS_PATH`, else Minari's default."""
    if options is not None and options.minari_root is not None:
        return Path(options.minari_root)
    return Path(os.environ.get("MINARI_DATASETS_PATH", Path.home() / ".minari" / "datasets"))


def resolve(source: Path, options: ConvertOptions | None = None) -> Path:
    """The `data/` folder of the dataset `source` (a dataset folder, or an id under the Minari root)."""
    source = Path(source)
    for folder in (source, minari_root(options) / source):
        if (folder / "data" / "metadata.json").is_file():
            return folder / "data"
        if folder.name == "data" and (folder / "metadata.json").is_file():
            return folder
    if source.is_dir():
        raise ConversionError(
            f"{source}: not a Minari dataset folder (no data/metadata.json in it or under {source / 'data'})"
        )
    raise ConversionError(
        f"{source}: no Minari dataset of this id under the Minari root {minari_root(options)} (no "
        f"{minari_root(options) / source / 'data'}). Download it with: MINARI_DATASETS_PATH="
        f"{minari_root(options)} minari download {source}  (D4RL's kitchen: {', '.join(D4RL_KITCHEN)})"
    )


@dataclass(frozen=True)
class MinariEpisode(EpisodeInfo):
    """One episode of a Minari Kitchen dataset.

    Attributes:
        data: The dataset's `data/` folder; index: the episode's index in the dataset.
        tasks: The dataset env's `tasks_to_complete` (the phase names), in order.
        completion_steps: subtask -> the step whose action completed it (subtasks never completed are absent).
        environment_state: Write `observation.environment_state`.
    """

    data: Path
    index: int
    tasks: tuple[str, ...]
    completion_steps: dict[str, int]
    environment_state: bool


def _key(path: Path, index: int, key: str) -> str:
    return f"{path}: 'episode_{index}/{key}'"


def _tasks(data: Path, env_spec) -> tuple[str, ...]:
    """The dataset's subtasks, or a `ConversionError` for a dataset of another env."""
    env_id = None if env_spec is None else env_spec.id
    if env_id is None or env_id.split("/")[-1] != KITCHEN_ENV_ID:
        raise ConversionError(
            f"{data / 'metadata.json'}: a dataset of env {env_id!r}; the minari format converts "
            f"{KITCHEN_ENV_ID} datasets ({', '.join(D4RL_KITCHEN)})"
        )
    try:
        return kitchen_subtasks(
            env_spec.kwargs.get("tasks_to_complete", KITCHEN_SUBTASKS),
            f"{data / 'metadata.json'}: env_spec tasks_to_complete of {KITCHEN_ENV_ID}",
        )
    except ValueError as error:
        raise ConversionError(str(error)) from error


def _completion_steps(episode, path: Path, tasks: tuple[str, ...]) -> dict[str, int]:
    """subtask -> the step whose action first brought its achieved goal within the kitchen's threshold."""
    franka_kitchen, kitchen_env, _ = _kitchen()
    observations = episode.observations
    achieved = observations.get("achieved_goal", {}) if isinstance(observations, dict) else {}
    desired = observations.get("desired_goal", {}) if isinstance(observations, dict) else {}
    steps: dict[str, int] = {}
    for task in tasks:
        if task in achieved:
            values = np.asarray(achieved[task])
        else:  # the object joints in the observation (as the kitchen indexes its full qpos)
            values = observations["observation"][:, franka_kitchen.OBJECT_QPOS][
                :, kitchen_env.OBS_ELEMENT_INDICES[task] - 9
            ]
        goal = np.asarray(desired[task]) if task in desired else kitchen_env.OBS_ELEMENT_GOALS[task][None]
        if values.shape[0] != episode.actions.shape[0] + 1 or values.shape[1:] != goal.shape[1:]:
            raise ConversionError(
                f"{_key(path, episode.id, f'observations/achieved_goal/{task}')} is {values.shape}; expected "
                f"({episode.actions.shape[0] + 1}, {goal.shape[-1]}) against desired_goal {goal.shape}"
            )
        complete = np.linalg.norm(values - goal, axis=-1) < kitchen_env.BONUS_THRESH
        # Observation s + 1 follows action s: the first completed observation after the reset names the step.
        hits = np.flatnonzero(complete[1:])
        if hits.size:
            steps[task] = int(hits[0])
    return steps


class MinariKitchen(SourceFormat):
    name = "minari"
    description = "Minari's D4RL/kitchen/* datasets (an id under --minari_root, or a dataset folder)"
    default_fps = get_task(TASK).fps
    robot_type = "franka"

    def __init__(self):
        self._local = threading.local()  # each read-ahead thread's kitchen and renderer
        self._tasks: dict[str, tuple[str, ...]] = {}  # source -> its subtasks, once its episodes are read

    def find_episodes(self, source: Path) -> list[Path]:
        """The source as given: it is resolved (with the options' Minari root) in `episodes`."""
        return [Path(source)]

    def default_task(self, source: Path) -> str:
        return kitchen_instruction(self._tasks.get(str(source), KITCHEN_COMPLETE_TASKS))

    def episodes(self, path: Path, options: ConvertOptions) -> list[MinariEpisode]:
        if options.filter_key is not None:
            raise ConversionError(f"{path}: the {self.name} format has no filter keys")
        data = resolve(path, options)
        minari = _minari()
        file = data / DATA_FILE
        try:
            dataset = minari.MinariDataset(data)
        except (KeyError, ValueError, OSError) as error:
            raise ConversionError(f"{data}: not a Minari dataset that loads here ({error})") from error
        tasks = _tasks(data, dataset.spec.env_spec)
        self._tasks[str(path)] = tasks
        cameras = tuple(options.cameras or ())
        unknown = [camera for camera in cameras if camera not in KITCHEN_CAMERAS]
        if unknown:
            raise ConversionError(
                f"{data}: cameras {unknown} are not cameras of the kitchen ({list(KITCHEN_CAMERAS)})"
            )
        size = options.image_size or (ObservationSpec.image_height, ObservationSpec.image_width)
        indices = list(dataset.episode_indices)[: options.max_episodes]
        infos = []
        for index in indices:
            episode = self._read(dataset, file, int(index))
            infos.append(
                MinariEpisode(
                    path=file,
                    length=int(episode.actions.shape[0]),
                    cameras={camera: (*size, 3) for camera in cameras},
                    shapes={"observation": (OBSERVATION_SIZE,), "action": (get_task(TASK).action_size,)},
                    data=data,
                    index=int(index),
                    tasks=tasks,
                    completion_steps=_completion_steps(episode, file, tasks),
                    environment_state=options.environment_state,
                )
            )
        return infos

    def _read(self, dataset, file: Path, index: int):
        """Episode `index` of `dataset`, checked: 59-d observations, one more than the 9-d finite actions."""
        if file.is_file():  # Minari's HDF5 format: name a missing member before Minari's reader trips on it
            with open_hdf5(file) as hdf5:
                for key in (f"episode_{index}/observations/observation", f"episode_{index}/actions"):
                    if key not in hdf5:
                        raise ConversionError(f"{file}: no '{key}' (a {KITCHEN_ENV_ID} episode has it)")
        try:
            episode = next(iter(dataset.iterate_episodes([index])))
        except KeyError as error:  # h5py names the missing member, not the file
            raise ConversionError(f"{_key(file, index, '')}: a key is missing ({error})") from error
        observations = episode.observations
        if not isinstance(observations, dict) or "observation" not in observations:
            found = sorted(observations) if isinstance(observations, dict) else type(observations).__name__
            raise ConversionError(
                f"{_key(file, index, 'observations/observation')} is missing (observations: {found})"
            )
        vector, actions = np.asarray(observations["observation"]), np.asarray(episode.actions)
        action_size = get_task(TASK).action_size
        if vector.ndim != 2 or vector.shape[1] != OBSERVATION_SIZE:
            raise ConversionError(
                f"{_key(file, index, 'observations/observation')} is {vector.shape}; expected "
                f"(T+1, {OBSERVATION_SIZE}), the {KITCHEN_ENV_ID} observation"
            )
        if actions.ndim != 2 or actions.shape[1] != action_size or vector.shape[0] != actions.shape[0] + 1:
            raise ConversionError(
                f"{_key(file, index, 'actions')} is {actions.shape}; expected ({vector.shape[0] - 1}, "
                f"{action_size}) beside observations {vector.shape}"
            )
        if actions.shape[0] == 0:
            raise ConversionError(f"{_key(file, index, 'actions')} is empty")
        for name, values in (("observations/observation", vector), ("actions", actions)):
            if not np.isfinite(values).all():
                raise ConversionError(f"{_key(file, index, name)} has NaN or infinite values")
        return episode

    def features(self, info: EpisodeInfo) -> dict[str, dict]:
        assert isinstance(info, MinariEpisode)
        from lerobot_meat.datasets.scripted.kitchen_recorder import kitchen_features  # noqa: PLC0415

        observation = ObservationSpec(cameras=[], environment_state=info.environment_state, shadows=False)
        return kitchen_features(observation, info.tasks)

    def _kitchen_model(self):
        """This thread's bare kitchen (FrankaKitchen-v1's model and data), to set recorded states into."""
        if not hasattr(self._local, "kitchen"):
            _, kitchen_env, _ = _kitchen()
            self._local.kitchen = kitchen_env.KitchenEnv()
        return self._local.kitchen

    def frames(self, info: EpisodeInfo, cameras: tuple[str, ...]) -> Iterator[dict[str, np.ndarray]]:
        assert isinstance(info, MinariEpisode)
        franka_kitchen, _, scripted = _kitchen()
        dataset = _minari().MinariDataset(info.data)
        episode = self._read(dataset, info.path, info.index)
        vector = np.asarray(episode.observations["observation"])
        actions = np.asarray(episode.actions, dtype=np.float32)
        if actions.shape[0] != info.length:
            raise ConversionError(
                f"{_key(info.path, info.index, 'actions')} changed length since it was checked"
            )
        phases, stages = scripted.subtask_labels(info.tasks, info.completion_steps, info.length)
        robot, objects = franka_kitchen.ROBOT_QPOS, franka_kitchen.OBJECT_QPOS
        kitchen = self._kitchen_model() if cameras else None
        # One renderer per episode, closed with it: a GL context left to the interpreter's exit fails to free.
        renderers = {
            size: franka_kitchen.KitchenRenderer(kitchen.model, *size)
            for size in {info.cameras[camera][:2] for camera in cameras}
        }
        try:
            for t in range(info.length):
                frame = {
                    STATE_KEY: vector[t, robot].astype(np.float32),
                    "action": actions[t],
                    "reward_stage": stages[t : t + 1],
                    "phase_index": phases[t : t + 1],
                }
                if info.environment_state:
                    frame[ENV_STATE_KEY] = vector[t, objects].astype(np.float32)
                if cameras:
                    set_kitchen_state(kitchen, vector[t])
                for camera in cameras:
                    frame[camera] = renderers[info.cameras[camera][:2]].render(kitchen.data, camera)
                yield frame
        finally:
            for renderer in renderers.values():
                renderer.close()


def set_kitchen_state(kitchen, observation: np.ndarray) -> None:
    """Set a kitchen's joints to a 59-d observation (robot qpos, qvel; object qpos, qvel) and recompute it."""
    import mujoco  # noqa: PLC0415

    franka_kitchen, _, _ = _kitchen()
    data = kitchen.data
    data.qpos[:9] = observation[franka_kitchen.ROBOT_QPOS]
    data.qvel[:9] = observation[9:18]
    data.qpos[9:] = observation[franka_kitchen.OBJECT_QPOS]
    data.qvel[9:] = observation[39:59]
    mujoco.mj_forward(kitchen.model, data)
