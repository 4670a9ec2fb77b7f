"""`lerobot-meat-routing` (`lerobot_meat.routing.cli`): the env flags as lerobot-eval parses them, one clear
line for a bad --policy.path, and end to end as a subprocess (dataset replay with a second checkpoint to
compare, and a short gym-aloha rollout)."""

import json
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from helpers import save_policy_checkpoint, tiny_config, write_tiny_dataset
from lerobot_meat import MEATPolicy

PHASES = ["approach", "grasp", "lift"]


def test_env_flags_parse_into_the_env_types_config_as_lerobot_eval_parses_them():
    from lerobot_meat.command_line import CommandError
    from lerobot_meat.routing.cli import COMMAND

    default = COMMAND.parse(["--policy.path=p"])
    assert (default.source, default.env.type, default.env.task) == ("env", "aloha", "AlohaTransferCube-v0")
    other = COMMAND.parse(["--policy.path=p", "--env.type=aloha"]).env  # another type: its own default task
    assert (other.type, other.task) == ("aloha", "AlohaInsertion-v0")
    flags = [
        "--env.type=aloha_fast",
        "--env.cameras=[top,angle]",
        "--env.shadows=false",
        "--env.episode_length=9",
    ]
    cfg = COMMAND.parse(["--policy.path=p", *flags, "--env.episode_length=9", "--max_steps=5"]).env
    assert (cfg.type, cfg.task, cfg.cameras, cfg.shadows, cfg.episode_length) == (
        "aloha_fast", "AlohaTransferCube-v0", ["top", "angle"], False, 5
    )  # fmt: skip
    refused = {
        "--env.cameras entries must be in": [
            "--env.type=aloha_fast",
            "--env.cameras=[wrist]",
        ],  # the env's own
        "--env.type is required with other --env.* flags": ["--env.task=AlohaInsertion-v0"],
        "unrecognized arguments: --env.tsk": ["--env.type=aloha", "--env.tsk=AlohaInsertion-v0"],
        "--env.* flags apply to --source=env only": ["--dataset.root=d", "--env.type=aloha_fast"],
        "--source=dataset needs --dataset.root": ["--source=dataset"],
        "--dataset.video_backend must be one of": ["--dataset.root=d", "--dataset.video_backend=ffmpeg"],
        "--dataset.gripper_phases=true labels and names the phases by the grasp cycles": [
            "--dataset.root=d",
            "--dataset.gripper_phases=true",
            "--dataset.phase_column=phase_index",
        ],
    }
    for expected, argv in refused.items():
        with pytest.raises(CommandError, match=re.escape(expected)):
            COMMAND.parse(["--policy.path=p", *argv])
    with pytest.raises(CommandError, match=re.escape("--policy.path is required")):
        COMMAND.parse(["--dataset.root=d"])


@pytest.mark.parametrize("kind", ["missing", "no_config", "not_meat", "bad_hub_id", "truncated"])
def test_a_bad_policy_path_is_one_clear_line(kind, tmp_path, capsys):
    from lerobot_meat.routing.cli import main

    if kind == "missing":
        path, expected = tmp_path / "nope" / "pretrained_model", "no such checkpoint directory"
    elif kind == "no_config":
        path, expected = tmp_path / "empty", "has no config.json"
        path.mkdir()
    elif kind == "not_meat":
        path, expected = tmp_path / "act", "'act' checkpoint; expected a 'meat' checkpoint"
        from lerobot.configs.types import FeatureType, PolicyFeature
        from lerobot.policies.act.configuration_act import ACTConfig

        ACTConfig(
            input_features={"observation.state": PolicyFeature(FeatureType.STATE, (4,))},
            output_features={"action": PolicyFeature(FeatureType.ACTION, (4,))},
        ).save_pretrained(path)
    elif kind == "truncated":
        path = tmp_path / "meat"
        MEATPolicy(tiny_config()).save_pretrained(path)
        weights = path / "model.safetensors"
        weights.write_bytes(weights.read_bytes()[:1000])
        expected = f"{weights} cannot be read as safetensors weights"
    else:
        path, expected = "nobody/no-such-model", "cannot load a policy config"
    assert main([f"--policy.path={path}", "--source=env", f"--output_dir={tmp_path / 'out'}"]) == 2
    message = capsys.readouterr().err.strip()
    assert expected in message and "\n" not in message, message


# --- end to end ----------------------------------------------------------------------------------------
def write_phase_dataset(root: Path, n_episodes: int = 2, episode_length: int = 12) -> Path:
    """tests/helpers.py's tiny dataset plus a per-frame `phase_index` column with names."""
    return write_tiny_dataset(root, n_episodes, episode_length, phases=list(PHASES))


def save_checkpoint(dataset_root: Path, out: Path, seed: int, **overrides) -> Path:
    """A checkpoint dir laid out as lerobot-train saves `pretrained_model` (weights, config, processors)."""
    torch.manual_seed(seed)
    policy = MEATPolicy(tiny_config(n_encoder_layers=2, n_decoder_layers=2, n_action_steps=5, **overrides))
    return save_policy_checkpoint(policy, dataset_root, out, repo_id="local/phases")


@pytest.fixture(scope="module")
def checkpoints(tmp_path_factory):
    base = tmp_path_factory.mktemp("routing_cli")
    dataset = write_phase_dataset(base / "data")
    meat = save_checkpoint(dataset, base / "meat" / "pretrained_model", seed=0, load_balancing="aux_loss")
    aux_free = save_checkpoint(
        dataset, base / "auxfree" / "pretrained_model", seed=1, load_balancing="aux_free"
    )
    return dataset, meat, aux_free


def run_cli(args: list[str], cwd: Path) -> str:
    env = {**os.environ, "HF_HUB_OFFLINE": "1", "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}
    result = subprocess.run(
        [sys.executable, "-m", "lerobot_meat.routing.cli", *args, "--progress=false"],
        cwd=cwd,
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
    )
    output = result.stdout + result.stderr
    assert result.returncode == 0, output[-4000:]
    return result.stdout


@pytest.fixture(scope="session")
def assert_model_report(report_files, assert_png):
    def check(directory: Path, n_records: int) -> dict:
        for name in report_files.tables + report_files.other:
            assert (directory / name).stat().st_size > 0, name
        for stem in report_files.figures:
            assert_png(directory / f"{stem}.png")
            assert (directory / f"{stem}.csv").stat().st_size > 0, stem
            assert (directory / f"{stem}.json").stat().st_size > 0, stem
        result = json.loads((directory / "metrics.json").read_text())
        assert result["n_records"] == n_records
        assert sorted(result["layers"]) == ["decoder.0", "decoder.1", "encoder.0", "encoder.1"]
        return result

    return check


@pytest.mark.host_line
@pytest.mark.slow
def test_cli_dataset_replay_with_a_comparison(checkpoints, tmp_path, assert_model_report, assert_png):
    dataset, meat, aux_free = checkpoints
    out = tmp_path / "report"
    stdout = run_cli(
        [
            f"--policy.path={meat}",
            f"--compare={aux_free}",
            "--source=dataset",
            "--dataset.repo_id=local/phases",
            f"--dataset.root={dataset}",
            "--max_steps=10",
            "--batch_size=5",
            f"--output_dir={out}",
            "--hidden_samples=50",
        ],
        cwd=tmp_path,
    )
    assert "MEAT routing report (dataset)" in stdout and "MEAT:" in stdout and "Aux-free:" in stdout
    for label in ("meat", "aux-free"):
        result = assert_model_report(out / label, n_records=20)  # 2 episodes x the first 10 frames
        assert result["source"]["phase_column"] == "phase_index" and result["phase_names"] == PHASES
        assert result["mean"]["phase_nmi"] is not None
    assert [row["variant"] for row in json.loads((out / "table3.json").read_text())] == ["MEAT", "Aux-free"]
    assert_png(out / "fig6_gating_compare.png")
    assert (out / "report.md").stat().st_size > 0


def test_gripper_phases_label_every_replayed_frame_of_the_chosen_episodes(checkpoints, tmp_path):
    from lerobot_meat.routing import sources

    # Episode 0 grasps at frames 2-5, episode 1 at frames 4-6 and again from frame 9 on.
    closed = {0: range(2, 6), 1: [*range(4, 7), *range(9, 12)]}
    root = write_tiny_dataset(
        tmp_path / "gripper", n_episodes=2, episode_length=12, gripper=lambda e, t: float(t in closed[e])
    )
    loaded = sources.load_policy(str(checkpoints[1]))
    recorder, info = sources.replay_dataset(
        loaded,
        "local/tiny",
        root,
        episodes=[1],
        max_steps=10,
        batch_size=4,
        gripper_phases=True,
        progress_bar=False,
    )
    records = recorder.records()
    assert records.episode.tolist() == [1] * 10 and records.step.tolist() == list(range(10))
    assert records.phase.tolist() == [0, 0, 0, 0, 1, 1, 1, 2, 2, 3]
    assert records.phase_names == ["reach_1", "hold_1", "reach_2", "hold_2"]
    assert info["phase_source"] == "gripper cycles"
    with pytest.raises(sources.DatasetFlagError, match="leave out the phase column"):
        sources.replay_dataset(loaded, "local/tiny", root, gripper_phases=True, phase_column="phase_index")
    wide = write_tiny_dataset(
        tmp_path / "wide", n_episodes=1, episode_length=3, gripper=lambda e, t: 100.0 * t
    )
    with pytest.raises(sources.DatasetFlagError, match=r"in \[0, 1\].*got values in \[0, 200\]"):
        sources.replay_dataset(loaded, "local/tiny", wide, gripper_phases=True, progress_bar=False)


def test_gripper_phases_on_a_state_without_a_gripper_is_one_clear_line(checkpoints, tmp_path, capsys):
    from lerobot_meat.routing.cli import main

    dataset, meat, _ = checkpoints
    flags = [f"--policy.path={meat}", "--dataset.repo_id=local/phases", f"--dataset.root={dataset}",
             "--dataset.gripper_phases=true", f"--output_dir={tmp_path / 'out'}"]  # fmt: skip
    assert main(flags) == 2
    message = capsys.readouterr().err.strip()
    assert "'gripper.pos'" in message and "observation.state" in message and "\n" not in message, message
    assert not (tmp_path / "out").exists()  # refused before anything was written


@pytest.mark.parametrize("where", ["checkpoint", "inside_checkpoint", "dataset_parent"])
def test_an_output_dir_that_overlaps_an_input_is_refused_before_anything_runs(
    checkpoints, tmp_path, capsys, where
):
    """The report's folder must not be, contain or lie inside the checkpoint or the dataset it reads."""
    from lerobot_meat.routing.cli import main

    dataset, meat, _ = checkpoints
    output_dir = {"checkpoint": meat, "inside_checkpoint": meat / "routing", "dataset_parent": dataset.parent}
    before = sorted(path.name for path in meat.iterdir())
    flags = [f"--policy.path={meat}", "--dataset.repo_id=local/phases", f"--dataset.root={dataset}",
             f"--output_dir={output_dir[where]}", "--progress=false"]  # fmt: skip
    assert main(flags) == 2
    message = capsys.readouterr().err.strip()
    assert f"--output_dir={output_dir[where]}" in message and "the input" in message and "\n" not in message
    assert sorted(path.name for path in meat.iterdir()) == before


def test_ctrl_c_is_one_line_and_exit_130(checkpoints, tmp_path, capsys, monkeypatch):
    from lerobot_meat.routing import cli, sources

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(sources, "replay_dataset", interrupted)
    dataset, meat, _ = checkpoints
    flags = [f"--policy.path={meat}", "--dataset.repo_id=local/phases", f"--dataset.root={dataset}",
             f"--output_dir={tmp_path / 'out'}", "--progress=false"]  # fmt: skip
    assert cli.main(flags) == 130
    assert capsys.readouterr().err.strip() == (
        "lerobot-meat-routing: interrupted; --output_dir may hold part of a report"
    )


@pytest.mark.slow
def test_cli_short_sim_rollout(checkpoints, tmp_path, assert_model_report):
    _, meat, _ = checkpoints
    out = tmp_path / "report"
    stdout = run_cli(
        [
            f"--policy.path={meat}",
            "--source=env",
            "--env.type=aloha",
            "--env.task=AlohaTransferCube-v0",
            "--env.episode_length=10",
            "--episodes=1",
            f"--output_dir={out}",
        ],
        cwd=tmp_path,
    )
    assert "MEAT routing report (env)" in stdout
    result = assert_model_report(out, n_records=2)  # n_action_steps = 5: the model runs at steps 0 and 5
    assert result["source"]["max_rewards"] and len(result["source"]["successes"]) == 1
    rows = (out / "records.csv").read_text().splitlines()
    assert rows[1].split(",")[1:3] == ["0", "0"] and rows[2].split(",")[1:3] == ["0", "5"]


def test_episodes_are_a_count_or_a_list_of_dataset_episodes():
    from lerobot_meat.command_line import CommandError
    from lerobot_meat.routing.cli import COMMAND

    assert COMMAND.parse(["--policy.path=p", "--dataset.root=d", "--episodes=[0, 50]"]).episodes == [0, 50]
    assert COMMAND.parse(["--policy.path=p", "--dataset.root=d", "--episodes=3"]).episodes == 3
    for flags, refused in ((["--source=env", "--episodes=[0,1]"], "dataset episode indices"),
                           (["--dataset.root=d", "--episodes=[-1]"], "indices >= 0")):  # fmt: skip
        with pytest.raises(CommandError, match=refused):
            COMMAND.parse(["--policy.path=p", *flags])
