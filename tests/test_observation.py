"""The observation spec: validation against a task, in the caller's own field names, and dataset features."""

import pytest

from lerobot_meat.observation import ENV_STATE_KEY, IMAGE_KEY_PREFIX, STATE_KEY, ObservationSpec
from lerobot_meat.tasks import TASKS

CUBE = TASKS["transfer_cube"]


@pytest.mark.parametrize(
    "spec, message",
    [
        (ObservationSpec(["wrist"]), "`env.cameras` entries must be in"),
        (ObservationSpec(["top", "top"]), "`env.cameras` lists a camera twice"),
        (ObservationSpec([]), "`env.cameras` is empty and `env.environment_state` is false"),
        (ObservationSpec(image_height=0), "`env.observation_height` must be an integer >= 1"),
        (ObservationSpec(image_width=True), "`env.image_width` must be an integer >= 1"),
    ],
)
def test_a_spec_that_does_not_fit_the_task_names_the_callers_field(spec, message):
    with pytest.raises(ValueError, match=message):
        spec.validate(CUBE, "env.", {"image_height": "observation_height"})


def test_a_valid_spec_passes_and_gives_the_dataset_features_it_observes():
    spec = ObservationSpec(["top", "angle"], image_height=24, image_width=32, environment_state=True)
    spec.validate(CUBE)
    features = spec.dataset_features(CUBE)
    assert set(features) == {STATE_KEY, ENV_STATE_KEY, IMAGE_KEY_PREFIX + "top", IMAGE_KEY_PREFIX + "angle"}
    assert features[IMAGE_KEY_PREFIX + "top"]["shape"] == (24, 32, 3) == spec.image_shape()
    assert features[STATE_KEY]["shape"] == (CUBE.state_size,)
    assert features[ENV_STATE_KEY]["shape"] == (CUBE.env_state_size,)
    state_only = ObservationSpec([], environment_state=True)
    state_only.validate(TASKS["insertion"])
    assert not any(key.startswith(IMAGE_KEY_PREFIX) for key in state_only.dataset_features(CUBE))
