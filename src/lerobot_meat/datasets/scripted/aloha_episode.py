"""A scripted ALOHA episode: a script (`aloha`) run in gym-aloha's simulations, as joint-space actions.

gym-aloha's mocap ("end-effector") model of the arms turns the script's finger targets into joint positions
(it is the inverse kinematics), and gym-aloha's joint-space task executes them in lockstep; the (T, 14)
joint-space actions are what `aloha_recorder` replays and records.
"""

import collections
from dataclasses import dataclass, field

import numpy as np

from lerobot_meat.datasets.scripted.aloha import ARMS, FEEDBACK_SOURCES, SCRIPTS, EndEffectorTracker
from lerobot_meat.extras import missing_extra
from lerobot_meat.tasks import get_task

try:
    from dm_control import mujoco
    from dm_control.rl import control
    from dm_control.suite import base
    from gym_aloha.constants import ASSETS_DIR, DT, normalize_puppet_gripper_position
    from gym_aloha.tasks.sim_end_effector import InsertionEndEffectorTask, TransferCubeEndEffectorTask
    from gym_aloha.utils import sample_box_pose, sample_insertion_pose
except ImportError as error:
    raise missing_extra("aloha", error) from error


class _EndEffectorIK:
    """Mixin for gym-aloha's end-effector tasks, used as the arms' inverse kinematics; nothing is rendered.

    With `place_objects_from_seed` the objects are placed as gym-aloha places them for `seed` (the script then
    closes its loop on this simulation); without, they stay where the XML puts them and are meant to be made
    non-colliding (`disable_object_collisions`): they then fall through the table, and this simulation's
    object poses and rewards mean nothing (the objects that matter are the joint-space env's).
    """

    seed: int | None = None
    place_objects_from_seed: bool = True

    def initialize_episode(self, physics):
        self.initialize_robots(physics)
        if self.place_objects_from_seed:
            self.place_objects(physics)
        base.Task.initialize_episode(self, physics)

    def get_observation(self, physics):
        return collections.OrderedDict(qpos=self.get_qpos(physics), env_state=self.get_env_state(physics))


def disable_object_collisions(physics) -> None:
    """Let the free bodies (the task's objects) pass through everything in `physics` (a model of its own)."""
    model = physics.model
    free = mujoco.wrapper.mjbindings.enums.mjtJoint.mjJNT_FREE
    free_bodies = {model.jnt_bodyid[j] for j in range(model.njnt) if model.jnt_type[j] == free}
    for geom in range(model.ngeom):
        if model.geom_bodyid[geom] in free_bodies:
            model.geom_contype[geom] = model.geom_conaffinity[geom] = 0


class _TransferCubeIK(_EndEffectorIK, TransferCubeEndEffectorTask):
    def place_objects(self, physics):
        physics.named.data.qpos["red_box_joint"] = sample_box_pose(self.seed)


class _InsertionIK(_EndEffectorIK, InsertionEndEffectorTask):
    def place_objects(self, physics):
        peg_pose, socket_pose = sample_insertion_pose(self.seed)
        physics.named.data.qpos["red_peg_joint"] = peg_pose
        physics.named.data.qpos["blue_socket_joint"] = socket_pose


_IK_TASKS = {
    "transfer_cube": (_TransferCubeIK, "bimanual_viperx_end_effector_transfer_cube.xml"),
    "insertion": (_InsertionIK, "bimanual_viperx_end_effector_insertion.xml"),
}


@dataclass
class ScriptedEpisode:
    """One scripted rollout.

    Attributes:
        joint_actions: (T, 14) joint-space actions (gym-aloha's layout: left arm 6, left gripper, right arm 6,
            right gripper; grippers normalized 0 closed .. 1 open) that reproduce the rollout.
        rewards: (T,) reward stage per step in the joint-space env.
        phases: (T,) phase name per step.
    """

    task: str
    seed: int
    joint_actions: np.ndarray
    rewards: np.ndarray
    phases: list[str] = field(default_factory=list)

    @property
    def success(self) -> bool:
        return bool(self.rewards.max() == get_task(self.task).max_stage)


def run_scripted_episode(task: str, seed: int, episode_length: int | None = None) -> ScriptedEpisode:
    """Run a task's script and play its joint trajectory on gym-aloha's joint-space task reset with `seed`.

    Two simulations step in lockstep: gym-aloha's end-effector (mocap) model of the arms is the inverse
    kinematics (the script's mocap command moves it, and the joint positions it reaches are the joint-space
    action), and the joint-space env (`AlohaFastEnv`, state only) is the robot that executes them, whose
    rewards are returned. The script's closed-loop hooks and the tracker's integral term read the objects and
    fingers of the simulation named by the script's `feedback`. Replaying `joint_actions` in the joint-space
    env reset with the same seed reproduces the rollout exactly.
    """
    if task not in SCRIPTS:
        raise ValueError(f"task must be one of {sorted(SCRIPTS)}, got {task!r}")
    if SCRIPTS[task].feedback not in FEEDBACK_SOURCES:
        raise ValueError(f"{SCRIPTS[task].__name__}.feedback must be one of {FEEDBACK_SOURCES}")
    from lerobot_meat.envs.aloha_fast import AlohaFastEnv  # noqa: PLC0415 - it imports LeRobot; keep it lazy

    script = SCRIPTS[task]()
    episode_length = episode_length or script.nominal_length
    if episode_length < 1:
        raise ValueError(f"episode_length must be >= 1, got {episode_length}")
    task_cls, xml = _IK_TASKS[task]
    ik_task = task_cls()
    ik_task.seed, ik_task.place_objects_from_seed = seed, script.feedback == "end_effector"
    physics = mujoco.Physics.from_xml_path(str(ASSETS_DIR / xml))
    if script.feedback == "joint":
        disable_object_collisions(physics)
    ik = control.Environment(
        physics, ik_task, float("inf"), control_timestep=DT, n_sub_steps=None, flat_observation=False
    )
    ik_observation = ik.reset().observation
    robot = AlohaFastEnv(task, cameras=(), environment_state=True)
    joint_observation, _ = robot.reset(seed=seed)

    def feedback_source() -> tuple[mujoco.Physics, np.ndarray]:
        """The physics whose fingers the tracker measures, and the object poses the script reads."""
        if script.feedback == "end_effector":
            return ik.physics, ik_observation["env_state"]
        return robot.physics, joint_observation["environment_state"]

    script.plan(feedback_source()[1])
    tracker = EndEffectorTracker()
    time_scale = script.nominal_length / episode_length
    actions, rewards, phases = [], [], []
    for step in range(episode_length):
        script_step = step * time_scale
        measured_physics, env_state = feedback_source()
        script.replan(round(script_step), env_state)
        targets = {arm: script.plans[arm].at(script_step) for arm in ARMS}
        command = np.concatenate(
            [tracker.command(ik.physics, measured_physics, arm, targets[arm]) for arm in ARMS]
        )
        ik_observation = ik.step(command).observation
        joints = ik_observation["qpos"].astype(np.float32)  # executed exactly as recorded (float32)
        # The joint-space env commands the grippers, so pass on the gripper *command*.
        gripper_ctrl = ik.physics.data.ctrl
        joints[6] = normalize_puppet_gripper_position(gripper_ctrl[0])
        joints[13] = normalize_puppet_gripper_position(gripper_ctrl[2])
        joint_observation, reward, _, _, _ = robot.step(joints)
        actions.append(joints)
        rewards.append(reward)
        phases.append(script.phase(script_step))
    robot.close()
    return ScriptedEpisode(task, seed, np.array(actions, dtype=np.float32), np.array(rewards), phases)
