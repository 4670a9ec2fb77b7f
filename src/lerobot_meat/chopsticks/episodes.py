"""Chopsticks episodes of the simulated follower under `lerobot-record`: a layout per episode, a trial each.

LeRobot 0.4.4's `lerobot-record` tells a robot nothing about episodes: it runs a recording loop of
`--dataset.episode_time_s`, then (except after the last episode) a reset loop of `--dataset.reset_time_s`,
then saves the episode, each loop timing itself from just before its first `get_observation`. The follower
keeps the same schedule from the observations it is asked for: an episode starts at its first observation,
ends at the first observation `episode_time_s` after that one (which starts the reset, or the next episode
when `reset_time_s` is 0), and so on. Saving an episode only delays the next observation, so the schedule
stays in step however long saving takes; a loop cut short from the keyboard (right arrow, re-record) puts it
out of step.

Episode k gets the layout `ChopsticksLayout.sample(seed + k)`, the arm at home with the gripper open. While an
episode runs, every observation's `SceneState` goes through Table 4's stage detector; when it ends (or the
follower disconnects), the stage and efforts are logged and, with a log, appended as one trial in the
real-trial format (`evaluation.trials`), so `lerobot-meat-trials report --table=table4` prints Table 4.
"""

import logging
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from lerobot_meat.chopsticks.scene import CUP_HEIGHT, CUP_INNER_RADIUS, ChopsticksLayout, SceneState
from lerobot_meat.chopsticks.stages import ChopsticksProgress, CupGeometry
from lerobot_meat.evaluation.trials import Trial, append_trial
from lerobot_meat.robots.lite6.arm import HOME
from lerobot_meat.robots.lite6.mjcf import TABLE_HEIGHT

logger = logging.getLogger(__name__)

TASK = "lite6_chopsticks"


@dataclass(frozen=True)
class EpisodeResult:
    """What one episode reached: its index, layout seed, Table 4 stage (0..6) and Fig. 12 efforts."""

    episode: int
    layout_seed: int
    stage: int
    efforts: list[int]


class ChopsticksEpisodes:
    """The episode schedule of a simulated follower's Chopsticks scene, and its stage detection.

    Args:
        sim: The follower's `Lite6Sim` (built by `chopsticks.make_sim`).
        scene: Its `ChopsticksScene`.
        seed: The first episode's layout seed; episode k uses `seed + k`.
        episode_time_s: Must equal `--dataset.episode_time_s`; None: one layout while connected.
        reset_time_s: Must equal `--dataset.reset_time_s`.
        trial_log: A JSONL trial log to append one trial per episode to; None: only logged.
        model: The model name of the trials (the table's row).
        trial_seed: The trials' seed (a training seed: the table's mean ± std is over these).
        clock: Seconds, monotonic (tests pass a fake one).
    """

    def __init__(
        self,
        sim,
        scene,
        seed: int = 0,
        episode_time_s: float | None = None,
        reset_time_s: float = 0.0,
        trial_log: Path | None = None,
        model: str = "MEAT",
        trial_seed: int = 0,
        clock: Callable[[], float] = time.perf_counter,
    ):
        self.sim = sim
        self.scene = scene
        self.seed = seed
        self.episode_time_s = episode_time_s
        self.reset_time_s = reset_time_s
        self.trial_log = trial_log
        self.model = model
        self.trial_seed = trial_seed
        self.clock = clock
        self.episode = -1  # the index of the episode placed last; the scripted leader replans when it changes
        self.phase: str | None = None  # "episode" or "reset"
        self._phase_start = 0.0
        self._progress: ChopsticksProgress | None = None
        self.results: list[EpisodeResult] = []

    @property
    def layout_seed(self) -> int:
        return self.seed + self.episode

    def tick(self) -> bool:
        """Call before every observation: moves the schedule on; True when a new episode was just placed."""
        now = self.clock()
        if self.phase is None:
            return self._start_episode(now)
        elapsed = now - self._phase_start
        if self.phase == "episode" and self.episode_time_s is not None and elapsed >= self.episode_time_s:
            self.finish()
            if self.reset_time_s <= 0:
                return self._start_episode(now)
            self.phase, self._phase_start = "reset", now
        elif self.phase == "reset" and elapsed >= self.reset_time_s:
            return self._start_episode(now)
        return False

    def _start_episode(self, now: float) -> bool:
        self.episode += 1
        self.scene.place(ChopsticksLayout.sample(self.layout_seed))  # the arm at home, its clock restarted
        self.sim.set_joint_targets(np.asarray(HOME))
        self.sim.set_gripper(False)
        cup = CupGeometry(floor=self.scene.state().cup, inner_radius=CUP_INNER_RADIUS, height=CUP_HEIGHT)
        self._progress = ChopsticksProgress(table_height=TABLE_HEIGHT, cup=cup)
        self.phase, self._phase_start = "episode", now
        logger.info("chopsticks episode %d: layout seed %d", self.episode, self.layout_seed)
        return True

    def observe(self) -> SceneState:
        """Fold the scene's present state into the running episode's stage detection (after the physics);
        returns that state."""
        state = self.scene.state()
        if self.phase == "episode" and self._progress is not None:
            self._progress.update(state)
        return state

    def finish(self) -> EpisodeResult | None:
        """End the running episode (if any): log its stage and efforts, append its trial. Idempotent."""
        if self.phase != "episode" or self._progress is None:
            return None
        progress, self._progress = self._progress, None
        result = EpisodeResult(self.episode, self.layout_seed, progress.stage, progress.final_efforts())
        self.results.append(result)
        logger.info(
            "chopsticks episode %d (layout seed %d): stage %d, efforts %s",
            result.episode,
            result.layout_seed,
            result.stage,
            result.efforts,
        )
        if self.trial_log is not None:
            trial = Trial(TASK, self.model, result.stage, self.trial_seed, result.efforts)
            append_trial(Path(self.trial_log), trial)
        return result
