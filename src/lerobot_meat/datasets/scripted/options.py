"""The option checks that every scripted recorder's config shares (light: no simulator import)."""

from lerobot_meat.outputs import DATASET, check_destination


def check_recording_options(config) -> None:
    """The checks every scripted recording's config makes, naming lerobot-meat-scripted's flags; fills in
    the default repo id. `config` has the task's `spec`, `observation`, `root`, `num_episodes`,
    `episode_length`, `overwrite` and `repo_id`."""
    config.observation.validate(config.spec, "--")  # the spec's field names are the command's flags
    if config.num_episodes < 1:
        raise ValueError(f"--dataset.num_episodes must be >= 1, got {config.num_episodes}")
    if config.episode_length is not None and config.episode_length < 1:
        raise ValueError(f"--episode_length must be >= 1, got {config.episode_length}")
    check_destination(config.root, DATASET, config.overwrite)
    if config.repo_id is None:
        config.repo_id = f"local/{config.root.name}"
