"""`robomimic`: RoboMimic's HDF5 datasets (many demos in one file), with images re-rendered from states.

    /data                        attrs `total`, `env_args` (JSON: env_name, env_version, type 1 = robosuite,
                                 env_kwargs)
    /data/demo_N/actions         (T, A) float in [-1, 1]                 -> action
    /data/demo_N/states          (T, D) float, flattened MuJoCo states   -> what images are re-rendered from
    /data/demo_N/obs/<key>       low-dim observations and, in image datasets, `<camera>_image` (T, H, W, 3)
                                 uint8 stored upright
    /data/demo_N                 attrs `model_file` (the scene's MuJoCo XML), `num_samples`
    /mask/<key>                  demo names (byte strings) of a subset: `train`, `valid`, ...

`observation.state` is the robomimic env's `agent_pos` (per arm eef_pos, eef_quat, gripper_qpos, from the
stored `robot<i>_*` observations) and `observation.environment_state` the stored `object` observation; a
camera that is not stored is re-rendered from `states` in a robosuite env of the file's task at the requested
size (never by replaying actions, which drifts). Without stored observations the low-dim ones are recomputed
from `states` too. Each read-ahead worker thread re-renders in its own robosuite env.

A file recorded with robosuite < 1.5 has model XML that 1.5 does not load (renamed meshes and sites); its
states are then loaded into a fresh env of the task, with a `RobosuiteVersionWarning` (the robot and objects
are where they were; textures may differ).
"""

import json
import threading
import warnings
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from lerobot_meat.datasets.convert.hdf5 import dataset, finite, h5py, open_hdf5, same_length
from lerobot_meat.datasets.convert.source_format import (
    ConversionError,
    ConvertOptions,
    EpisodeInfo,
    SourceFormat,
    natural_key,
    vector_feature,
)
from lerobot_meat.observation import ENV_STATE_KEY, STATE_KEY, ObservationSpec
from lerobot_meat.tasks import ROBOMIMIC_STATE_KEYS, TASKS, TaskSpec, find_task

DEFAULT_CAMERA = "agentview"  # the robomimic env's default, and the paper's
OBJECT_KEY = "object"
IMAGE_SUFFIX = "_image"


class RobosuiteVersionWarning(UserWarning):
    """A file's model XML does not load in this robosuite; its states go into a fresh env of the task."""


@dataclass(frozen=True)
class RobomimicEpisode(EpisodeInfo):
    """One demo of a robomimic file.

    Attributes:
        task: The registered task of the file's `env_args`.
        demo: The demo's group name ("demo_3").
        stored: Cameras read from `obs/<camera>_image`; the other cameras are re-rendered from `states`.
        low_dim_stored: The low-dim observations are stored (else they are recomputed from `states`).
        environment_state: Write `observation.environment_state`.
    """

    task: TaskSpec
    demo: str
    stored: tuple[str, ...]
    low_dim_stored: bool
    environment_state: bool

    @property
    def renders(self) -> bool:
        """Whether converting this demo needs a robosuite env."""
        return not self.low_dim_stored or any(camera not in self.stored for camera in self.cameras)


def _env_args(file: "h5py.File") -> dict:
    data = file.get("data")
    if not isinstance(data, h5py.Group):
        raise ConversionError(f"{file.filename}: no 'data' group; not a robomimic dataset")
    if "env_args" not in data.attrs:
        raise ConversionError(f"{file.filename}: 'data' has no attribute 'env_args'; not a robomimic dataset")
    try:
        env_args = json.loads(data.attrs["env_args"])
    except (TypeError, ValueError) as error:
        raise ConversionError(
            f"{file.filename}: 'data' attribute 'env_args' is not JSON ({error})"
        ) from error
    if not isinstance(env_args, dict) or "env_name" not in env_args:
        raise ConversionError(f"{file.filename}: 'data' attribute 'env_args' has no 'env_name'")
    return env_args


def _task(file: "h5py.File", env_args: dict) -> TaskSpec:
    robomimic = [spec.gym_id for spec in TASKS.values() if spec.env_type == "robomimic"]
    if env_args.get("type", 1) != 1:
        raise ConversionError(
            f"{file.filename}: env_args type is {env_args.get('type')!r}; only robosuite files (type 1) "
            "convert"
        )
    spec = find_task(str(env_args["env_name"]))
    if spec is None or spec.env_type != "robomimic":
        raise ConversionError(
            f"{file.filename}: env_args env_name is {env_args['env_name']!r}; the robomimic tasks are "
            f"{robomimic}"
        )
    return spec


def _demos(file: "h5py.File", filter_key: str | None) -> list[str]:
    demos = sorted(
        (name for name in file["data"] if name.startswith("demo")), key=lambda n: natural_key(Path(n))
    )
    if filter_key is None:
        return demos
    masks = file.get("mask")
    if not isinstance(masks, h5py.Group) or filter_key not in masks:
        found = list(masks) if isinstance(masks, h5py.Group) else []
        raise ConversionError(f"{file.filename}: no 'mask/{filter_key}'; its filter keys are {found}")
    chosen = {name.decode() if isinstance(name, bytes) else str(name) for name in masks[filter_key][()]}
    unknown = sorted(chosen - set(demos))
    if unknown:
        raise ConversionError(
            f"{file.filename}: 'mask/{filter_key}' lists demos that are not in 'data': {unknown}"
        )
    return [demo for demo in demos if demo in chosen]


def _low_dim_keys(task: TaskSpec) -> list[str]:
    arms = task.action_size // 7
    return [f"robot{arm}_{key}" for arm in range(arms) for key in ROBOMIMIC_STATE_KEYS]


class RobomimicHdf5(SourceFormat):
    name = "robomimic"
    description = "robomimic datasets: data/demo_N/{actions,states,obs/*}; images re-rendered from states"
    default_fps = 20
    robot_type = "panda"

    def __init__(self):
        self._local = threading.local()  # each read-ahead thread's robosuite envs
        self._xml_fails: set[Path] = set()  # files whose model XML does not load here

    def default_task(self, source: Path) -> str:
        with open_hdf5(self.find_episodes(source)[0]) as file:
            return _task(file, _env_args(file)).instruction

    def episodes(self, path: Path, options: ConvertOptions) -> list[RobomimicEpisode]:
        with open_hdf5(path) as file:
            env_args = _env_args(file)
            task = _task(file, env_args)
            demos = _demos(file, options.filter_key)[: options.max_episodes]
            if not demos:
                raise ConversionError(f"{path}: no demos to convert (filter key {options.filter_key!r})")
            return [self._inspect_demo(file, task, demo, options) for demo in demos]

    def _inspect_demo(self, file: "h5py.File", task: TaskSpec, demo: str, options: ConvertOptions):
        group = f"data/{demo}"
        actions = dataset(file, f"{group}/actions", 2, "fiu")
        states = dataset(file, f"{group}/states", 2, "fiu")
        if actions.shape[1] != task.action_size:
            raise ConversionError(
                f"{file.filename}: '{group}/actions' has {actions.shape[1]} values per frame; {task.gym_id} "
                f"(env_args) has {task.action_size}"
            )
        obs = file.get(f"{group}/obs")
        stored_keys = set(obs) if isinstance(obs, h5py.Group) else set()
        low_dim = _low_dim_keys(task) + ([OBJECT_KEY] if options.environment_state else [])
        missing = [key for key in low_dim if key not in stored_keys]
        if stored_keys and missing and len(missing) < len(low_dim):
            raise ConversionError(
                f"{file.filename}: '{group}/obs' has no {missing} (it has {sorted(stored_keys)})"
            )
        vectors = {"actions": actions, "states": states}
        if not missing:
            vectors |= {f"obs/{key}": dataset(file, f"{group}/obs/{key}", 2, "f") for key in low_dim}
            objects = vectors.get(f"obs/{OBJECT_KEY}")
            if objects is not None and objects.shape[1] != task.env_state_size:
                raise ConversionError(
                    f"{file.filename}: '{group}/obs/{OBJECT_KEY}' has {objects.shape[1]} values; "
                    f"{task.gym_id} has {task.env_state_size}"
                )
            sizes = [vectors[f"obs/{key}"].shape[1] for key in _low_dim_keys(task)]
            if sum(sizes) != task.state_size:
                raise ConversionError(
                    f"{file.filename}: '{group}/obs' robot observations have {sum(sizes)} values; "
                    f"{task.gym_id} has {task.state_size} ({_low_dim_keys(task)})"
                )
        stored = [key.removesuffix(IMAGE_SUFFIX) for key in sorted(stored_keys) if key.endswith(IMAGE_SUFFIX)]
        if options.cameras is None:
            cameras = stored or [DEFAULT_CAMERA]
        else:
            cameras = list(options.cameras)
            unknown = [camera for camera in cameras if camera not in stored and camera not in task.cameras]
            if unknown:
                raise ConversionError(
                    f"{file.filename}: cameras {unknown} are neither stored in '{group}/obs' nor cameras of "
                    f"{task.gym_id} ({list(task.cameras)})"
                )
        size = options.image_size or (ObservationSpec.image_height, ObservationSpec.image_width)
        shapes: dict[str, tuple[int, int, int]] = {}
        for camera in cameras:
            if camera in stored:
                node = dataset(file, f"{group}/obs/{camera}{IMAGE_SUFFIX}", 4, "u")
                if node.shape[-1] != 3 or node.dtype != np.uint8:
                    raise ConversionError(
                        f"{file.filename}: '{group}/obs/{camera}{IMAGE_SUFFIX}' is {node.shape} "
                        f"{node.dtype}; expected (T, H, W, 3) uint8"
                    )
                vectors[f"obs/{camera}{IMAGE_SUFFIX}"] = node
                shapes[camera] = tuple(node.shape[1:])
            else:
                shapes[camera] = (*size, 3)
        same_length(file, {f"{group}/{name}": node for name, node in vectors.items()})
        for name in ("actions", "states"):
            finite(file, f"{group}/{name}", vectors[name][()])
        if "model_file" not in file[group].attrs and any(camera not in stored for camera in cameras):
            raise ConversionError(
                f"{file.filename}: '{group}' has no attribute 'model_file' to re-render from"
            )
        return RobomimicEpisode(
            path=Path(file.filename),
            length=actions.shape[0],
            cameras=shapes,
            shapes={"actions": (task.action_size,), "states": tuple(states.shape[1:])},
            task=task,
            demo=demo,
            stored=tuple(camera for camera in cameras if camera in stored),
            low_dim_stored=not missing,
            environment_state=options.environment_state,
        )

    def features(self, info: EpisodeInfo) -> dict[str, dict]:
        assert isinstance(info, RobomimicEpisode)
        task = info.task
        features = {
            STATE_KEY: vector_feature((task.state_size,), list(task.state_names)),
            "action": vector_feature((task.action_size,), []),
        }
        if info.environment_state:
            features[ENV_STATE_KEY] = vector_feature((task.env_state_size,), [])
        return features

    def _env(self, task: TaskSpec, fresh: bool):
        """This thread's robosuite env of `task` (`fresh`: one that never loads a file's XML)."""
        from lerobot_meat.envs import robomimic as sim  # noqa: PLC0415 - robosuite only when re-rendering

        envs = self._local.__dict__.setdefault("envs", {})
        key = (task.name, fresh)
        env = envs.get(key)
        if env is None:
            env = envs[key] = sim.make_robosuite_env(task, offscreen=True)
            sim.reset(env)
        elif fresh and env.sim is None:  # freed after its last episode (`_scene` loads the others' scenes)
            sim.reset(env)
        return sim, env

    def _scene(self, info: "RobomimicEpisode", model_file: str, first_state: np.ndarray):
        """A robosuite env showing the demo's scene: its own XML, or a fresh env when that does not load."""
        if info.path in self._xml_fails:  # a file of an older robosuite: its other demos did not load either
            return self._checked(info, *self._env(info.task, fresh=True), first_state)
        sim, env = self._env(info.task, fresh=False)
        try:
            sim.reset(env, env.edit_model_xml(model_file))
            env.sim.reset()
        except ValueError as error:  # MuJoCo's XML errors (a mesh or site robosuite renamed since)
            self._local.envs.pop((info.task.name, False))  # closed by the failed reload: made anew if needed
            self._xml_fails.add(info.path)
            warnings.warn(
                f"{info.path}: '{info.demo}' model_file does not load in this robosuite "
                f"({str(error)[:200]}); its states (and those of the file's other demos) go into a fresh "
                f"{info.task.gym_id} env",
                RobosuiteVersionWarning,
                stacklevel=2,
            )
            sim, env = self._env(info.task, fresh=True)
        return self._checked(info, sim, env, first_state)

    def _checked(self, info: "RobomimicEpisode", sim, env, first_state: np.ndarray):
        """(sim, env), after checking that the demo's states fit the env."""
        expected = env.sim.get_state().flatten().shape[0]
        if first_state.shape[0] != expected:
            raise ConversionError(
                f"{info.path}: 'data/{info.demo}/states' has {first_state.shape[0]} values per frame; a "
                f"{info.task.gym_id} env has {expected} (a file of another task or robot?)"
            )
        return sim, env

    def frames(self, info: EpisodeInfo, cameras: tuple[str, ...]) -> Iterator[dict[str, np.ndarray]]:
        assert isinstance(info, RobomimicEpisode)
        task, group = info.task, f"data/{info.demo}"
        with open_hdf5(info.path) as file:
            actions = file[f"{group}/actions"][()]
            states = file[f"{group}/states"][()]
            obs = file[f"{group}/obs"] if info.low_dim_stored or info.stored else None
            env = sim = None
            try:
                if info.renders:
                    sim, env = self._scene(info, str(file[group].attrs["model_file"]), states[0])
                if info.low_dim_stored:
                    agent_pos = np.concatenate([obs[key][()] for key in _low_dim_keys(task)], axis=1)
                    env_state = obs[OBJECT_KEY][()] if info.environment_state else None
                for t in range(info.length):
                    if env is not None:
                        sim.load_state(env, states[t])
                    if info.low_dim_stored:
                        frame = {STATE_KEY: agent_pos[t].astype(np.float32)}
                        if env_state is not None:
                            frame[ENV_STATE_KEY] = env_state[t].astype(np.float32)
                    else:
                        pos, objects = sim.low_dim(env, task)
                        frame = {STATE_KEY: pos.astype(np.float32)}
                        if info.environment_state:
                            frame[ENV_STATE_KEY] = objects.astype(np.float32)
                    frame["action"] = actions[t].astype(np.float32)
                    for camera in cameras:
                        if camera in info.stored:
                            frame[camera] = obs[f"{camera}{IMAGE_SUFFIX}"][t]
                        else:
                            height, width, _ = info.cameras[camera]
                            frame[camera] = sim.render(env, camera, height, width)
                    yield frame
            finally:
                if env is not None:
                    # Freed here, in this thread, rather than by the garbage collector wherever it runs once
                    # the read-ahead threads are gone (see `free_simulation`); the next episode loads its own
                    # scene.
                    sim.free_simulation(env)


@dataclass
class Demo:
    """One demo to write in this format (see `write_file`).

    Attributes:
        actions: (T, A); states: (T, D) flattened MuJoCo states; model_file: the scene's XML.
        obs: Observation name -> (T, ...) array (robomimic's keys: "robot0_eef_pos", "object",
            "agentview_image", ...); empty for a states-only file.
    """

    actions: np.ndarray
    states: np.ndarray
    model_file: str
    obs: dict[str, np.ndarray]


def write_file(
    path: Path, env_name: str, demos: dict[str, Demo], masks: dict[str, list[str]], env_version: str = "1.5.1"
) -> None:
    """Write demos in robomimic's format (as robomimic's `dataset_states_to_obs` does), e.g. for tests."""
    with h5py.File(path, "w") as file:
        data = file.create_group("data")
        env_args = {"env_name": env_name, "env_version": env_version, "type": 1, "env_kwargs": {}}
        data.attrs["env_args"] = json.dumps(env_args)
        data.attrs["total"] = sum(len(demo.actions) for demo in demos.values())
        for name, demo in demos.items():
            group = data.create_group(name)
            group.attrs["model_file"] = demo.model_file
            group.attrs["num_samples"] = len(demo.actions)
            group.create_dataset("actions", data=demo.actions)
            group.create_dataset("states", data=demo.states)
            group.create_dataset("rewards", data=np.zeros(len(demo.actions)))
            group.create_dataset("dones", data=np.zeros(len(demo.actions), dtype=np.int64))
            for key, values in demo.obs.items():
                group.create_dataset(f"obs/{key}", data=values)
        for key, names in masks.items():
            file.create_dataset(f"mask/{key}", data=np.array([name.encode() for name in names], dtype="S"))


def rollout_demo(
    task: TaskSpec, length: int, seed: int, cameras: tuple[str, ...] = (), size: tuple[int, int] = (84, 84)
) -> tuple[Demo, np.ndarray, np.ndarray, dict[str, np.ndarray]]:
    """A demo recorded as robomimic records one, from `length` random actions in the robomimic env's
    simulation (for tests and benchmarks: not a demonstration of the task).

    Returns:
        The demo with its observations stored (low-dim keys, `object`, `<camera>_image`), and what the env
        observed: agent_pos (T, 9 * arms), environment_state (T, env_state_size), camera -> (T, H, W, 3).
    """
    from lerobot_meat.envs import robomimic as sim  # noqa: PLC0415 - robosuite only when recording

    env = sim.make_robosuite_env(task, offscreen=bool(cameras))
    np.random.seed(seed)  # robosuite's placements draw from NumPy's global generator
    sim.reset(env)
    rng = np.random.default_rng(seed)
    states, actions, agent_pos, objects = [], [], [], []
    frames: dict[str, list[np.ndarray]] = {camera: [] for camera in cameras}
    for _ in range(length):
        env.sim.forward()  # the state as stored; post-step observations would lag a substep
        states.append(env.sim.get_state().flatten())
        pos, obj = sim.low_dim(env, task)
        agent_pos.append(pos)
        objects.append(obj)
        for camera in cameras:
            frames[camera].append(sim.render(env, camera, *size))
        action = rng.uniform(-0.3, 0.3, task.action_size)
        actions.append(action)
        env.step(action)
    model_file = env.sim.model.get_xml()
    sim.close(env)
    pos_array, object_array = np.stack(agent_pos), np.stack(objects)
    images = {camera: np.stack(values) for camera, values in frames.items()}
    obs: dict[str, np.ndarray] = {}
    start = 0
    for key in _low_dim_keys(task):
        size_of = len(ROBOMIMIC_STATE_KEYS[key.split("_", 1)[1]])
        obs[key] = pos_array[:, start : start + size_of]
        start += size_of
    obs[OBJECT_KEY] = object_array
    obs |= {f"{camera}{IMAGE_SUFFIX}": values for camera, values in images.items()}
    return Demo(np.stack(actions), np.stack(states), model_file, obs), pos_array, object_array, images
