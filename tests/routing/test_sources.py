"""`lerobot_meat.routing.sources`: which dataset column holds the phase, its phase names, and the stage after
each env step (the env's info["reward_stage"], else the reward)."""

import numpy as np
import pytest

PHASES = ["approach", "grasp", "lift"]


def test_phase_sources_dataset_column_env_info_and_reward():
    from lerobot_meat.routing.sources import _stages, find_phase_column, phase_names_of

    features = {"observation.state": {}, "reward_stage": {"names": None}, "phase_index": {"names": PHASES}}
    assert find_phase_column(features) == "phase_index"  # a named phase wins over the reward stage
    assert find_phase_column({"observation.state": {}, "reward_stage": {}}) == "reward_stage"
    assert find_phase_column({"observation.state": {}}) is None
    assert phase_names_of(features["phase_index"], "phase_index") == PHASES
    assert phase_names_of({"names": ["phase"]}, "phase") is None  # one name names the dimension, not phases
    with pytest.raises(ValueError, match="no column"):
        find_phase_column(features, "stage")
    # The stage after each step: the env's info["reward_stage"] when given (vector envs hold arrays), else
    # the reward itself (gym-aloha's reward is the stage).
    infos = [{"reward_stage": np.array([1])}, {}, {"reward_stage": np.array([3]), "_reward_stage": [True]}]
    np.testing.assert_array_equal(_stages(np.array([0.0, 2.0, 0.0, 4.0]), infos), [1, 2, 3, 4])
