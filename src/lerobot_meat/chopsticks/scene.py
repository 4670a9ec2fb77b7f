"""The paper's Chopsticks scene on the simulated Lite 6: two thin rods at random in a box area, a cup.

The scene is composed onto the arm model (`mjcf.scene_xml`) as `SceneObject`s; the arm is untouched. The
rods are square in section (a chopstick's shape; a flat face does not roll away from the fingers); the cup
is a ring of wall boxes on a floor. `ChopsticksLayout` is one placement drawn from a seed;
`ChopsticksScene` places it in a `Lite6Sim` and reads back what stage detection needs (`SceneState`).

Physics that makes a grasp hold (set on the compiled model, this scene only): elliptic friction cones with a
higher `impratio`, torsional friction on the rods (`condim=4`) so a rod held at its middle does not spin
between the fingers when the wrist turns, stiffer finger servos (`FINGER_KP`) and a finer time step
(`TIMESTEP`).
"""

from dataclasses import dataclass

import numpy as np

from lerobot_meat.robots.lite6.mjcf import TABLE_HEIGHT, SceneObject

ROD_HALF_LENGTH = 0.1
ROD_HALF_WIDTH = 0.005
ROD_MASS = 0.03
ROD_NAMES = ("rod_1", "rod_2")
# Where the rods may lie (world x, y ranges, metres) and how much their axis may turn from world x (radians).
BOX_AREA = ((0.22, 0.34), (0.02, 0.2))
MAX_YAW = np.deg2rad(35)
# The two rods' axes stay at least this far apart, so the fingers can close on one without the other.
MIN_ROD_GAP = 0.05
CUP_POS = (0.3, -0.17)
CUP_INNER_RADIUS = 0.05
CUP_HEIGHT = 0.1
CUP_WALL = 0.006
CUP_SEGMENTS = 16
# Stiffer finger servos in this scene: a finger stopped by a 1 cm rod squeezes with kp x the distance it
# is short of fully closed; the arm model's kp gives too weak a squeeze to carry and turn a rod.
FINGER_KP = 1000.0
# A finer physics step than the arm model's: with the arm's step a squeezed rod creeps out of the fingers.
TIMESTEP = 0.0005


@dataclass(frozen=True)
class ChopsticksLayout:
    """One placement: per rod its centre (x, y) on the table and its yaw (rad) about world z."""

    centers: tuple[tuple[float, float], tuple[float, float]]
    yaws: tuple[float, float]

    @staticmethod
    def sample(seed: int) -> "ChopsticksLayout":
        """A layout drawn from `seed`: both rods inside `BOX_AREA`, at least `MIN_ROD_GAP` apart."""
        rng = np.random.default_rng(seed)
        (x0, x1), (y0, y1) = BOX_AREA
        while True:
            centers = rng.uniform((x0, y0), (x1, y1), size=(2, 2))
            yaws = rng.uniform(-MAX_YAW, MAX_YAW, size=2)
            if _segment_distance(centers, yaws) >= MIN_ROD_GAP:
                return ChopsticksLayout(
                    centers=tuple(tuple(float(v) for v in c) for c in centers), yaws=tuple(map(float, yaws))
                )

    def qpos(self) -> list[float]:
        """Both rods' free-joint qpos (position + quaternion wxyz), resting on the table."""
        values = []
        for (x, y), yaw in zip(self.centers, self.yaws, strict=True):
            values += [x, y, TABLE_HEIGHT + ROD_HALF_WIDTH, np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)]
        return values


def _segment_distance(centers: np.ndarray, yaws: np.ndarray, samples: int = 21) -> float:
    """The smallest distance between the two rods' axes in the table plane (sampled along both)."""
    s = np.linspace(-ROD_HALF_LENGTH, ROD_HALF_LENGTH, samples)
    points = [
        c + s[:, None] * np.array([np.cos(yaw), np.sin(yaw)]) for c, yaw in zip(centers, yaws, strict=True)
    ]
    return float(np.linalg.norm(points[0][:, None] - points[1][None], axis=-1).min())


def scene_objects() -> list[SceneObject]:
    """The rods (free bodies) and the cup (fixed), as MJCF for `mjcf.scene_xml`; the box area is drawn."""
    rods = "".join(
        f"""
    <body name="{name}" pos="0 0 {TABLE_HEIGHT + ROD_HALF_WIDTH}">
      <freejoint name="{name}"/>
      <geom name="{name}" type="box" size="{ROD_HALF_LENGTH} {ROD_HALF_WIDTH} {ROD_HALF_WIDTH}"
        mass="{ROD_MASS}" material="{name}" friction="1.5 0.05 0.001" condim="4" solref="0.01 1"
        solimp="0.95 0.99 0.001"/>
    </body>"""
        for name in ROD_NAMES
    )
    radius = CUP_INNER_RADIUS + CUP_WALL / 2
    half_width = np.pi * radius / CUP_SEGMENTS * 1.05  # a little overlap: no gaps between the wall boxes
    walls = "".join(
        f"""
      <geom type="box" size="{CUP_WALL / 2} {half_width:.4f} {CUP_HEIGHT / 2}" material="cup"
        pos="{radius * np.cos(a):.4f} {radius * np.sin(a):.4f} {CUP_HEIGHT / 2}" euler="0 0 {a:.4f}"/>"""
        for a in np.arange(CUP_SEGMENTS) * 2 * np.pi / CUP_SEGMENTS
    )
    (x0, x1), (y0, y1) = BOX_AREA
    area = (
        f'<geom name="box_area" type="box" contype="0" conaffinity="0" material="box_area" '
        f'pos="{(x0 + x1) / 2} {(y0 + y1) / 2} {TABLE_HEIGHT + 0.0005}" '
        f'size="{(x1 - x0) / 2 + ROD_HALF_LENGTH} {(y1 - y0) / 2 + 0.03} 0.0005"/>'
    )
    cup = f"""
    <body name="cup" pos="{CUP_POS[0]} {CUP_POS[1]} {TABLE_HEIGHT}">
      <geom name="cup_floor" type="cylinder" size="{radius + CUP_WALL / 2} 0.003" pos="0 0 0.003"
        material="cup"/>{walls}
    </body>
    {area}"""
    asset = """
    <material name="rod_1" rgba="0.85 0.2 0.15 1"/>
    <material name="rod_2" rgba="0.15 0.35 0.85 1"/>
    <material name="cup" rgba="0.95 0.95 0.85 1"/>
    <material name="box_area" rgba="0.45 0.34 0.24 1"/>"""
    return [SceneObject(body=rods, asset=asset), SceneObject(body=cup)]


@dataclass(frozen=True)
class SceneState:
    """What stage detection reads from the simulator at one instant (world frame, metres).

    Attributes:
        tcp: (3,) the gripper's tool centre point, between the fingertips.
        tcp_axes: (3, 3) its frame's axes as columns (x along the fingers' width, y the closing direction,
            z the approach direction).
        closure: The fingers' closure, 0 open .. 1 closed.
        rod_ends: (2, 2, 3) per rod the two end points of its axis.
        rod_in_fingers: (2,) per rod whether it touches both fingers.
        cup: (3,) the centre of the cup's floor top.
    """

    tcp: np.ndarray
    tcp_axes: np.ndarray
    closure: float
    rod_ends: np.ndarray
    rod_in_fingers: np.ndarray
    cup: np.ndarray

    def object_values(self) -> dict[str, float]:
        """The rods' axis end points as the follower's `scene_state` features (`object_state_keys` order)."""
        return dict(zip(object_state_keys(), self.rod_ends.ravel().tolist(), strict=True))


def object_state_keys() -> tuple[str, ...]:
    """Names of the rods' axis end points, `rod_1.end0_x.pos` .. `rod_2.end1_z.pos`, in `rod_ends` order.

    The `.pos` suffix is LeRobot's for position features: LeRobot 0.5+'s `lerobot-rollout` passes a robot's
    float observations to the policy only when they end in `.pos` or `.vel`.
    """
    return tuple(f"{rod}.end{end}_{axis}.pos" for rod in ROD_NAMES for end in (0, 1) for axis in "xyz")


class ChopsticksScene:
    """The Chopsticks objects in a `Lite6Sim`: place a layout, read the `SceneState`.

    Args:
        sim: A `Lite6Sim` built with `scene_objects()` and `home_object_qpos()`.
    """

    def __init__(self, sim):
        self.sim = sim
        model = sim.model
        model.opt.cone = sim.mujoco.mjtCone.mjCONE_ELLIPTIC
        model.opt.impratio = 10
        model.opt.timestep = TIMESTEP
        for finger in ("finger_left", "finger_right"):
            actuator = model.actuator(finger).id
            model.actuator_gainprm[actuator, 0] = FINGER_KP
            model.actuator_biasprm[actuator, 1] = -FINGER_KP
        self._rod_qpos = [model.joint(name).qposadr[0] for name in ROD_NAMES]
        self._rod_qvel = [model.joint(name).dofadr[0] for name in ROD_NAMES]
        self._rod_geoms = [model.geom(name).id for name in ROD_NAMES]
        self._finger_bodies = [model.body(name).id for name in ("finger_left", "finger_right")]
        self.layout: ChopsticksLayout | None = None

    def place(self, layout: ChopsticksLayout) -> None:
        """Reset the arm to home and put the rods where `layout` says, at rest."""
        self.sim.reset()
        data = self.sim.data
        for index, adr in enumerate(self._rod_qpos):
            data.qpos[adr : adr + 7] = layout.qpos()[7 * index : 7 * index + 7]
            data.qvel[self._rod_qvel[index] : self._rod_qvel[index] + 6] = 0.0
        self.sim.mujoco.mj_forward(self.sim.model, data)
        self.layout = layout

    def state(self) -> SceneState:
        data = self.sim.data
        ends = []
        for geom in self._rod_geoms:
            axis = data.geom_xmat[geom].reshape(3, 3)[:, 0] * ROD_HALF_LENGTH
            ends.append([data.geom_xpos[geom] - axis, data.geom_xpos[geom] + axis])
        touching = np.zeros((len(ROD_NAMES), len(self._finger_bodies)), dtype=bool)
        for contact in data.contact[: data.ncon]:
            for rod, geom in enumerate(self._rod_geoms):
                if geom in (contact.geom1, contact.geom2):
                    other = contact.geom2 if contact.geom1 == geom else contact.geom1
                    body = self.sim.model.geom_bodyid[other]
                    if body in self._finger_bodies:
                        touching[rod, self._finger_bodies.index(body)] = True
        cup = np.array([CUP_POS[0], CUP_POS[1], TABLE_HEIGHT + 0.006])
        return SceneState(
            tcp=data.site("tcp").xpos.copy(),
            tcp_axes=data.site("tcp").xmat.reshape(3, 3).copy(),
            closure=self.sim.finger_closure(),
            rod_ends=np.asarray(ends),
            rod_in_fingers=touching.all(axis=1),
            cup=cup,
        )


def home_object_qpos() -> list[float]:
    """The rods' qpos in the model's `home` keyframe (seed 0's layout; `place` sets the real one)."""
    return ChopsticksLayout.sample(0).qpos()


def make_sim(image_sizes: dict[str, tuple[int, int]] | None = None, max_catch_up_s: float = 0.25):
    """A `Lite6Sim` with the Chopsticks objects, and its `ChopsticksScene`."""
    from lerobot_meat.robots.lite6.sim import Lite6Sim  # noqa: PLC0415 - MuJoCo on use

    sim = Lite6Sim(
        scene=True,
        image_sizes=image_sizes,
        objects=scene_objects(),
        object_qpos=home_object_qpos(),
        max_catch_up_s=max_catch_up_s,
    )
    return sim, ChopsticksScene(sim)
