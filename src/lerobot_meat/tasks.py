"""The task registry: every constant that describes a task, declared once.

Envs, the scripted recorder, experiment plans, stage-wise success and routing sources all read a task's gym
id, rate, lengths, sizes, cameras, stage and phase names from here. Adding a task is one `TaskSpec` entry
(and the env module that simulates it).

This module is light (no simulator, no LeRobot import): the plugin's env configs import it.
"""

from dataclasses import dataclass


@dataclass(frozen=True)
class TaskSpec:
    """What one task is, independent of how a policy observes it.

    Attributes:
        name: Short name used by the lab's CLIs and plans ("transfer_cube").
        env_type: The LeRobot env type that simulates it (`--env.type`).
        gym_id: The task's gym id as LeRobot's env configs name it (`--env.task`).
        fps: Control rate (Hz).
        episode_length: Default evaluation episode length (control steps).
        demo_length: Length of a scripted demonstration (control steps; the paper's Table 9).
        state_size: Size of `observation.state`.
        action_size: Size of `action`.
        env_state_size: Size of `observation.environment_state` (object poses).
        cameras: Camera names the simulator can render.
        stage_names: Name of each reward stage 0..max_stage (the reward is the stage reached).
        table_columns: The paper's stage-wise success columns: column name -> reward stage.
        phase_names: The scripted demonstration's phases, in order (the dataset's `phase_index` names).
        instruction: The natural-language task string stored with every frame.
        state_names: The name of each `observation.state` entry; empty when they are not named.
    """

    name: str
    env_type: str
    gym_id: str
    fps: int
    episode_length: int
    demo_length: int
    state_size: int
    action_size: int
    env_state_size: int
    cameras: tuple[str, ...]
    stage_names: tuple[str, ...]
    table_columns: dict[str, int]
    phase_names: tuple[str, ...]
    instruction: str
    state_names: tuple[str, ...] = ()

    @property
    def max_stage(self) -> int:
        """The reward stage that means success."""
        return len(self.stage_names) - 1


ALOHA_CAMERAS = ("top", "angle", "front_close")
# Franka Kitchen (gymnasium-robotics' FrankaKitchen-v1): "overview" is the env's own free camera, the other
# two are the model's fixed cameras.
KITCHEN_CAMERAS = ("overview", "left_cap", "right_cap")
# Every subtask the kitchen simulates, in gymnasium-robotics' order.
KITCHEN_SUBTASKS = (
    "bottom burner", "top burner", "light switch", "slide cabinet", "hinge cabinet", "microwave", "kettle"
)  # fmt: skip
# The task set of D4RL's kitchen-complete dataset (KitchenMicrowaveKettleLightSliderV0), in D4RL's order.
KITCHEN_COMPLETE_TASKS = ("microwave", "kettle", "light switch", "slide cabinet")
# The task set of D4RL's partial and mixed datasets (KitchenMicrowaveKettleBottomBurnerLightV0), D4RL's order.
KITCHEN_PARTIAL_TASKS = ("microwave", "kettle", "bottom burner", "light switch")
# The named task sets (`lerobot-meat-scripted --subtasks=NAME`) and their instructions.
KITCHEN_TASK_SETS = {"complete": KITCHEN_COMPLETE_TASKS, "partial": KITCHEN_PARTIAL_TASKS}
KITCHEN_INSTRUCTIONS = {
    KITCHEN_COMPLETE_TASKS: "Open the microwave, move the kettle, turn the light on, slide the cabinet open.",
    KITCHEN_PARTIAL_TASKS: "Open the microwave, move the kettle, turn the bottom burner on, light on.",
}


def kitchen_subtasks(tasks, field: str, allowed: tuple[str, ...] = KITCHEN_SUBTASKS) -> tuple[str, ...]:
    """`tasks` as a tuple of distinct subtasks from `allowed`, or a ValueError naming `field`."""
    tasks = tuple(tasks)
    unknown = [task for task in tasks if task not in allowed]
    if unknown or not tasks or len(set(tasks)) != len(tasks):
        raise ValueError(f"{field} must be distinct subtasks from {list(allowed)}, got {list(tasks)}")
    return tasks


def kitchen_task_set(text: str | None) -> tuple[str, ...]:
    """A named Kitchen task set ("complete", the default, or "partial") or a comma-separated list."""
    text = "complete" if text is None else text.strip()
    if text.lower() in KITCHEN_TASK_SETS:
        return KITCHEN_TASK_SETS[text.lower()]
    return tuple(task.strip() for task in text.split(",") if task.strip())


def kitchen_instruction(tasks: tuple[str, ...] | list[str]) -> str:
    """The language instruction of an episode of the Kitchen subtasks `tasks` (in order)."""
    tasks = tuple(tasks)
    if tasks in KITCHEN_INSTRUCTIONS:
        return KITCHEN_INSTRUCTIONS[tasks]
    return f"Complete the kitchen subtasks in order: {', '.join(tasks)}."


# robosuite's cameras of a one-Panda scene, and the extra ones of the two-arm Transport scene.
ROBOSUITE_CAMERAS = (
    "agentview",
    "sideview",
    "frontview",
    "birdview",
    "robot0_eye_in_hand",
    "robot0_robotview",
)
TRANSPORT_CAMERAS = (*ROBOSUITE_CAMERAS, "shouldercamera0", "shouldercamera1", "robot1_eye_in_hand",
                     "robot1_robotview")  # fmt: skip


# A RoboMimic task's state, per arm i: the low-dim observations robot{i}_<key> of each size, in this order.
ROBOMIMIC_STATE_KEYS = {
    "eef_pos": ("x", "y", "z"),
    "eef_quat": ("x", "y", "z", "w"),
    "gripper_qpos": ("left", "right"),
}


def robomimic_state_names(arms: int) -> tuple[str, ...]:
    """The `observation.state` entries of a RoboMimic task with `arms` robots, e.g. "robot0_eef_pos_x"."""
    return tuple(
        f"robot{arm}_{key}_{axis}"
        for arm in range(arms)
        for key, axes in ROBOMIMIC_STATE_KEYS.items()
        for axis in axes
    )


def _robomimic_task(
    name: str, env_name: str, episode_length: int, arms: int, env_state_size: int, phases, instruction: str
) -> TaskSpec:
    """A RoboMimic task on robosuite: 20 Hz OSC_POSE control (7 per arm), a sparse success reward, state =
    per arm end-effector position (3), quaternion (4, x y z w) and gripper finger positions (2)."""
    return TaskSpec(
        name=name,
        env_type="robomimic",
        gym_id=env_name,  # robosuite's env name, as robomimic's files record it in `env_args`
        fps=20,
        episode_length=episode_length,
        demo_length=episode_length,
        state_size=9 * arms,
        action_size=7 * arms,
        env_state_size=env_state_size,  # robosuite's `object-state` (robomimic's `object` key)
        cameras=TRANSPORT_CAMERAS if arms == 2 else ROBOSUITE_CAMERAS,
        stage_names=("running", "success"),
        table_columns={"Success": 1},
        phase_names=tuple(phases),
        instruction=instruction,
        state_names=robomimic_state_names(arms),
    )


# MetaWorld's MT10 tasks (metaworld 3.0's v3 envs), in MT10's order; LeRobot's `--env.task` spelling is
# "metaworld-<name>". The order is the task code's (`metaworld_task_code`): adding a task appends it.
METAWORLD_TASKS = (
    "reach-v3", "push-v3", "pick-place-v3", "door-open-v3", "drawer-open-v3", "drawer-close-v3",
    "button-press-topdown-v3", "peg-insert-side-v3", "window-open-v3", "window-close-v3",
)  # fmt: skip
METAWORLD_INSTRUCTIONS = {
    "reach-v3": "Reach a goal position.",
    "push-v3": "Push the puck to a goal.",
    "pick-place-v3": "Pick and place a puck to a goal.",
    "door-open-v3": "Open a door with a revolving joint.",
    "drawer-open-v3": "Open a drawer.",
    "drawer-close-v3": "Close a drawer.",
    "button-press-topdown-v3": "Press a button from the top.",
    "peg-insert-side-v3": "Insert a peg sideways.",
    "window-open-v3": "Push and open a window.",
    "window-close-v3": "Push and close a window.",
}
# MetaWorld's observation (39,): hand position (3), gripper opening (1), two objects' position and quaternion
# (7 each), the same 18 of the previous step, the goal position (3). `observation.state` is the first 4, as
# LeRobot's metaworld env observes `agent_pos`; `observation.environment_state` the other 35.
METAWORLD_STATE_SIZE = 4
METAWORLD_OBSERVATION_SIZE = 39
# A MetaWorld frame's phase: its expert's gripper command (the recorder's `gripper_phase`).
METAWORLD_PHASES = ("gripper_open", "gripper_closed")


def metaworld_task_name(env_name: str) -> str:
    """The registry's name of a MetaWorld env ("pick-place-v3" -> "metaworld_pick_place")."""
    return "metaworld_" + env_name.removesuffix("-v3").replace("-", "_")


def metaworld_task_code(gym_id: str) -> tuple[float, ...]:
    """The one-hot code of a MetaWorld task among `METAWORLD_TASKS` ("metaworld-push-v3" -> (0, 1, 0, ...)),
    which `--env.task_code=true` appends to `observation.environment_state` so a policy can tell the tasks
    apart where their observations overlap."""
    env_name = gym_id.removeprefix("metaworld-")
    if env_name not in METAWORLD_TASKS:
        raise ValueError(f"a MetaWorld task must be one of {list(METAWORLD_TASKS)}, got {gym_id!r}")
    return tuple(float(name == env_name) for name in METAWORLD_TASKS)


def _metaworld_task(env_name: str) -> TaskSpec:
    """A MetaWorld task: a Sawyer arm, 4-d end-effector deltas and gripper action, a sparse success."""
    return TaskSpec(
        name=metaworld_task_name(env_name),
        env_type="mw_state",
        gym_id=f"metaworld-{env_name}",
        fps=80,  # LeRobot's metaworld env config's (MetaWorld's frame_skip 5 of a 0.0025 s step)
        episode_length=400,  # LeRobot 0.4's metaworld config's (MetaWorld's own limit is 500)
        demo_length=400,
        state_size=METAWORLD_STATE_SIZE,
        action_size=4,
        env_state_size=METAWORLD_OBSERVATION_SIZE - METAWORLD_STATE_SIZE,
        cameras=("corner2",),
        stage_names=("running", "success"),
        table_columns={"Success": 1},
        # The expert's gripper command (its action's effort > 0 closes): in push, pick-place and
        # peg-insert-side the arm approaches the object open and moves it closed; the other MT10 experts
        # command one of the two throughout.
        phase_names=METAWORLD_PHASES,
        instruction=METAWORLD_INSTRUCTIONS[env_name],
        state_names=("eef.x", "eef.y", "eef.z", "gripper.opening"),
    )


TASKS: dict[str, TaskSpec] = {
    spec.name: spec
    for spec in (
        TaskSpec(
            name="transfer_cube",
            env_type="aloha_fast",
            gym_id="AlohaTransferCube-v0",
            fps=50,
            episode_length=400,
            demo_length=400,
            state_size=14,
            action_size=14,
            env_state_size=7,
            cameras=ALOHA_CAMERAS,
            # gym-aloha's TransferCubeTask rewards: 1 touch, 2 lift, 3 attempted transfer, 4 success.
            stage_names=("approach", "touch", "lift", "transfer", "success"),
            table_columns={"Touch": 1, "Lift": 2, "Transfer": 4},
            phase_names=("approach", "grasp", "lift-transport", "handoff", "release"),
            instruction="Pick up the red cube with the right arm and hand it over to the left arm.",
        ),
        TaskSpec(
            name="insertion",
            env_type="aloha_fast",
            gym_id="AlohaInsertion-v0",
            fps=50,
            episode_length=400,
            demo_length=500,
            state_size=14,
            action_size=14,
            env_state_size=14,
            cameras=ALOHA_CAMERAS,
            # gym-aloha's InsertionTask rewards: 1 touch both, 2 grasp both, 3 peg touches socket, 4 inserted.
            stage_names=("approach", "touch_both", "grasp_both", "peg_touches_socket", "inserted"),
            table_columns={"Grasp": 2, "Contact": 3, "Insert": 4},
            phase_names=("approach", "grasp", "transport", "align", "insert"),
            instruction="Pick up the peg and the socket and insert the peg into the socket in mid-air.",
        ),
        TaskSpec(
            name="franka_kitchen",
            env_type="franka_kitchen",
            gym_id="FrankaKitchen-v1",
            # The simulation steps 0.08 s (12.5 Hz); LeRobot's fps is an integer, the env's render_fps is 12.
            fps=12,
            episode_length=280,
            demo_length=280,
            state_size=9,  # 7 arm joints + 2 finger joints
            action_size=9,  # their velocities, in [-1, 1]
            env_state_size=21,  # the joint positions of the kitchen's objects (kettle: position + quaternion)
            cameras=KITCHEN_CAMERAS,
            # The env's reward is the number of the episode's subtasks completed so far: stage k = k subtasks.
            stage_names=("none", "one", "two", "three", "four"),
            table_columns={"p1": 1, "p2": 2, "p3": 3, "p4": 4},
            phase_names=KITCHEN_COMPLETE_TASKS,
            instruction=KITCHEN_INSTRUCTIONS[KITCHEN_COMPLETE_TASKS],
        ),
        # The paper's Table 2 tasks; episode lengths from its Table 9.
        _robomimic_task(
            "tool_hang",
            "ToolHang",
            700,
            1,
            44,
            ("assemble_frame", "hang_tool"),
            "Insert the hook into the base to assemble the frame, then hang the wrench on the hook.",
        ),
        _robomimic_task(
            "transport",
            "TwoArmTransport",
            600,
            2,
            41,
            ("lift", "hand_over", "place"),
            "Take the hammer out of the box, hand it to the other arm and put it in the target bin, "
            "throwing the trash into the trash bin.",
        ),
        # Cheap robomimic tasks for smoke tests (robomimic evaluates their ph policies at 400 steps).
        _robomimic_task("lift", "Lift", 400, 1, 10, ("grasp", "lift"), "Lift the cube."),
        _robomimic_task(
            "can", "PickPlaceCan", 400, 1, 14, ("grasp", "place"), "Pick up the can and place it in its bin."
        ),
        _robomimic_task(
            "square",
            "NutAssemblySquare",
            400,
            1,
            14,
            ("grasp", "insert"),
            "Pick up the square nut and fit it onto the square peg.",
        ),
        *(_metaworld_task(env_name) for env_name in METAWORLD_TASKS),
        # The paper's real UFactory Lite 6 tasks (section 5, Tables 4-5): no simulator (`env_type` is the
        # robot); the operator marks the stage each trial reached (`lerobot_meat.evaluation.trials`).
        *(
            TaskSpec(
                name=name,
                env_type="lite6_real",
                gym_id=f"{name.title().replace('_', '')}-real",
                fps=20,
                episode_length=400,
                demo_length=400,
                state_size=7,
                action_size=7,
                env_state_size=0,
                cameras=("side", "front"),
                stage_names=stages,
                table_columns=columns,
                phase_names=stages[1:],  # the operator marks stages, not phases: one per stage
                instruction=instruction,
            )
            for name, stages, columns, instruction in (
                (
                    "lite6_chopsticks",
                    ("start", "locate_1", "lift_1", "put_1", "locate_2", "lift_2", "put_2"),
                    {
                        "1st Locate": 1,
                        "1st Lift": 2,
                        "1st Put": 3,
                        "2nd Locate": 4,
                        "2nd Lift": 5,
                        "2nd Put": 6,
                    },
                    "Pick up each chopstick and put it into the cup.",
                ),
                (
                    "lite6_plug_insertion",
                    ("start", "pick_up", "insertion"),
                    {"Pick Up": 1, "Insertion": 2},
                    "Pick up the plug and insert it into the socket.",
                ),
                (
                    "lite6_stack4",
                    ("start", "stack_2", "stack_3", "stack_4"),
                    {"Stack 2": 1, "Stack 3": 2, "Stack 4": 3},
                    "Stack the four blocks.",
                ),
                ("lite6_sort_pens", ("start", "sorted"), {"Pen": 1}, "Sort the pen into its holder."),
                (
                    "lite6_sort_chopsticks",
                    ("start", "sorted"),
                    {"Chopsticks": 1},
                    "Sort the chopsticks into their holder.",
                ),
            )
        ),
    )
}


def get_task(name: str) -> TaskSpec:
    """The registered task called `name`, or a ValueError that lists the registered ones."""
    if name not in TASKS:
        raise ValueError(f"task must be one of {sorted(TASKS)}, got {name!r}")
    return TASKS[name]


def task_for_gym_id(gym_id: str) -> TaskSpec:
    """The registered task whose gym id is `gym_id` ("AlohaTransferCube-v0"), or a ValueError."""
    for spec in TASKS.values():
        if spec.gym_id == gym_id:
            return spec
    raise ValueError(f"gym id must be one of {[spec.gym_id for spec in TASKS.values()]}, got {gym_id!r}")


def find_task(text: str | None) -> TaskSpec | None:
    """The registered task named by `text`: a task name or a gym id, with or without a namespace."""
    if not text:
        return None
    key = text.rsplit("/", 1)[-1]
    for spec in TASKS.values():
        if key in (spec.name, spec.gym_id):
            return spec
    return None
