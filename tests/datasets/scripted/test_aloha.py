"""`lerobot_meat.datasets.scripted.aloha` and `aloha_episode`: the scripted ALOHA policies succeed and their
joint trajectories replay exactly, their phases come in order, and the episode length is configurable."""

import numpy as np
import pytest

from lerobot_meat.datasets.scripted.aloha import TransferCubeScript
from lerobot_meat.datasets.scripted.aloha_episode import run_scripted_episode
from lerobot_meat.envs.aloha_fast import AlohaFastEnv
from lerobot_meat.tasks import TASKS


def replay_rewards(task: str, episode) -> np.ndarray:
    """Replay a scripted joint trajectory in gym-aloha's joint-space task (no cameras: physics only)."""
    env = AlohaFastEnv(task, cameras=(), environment_state=True)
    env.reset(seed=episode.seed)
    return np.array([env.step(action)[1] for action in episode.joint_actions])


@pytest.mark.parametrize("task", ["transfer_cube", "insertion"])
@pytest.mark.parametrize("seed", [0, 7, 23])
def test_scripts_succeed_and_their_joint_trajectories_replay(task, seed):
    episode = run_scripted_episode(task, seed)
    assert episode.joint_actions.shape == (TASKS[task].demo_length, 14)
    assert episode.success, f"{task} seed {seed}: scripted rollout reached only stage {episode.rewards.max()}"
    np.testing.assert_array_equal(
        replay_rewards(task, episode), episode.rewards
    )  # the recorded replay is exact


def test_phases_follow_the_script_in_order():
    episode = run_scripted_episode("transfer_cube", 0)
    names = TransferCubeScript().phase_names
    indices = [names.index(phase) for phase in episode.phases]
    assert indices == sorted(indices) and set(indices) == set(range(len(names)))


def test_episode_length_is_configurable():
    episode = run_scripted_episode("insertion", 0, episode_length=120)
    assert episode.joint_actions.shape == (120, 14) and len(episode.phases) == 120
    assert episode.phases[0] == "approach" and episode.phases[-1] == "insert"
    with pytest.raises(ValueError, match="task must be one of"):
        run_scripted_episode("stacking", 0)
