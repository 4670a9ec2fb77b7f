"""`lerobot-meat-scripted` (`lerobot_meat.datasets.scripted.cli`): a bad argument names its flag; the Kitchen
subtask sets."""

import pytest

from lerobot_meat.command_line import CommandError
from lerobot_meat.datasets.scripted import cli
from lerobot_meat.tasks import KITCHEN_COMPLETE_TASKS, KITCHEN_PARTIAL_TASKS


def recording(argv: list[str]):
    """The recorder's config of a command line, as the command builds it before recording."""
    return cli.recording_config(cli.COMMAND.parse(argv))


@pytest.mark.parametrize(
    ("flags", "message"),
    [
        (["--task=transfer_cube", "--cameras=[wrist]"], "`--cameras` entries must be in"),
        (["--task=transfer_cube", "--image_height=0"], "`--image_height` must be an integer >= 1"),
        (["--task=transfer_cube", "--cameras=[]"], "`--cameras` is empty and `--environment_state` is false"),
        (["--task=transfer_cube", "--dataset.num_episodes=0"], "--dataset.num_episodes must be >= 1, got 0"),
        (["--task=transfer_cube", "--episode_length=0"], "--episode_length must be >= 1, got 0"),
        (["--task=stack_cups"], "--task must be one of ['insertion', "),
        (["--task=transfer_cube", "--cameras=top"], "--cameras"),  # a list is given in brackets
        (["--task=transfer_cube", "--no-shadows"], "unrecognized arguments"),  # old spellings are gone
    ],
)
def test_bad_arguments_name_the_flag(tmp_path, capsys, flags, message):
    assert cli.main([*flags, f"--dataset.root={tmp_path / 'x'}"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("lerobot-meat-scripted: error: ") and message in err and err.count("\n") == 1, err
    assert not (tmp_path / "x").exists()


def test_the_dataset_root_is_required(capsys):
    assert cli.main(["--task=transfer_cube"]) == 2
    assert "--dataset.root is required" in capsys.readouterr().err


def test_the_flags_reach_the_recorder(tmp_path):
    cfg = recording(["--task=transfer_cube", f"--dataset.root={tmp_path / 'x'}", "--dataset.num_episodes=3",
                     "--cameras=[top,angle]", "--image_height=24", "--image_width=32", "--shadows=false",
                     "--environment_state=true", "--seed=7", "--only_success=true"])  # fmt: skip
    observation = cfg.observation
    assert (observation.cameras, observation.image_height, observation.image_width) == (
        ["top", "angle"],
        24,
        32,
    )
    assert observation.environment_state and not observation.shadows
    assert (cfg.num_episodes, cfg.seed, cfg.only_success, cfg.repo_id) == (3, 7, True, "local/x")
    default = recording(["--task=transfer_cube", f"--dataset.root={tmp_path / 'y'}"])
    assert (
        default.observation.cameras == ["top"] and default.observation.shadows and default.num_episodes == 50
    )


@pytest.mark.parametrize(
    ("flags", "tasks"),
    [
        ([], KITCHEN_COMPLETE_TASKS),
        (["--subtasks=complete"], KITCHEN_COMPLETE_TASKS),
        (["--subtasks=partial"], KITCHEN_PARTIAL_TASKS),
        (["--subtasks=[slide cabinet, light switch]"], ("slide cabinet", "light switch")),
    ],
)
def test_kitchen_subtasks_are_a_named_set_or_a_list(tmp_path, flags, tasks):
    cfg = recording(["--task=franka_kitchen", f"--dataset.root={tmp_path / 'x'}", *flags])
    assert cfg.tasks == tasks
    assert cfg.observation.cameras == [] and cfg.observation.environment_state  # state only, always poses


@pytest.mark.parametrize(
    ("task", "subtasks", "message"),
    [
        ("franka_kitchen", "[mixed]", "--subtasks must be distinct subtasks from"),
        ("franka_kitchen", "[microwave,top burner]", "'top burner'"),
        ("franka_kitchen", "microwave,kettle", "--subtasks must be one of ['complete', 'partial'] or a list"),
        ("transfer_cube", "partial", "--subtasks goes with --task=franka_kitchen only"),
    ],
)
def test_bad_subtasks_name_the_flag(tmp_path, task, subtasks, message):
    with pytest.raises(CommandError, match="--subtasks") as error:
        recording([f"--task={task}", f"--dataset.root={tmp_path / 'x'}", f"--subtasks={subtasks}"])
    assert message in str(error.value)
