"""A recorded episode's first frame is exactly what `lerobot-eval` hands the policy after resetting the env
with that episode's seed: nothing between recording and evaluation (the env config's features, LeRobot's
`make_env` and its observation preprocessing) changes an observation. Checked on the state-only envs whose
reset draws something from the seed: Franka Kitchen's observation noise, MetaWorld's layout."""

import json

import numpy as np
import torch
from lerobot.datasets.lerobot_dataset import LeRobotDataset
from lerobot.envs import utils as env_utils
from lerobot.envs.factory import make_env, make_env_pre_post_processors

from lerobot_meat.compat import only_vector_env
from lerobot_meat.datasets.scripted.kitchen_recorder import KitchenRecordingConfig, record_kitchen_dataset
from lerobot_meat.datasets.scripted.metaworld_recorder import (
    MetaworldRecordingConfig,
    record_metaworld_dataset,
)
from lerobot_meat.envs.configs import FrankaKitchenEnvConfig, MetaworldStateEnvConfig

KEYS = ("observation.state", "observation.environment_state")


def evaluated_observation(env_cfg, seed: int) -> dict[str, torch.Tensor]:
    """The first observation of an episode as `lerobot-eval` builds it: LeRobot's env factory, a seeded
    reset of the vector env, the preparation `lerobot-eval` picks (0.7's vector envs return the policy's
    keys, which it only turns into tensors; 0.4's return the env's keys, which it maps), then the env's own
    preprocessor (an identity for the lab's envs, applied for when that changes)."""
    env = only_vector_env(make_env(env_cfg, n_envs=1))
    try:
        observation, _ = env.reset(seed=[seed])
        canonical = env.metadata.get("canonical_observations", False)
        prepare = env_utils.prepare_canonical_observation if canonical else env_utils.preprocess_observation
        env_preprocessor, _ = make_env_pre_post_processors(env_cfg, None)
        return env_preprocessor(prepare(observation))
    finally:
        env.close()


def first_frame(root, repo_id: str) -> dict[str, torch.Tensor]:
    return LeRobotDataset(repo_id, root=root)[0]


def assert_same_observation(evaluated: dict, recorded: dict) -> None:
    for key in KEYS:
        seen, stored = evaluated[key][0], recorded[key]
        assert seen.dtype == stored.dtype == torch.float32, key
        difference = (seen - stored).abs().max().item()
        assert torch.equal(seen, stored), f"{key}: max |evaluated - recorded| = {difference}"


def test_a_kitchen_episode_starts_as_lerobot_eval_shows_it(tmp_path):
    root, seed = tmp_path / "kitchen", 7
    record_kitchen_dataset(
        KitchenRecordingConfig(root, num_episodes=1, seed=seed, episode_length=5, repo_id="local/kitchen")
    )
    assert json.loads((root / "scripted_summary.json").read_text())["episodes"][0]["seed"] == seed
    recorded = first_frame(root, "local/kitchen")
    assert_same_observation(evaluated_observation(FrankaKitchenEnvConfig(), seed), recorded)
    # The check can tell: another seed draws other observation noise.
    other = evaluated_observation(FrankaKitchenEnvConfig(), seed + 1)["observation.state"][0]
    assert not np.allclose(other.numpy(), recorded["observation.state"].numpy())


def test_a_metaworld_episode_starts_as_lerobot_eval_shows_it(tmp_path):
    root = tmp_path / "push"
    summary = record_metaworld_dataset(
        MetaworldRecordingConfig(
            ("metaworld_push",), root, num_episodes=1, task_code=True, seed=3, repo_id="local/push"
        )
    )
    seed = next(a["seed"] for a in summary["per_task"]["metaworld_push"]["attempts"] if a["success"])
    recorded = first_frame(root, "local/push")
    env_cfg = MetaworldStateEnvConfig(task="metaworld-push-v3", task_code=True)
    assert_same_observation(evaluated_observation(env_cfg, seed), recorded)
    other = evaluated_observation(env_cfg, seed + 100)["observation.environment_state"][0]
    assert not torch.equal(other, recorded["observation.environment_state"])  # another layout
