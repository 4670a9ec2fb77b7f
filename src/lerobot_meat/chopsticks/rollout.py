"""Roll the scripted Chopsticks demonstrator out on the simulated Lite 6 and score it with Table 4's stages.

Deterministic: the physics advances a fixed amount per control tick (not to the wall clock), and every joint
target passes the follower's per-step clip, as on the `lerobot-record` path. Each episode is one trial in the
real-trial log format (`evaluation.trials`), so Table 4 and Fig. 12's efforts print as for the real arm:

    lerobot-meat-chopsticks --episodes=50 --log=outputs/chopsticks/trials.jsonl
"""

import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from tqdm import tqdm

from lerobot_meat.chopsticks.scene import (
    CUP_HEIGHT,
    CUP_INNER_RADIUS,
    ChopsticksLayout,
    ChopsticksScene,
    make_sim,
)
from lerobot_meat.chopsticks.script import chopsticks_waypoints, trajectory
from lerobot_meat.chopsticks.stages import ChopsticksProgress, CupGeometry
from lerobot_meat.command_line import Command
from lerobot_meat.evaluation.trials import Trial, append_trial, efforts_markdown, table_markdown
from lerobot_meat.robots.lite6.kinematics import ToolKinematics
from lerobot_meat.robots.lite6.mjcf import TABLE_HEIGHT

TASK = "lite6_chopsticks"


def progress_tracker(scene: ChopsticksScene) -> ChopsticksProgress:
    cup = CupGeometry(floor=scene.state().cup, inner_radius=CUP_INNER_RADIUS, height=CUP_HEIGHT)
    return ChopsticksProgress(table_height=TABLE_HEIGHT, cup=cup)


@dataclass(frozen=True)
class RolloutResult:
    seed: int
    stage: int
    efforts: list[int]


def run_scripted(
    seed: int, fps: float = 20.0, max_relative_target: float = 0.1, settle_s: float = 1.0, sim_scene=None
) -> RolloutResult:
    """One scripted episode on layout `seed`; `settle_s` of holding at home after the script ends."""
    sim, scene = sim_scene or make_sim()
    scene.place(ChopsticksLayout.sample(seed))
    plan = trajectory(ToolKinematics(sim.mujoco, sim.model), chopsticks_waypoints(scene.state()), fps)
    plan = np.vstack([plan, np.repeat(plan[-1:], int(settle_s * fps), axis=0)])
    substeps = int(round(1.0 / fps / sim.model.opt.timestep))
    tracker = progress_tracker(scene)
    for row in plan:
        present = sim.joints()
        sim.set_joint_targets(np.clip(row[:6], present - max_relative_target, present + max_relative_target))
        sim.set_gripper(row[6] >= 0.5)
        for _ in range(substeps):
            sim.mujoco.mj_step(sim.model, sim.data)
        tracker.update(scene.state())
    return RolloutResult(seed=seed, stage=tracker.stage, efforts=tracker.final_efforts())


@dataclass
class ChopsticksConfig:
    episodes: int = 50  # episodes, on layouts 0..episodes-1
    log: Path | None = None  # append the trials to this JSONL log
    model: str = "scripted"  # the model name in the table

    def __post_init__(self) -> None:
        if self.episodes < 1:
            raise ValueError(f"--episodes must be at least 1, got {self.episodes}")


def score_demonstrator(config: ChopsticksConfig) -> None:
    trials = roll_out(config.episodes, config.log, config.model)
    print(table_markdown(trials, "table4"))
    print(efforts_markdown(trials, TASK))


def roll_out(episodes: int, log: Path | None, model: str) -> list[Trial]:
    """`episodes` scripted episodes on layouts 0.., each a trial (appended to `log` as it ends)."""
    sim_scene = make_sim()
    trials = []
    for layout in tqdm(range(episodes), desc="chopsticks"):
        result = run_scripted(layout, sim_scene=sim_scene)
        trial = Trial(task=TASK, model=model, stage=result.stage, seed=0, efforts=result.efforts)
        trials.append(trial)
        if log is not None:
            append_trial(log, trial)
    return trials


COMMAND = Command(
    prog="lerobot-meat-chopsticks",
    config_class=ChopsticksConfig,
    run=score_demonstrator,
    description=__doc__.split("\n")[0],
    exit_status="exit status: 0 when every episode ran and the tables printed, 2 for a bad flag (one line), "
    "130 on Ctrl-C (the trials logged so far stay in --log).",
    interrupted="interrupted; the trials logged so far stay in --log",
)


def main(argv: list[str] | None = None) -> int:
    return COMMAND.main(argv)


if __name__ == "__main__":
    sys.exit(main())
