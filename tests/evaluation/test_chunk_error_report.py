"""`lerobot_meat.evaluation.chunk_error_report` on synthetic results with a known difference, and the
`lerobot-meat-chunk-error` command (measure on a real checkpoint, compare, figures)."""

import json

import numpy as np
import pytest
import torch

from helpers import save_policy_checkpoint, tiny_config, write_tiny_dataset
from lerobot_meat import MEATPolicy
from lerobot_meat.evaluation.chunk_error import ChunkErrors
from lerobot_meat.evaluation.chunk_error_cli import main
from lerobot_meat.evaluation.chunk_error_report import compare, model_errors

CHUNK, EPISODES = 9, 30


def synthetic(seed: int, distal_offset: float, rng) -> ChunkErrors:
    """Errors of 1.0 (+ episode and seed noise) per target, plus `distal_offset` on the distal third."""
    counts = np.full((EPISODES, CHUNK), 20.0)
    per_target = 1.0 + rng.normal(0, 0.05, size=(EPISODES, 1)) + rng.normal(0, 0.02)
    per_target = np.repeat(per_target, CHUNK, axis=1)
    per_target[:, 6:] += distal_offset
    return ChunkErrors(f"ckpt{seed}", "x", CHUNK, list(range(EPISODES)), per_target * counts, counts)


def test_intervals_find_a_known_distal_difference_and_no_other():
    rng = np.random.default_rng(0)
    models = {
        "act": [synthetic(s, 0.0, rng) for s in range(4)],
        "meat": [synthetic(s, -0.1, rng) for s in range(4)],  # better on the distal third only
    }
    by_region = {d.region: d for d in compare(models, "meat", "act", n_boot=2000)}
    distal = by_region["distal"]
    assert distal.ci_low < -0.1 < distal.ci_high and distal.ci_high < 0  # resolved, and covers the truth
    assert by_region["near"].ci_low < 0 < by_region["near"].ci_high  # no difference there
    assert distal.n_seeds == (4, 4) and distal.n_episodes == EPISODES
    assert model_errors("meat", models["meat"]).mean["distal"] == pytest.approx(
        np.mean([m.by_third()["distal"] for m in models["meat"]])
    )


def test_models_measured_on_other_episodes_are_refused():
    rng = np.random.default_rng(1)
    other = synthetic(0, 0.0, rng)
    other.episodes = [e + 100 for e in other.episodes]
    with pytest.raises(ValueError, match="other held-out episodes"):
        compare({"act": [synthetic(0, 0.0, rng)], "meat": [other]}, "meat", "act")


def test_the_command_measures_compares_and_draws(tmp_path, capsys, assert_png):
    dataset = write_tiny_dataset(tmp_path / "data", n_episodes=2, episode_length=12)
    files = {}
    for name, seed in (("act", 0), ("act", 1), ("meat", 2), ("meat", 3)):
        torch.manual_seed(seed)
        run = tmp_path / f"{name}{seed}"
        path = save_policy_checkpoint(MEATPolicy(tiny_config()), dataset, run / "pretrained_model")
        # Into the checkpoint's run folder, as the harness measures: the file beside the checkpoint.
        flags = [
            f"--policy.path={path}",
            f"--dataset.root={dataset}",
            f"--output_dir={run}",
            "--batch_size=7",
        ]
        assert main(["measure", *flags]) == 0
        files.setdefault(name, []).append(str(run / "chunk_error.json"))
    assert "held-out L1" in capsys.readouterr().out
    models = "--models={" + ", ".join(f"{k}: [{', '.join(v)}]" for k, v in files.items()) + "}"
    assert main(["compare", "--baseline=act", f"--output_dir={tmp_path / 'cmp'}", models]) == 0
    text = capsys.readouterr().out
    assert "| meat | act | distal |" in text
    summary = json.loads((tmp_path / "cmp" / "chunk_error.json").read_text())
    assert summary["models"]["meat"]["n_seeds"] == 2 and len(summary["differences"]) == 4
    assert_png(tmp_path / "cmp" / "chunk_error_by_position.png")
    assert_png(tmp_path / "cmp" / "decoder_usage_meat.png")
    # Bad input: one error line naming what is wrong, exit status 2.
    out, act0, checkpoint = (
        f"--output_dir={tmp_path / 'x'}",
        files["act"][0],
        tmp_path / "act0" / "pretrained_model",
    )
    measure, data, ckpt = ["measure", out], f"--dataset.root={dataset}", f"--policy.path={checkpoint}"
    compare = ["compare", "--baseline=act", out]
    bad = {
        "--baseline=dense is not one of the models ['act']": [
            "compare", "--baseline=dense", out, f"--models={{act: [{act0}]}}"
        ],
        "--models: Failed when parsing value='act=": [*compare, f"--models=act={act0}"],
        "--models maps each model to its chunk-error files": [*compare, "--models={act: []}"],
        f"not found: ['{tmp_path / 'no.json'}']": [*compare, f"--models={{act: [{tmp_path / 'no.json'}]}}"],
        "holds no LeRobotDataset": [*measure, ckpt, f"--dataset.root={tmp_path}"],
        "no such checkpoint directory": [*measure, f"--policy.path={tmp_path / 'no'}", data],
        "--policy.path is required": [*measure, data],
        "--batch_size must be >= 1": [*measure, ckpt, data, "--batch_size=0"],
        # An output onto an input: the checkpoint, the dataset, or the folder of the compared files.
        f"--output_dir={checkpoint / 'chunk_error.json'} lies inside the input {checkpoint}": [
            "measure", f"--output_dir={checkpoint}", ckpt, data
        ],
        f"--output_dir={dataset / 'chunk_error.json'} lies inside the input {dataset}": [
            "measure", f"--output_dir={dataset}", ckpt, data
        ],
        f"--output_dir={tmp_path} contains the input": [
            "compare", "--baseline=act", f"--output_dir={tmp_path}", f"--models={{act: [{act0}]}}"
        ],
    }  # fmt: skip
    for expected, argv in bad.items():
        assert main(argv) == 2, expected
        err = capsys.readouterr().err
        assert expected in err and err.count("\n") == 1, (expected, err)
    assert not (tmp_path / "x").exists()  # nothing written on bad input
    assert not (dataset / "chunk_error.json").exists() and not (checkpoint / "chunk_error.json").exists()
    assert (checkpoint / "model.safetensors").is_file()


def test_ctrl_c_while_measuring_is_one_line_and_exit_130(tmp_path, capsys, monkeypatch):
    from lerobot_meat.evaluation import chunk_error

    dataset = write_tiny_dataset(tmp_path / "data", n_episodes=1, episode_length=12)
    path = save_policy_checkpoint(MEATPolicy(tiny_config()), dataset, tmp_path / "meat")

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(chunk_error, "measure_chunk_errors", interrupted)
    out = tmp_path / "out"
    flags = [f"--policy.path={path}", f"--dataset.root={dataset}", f"--output_dir={out}"]
    assert main(["measure", *flags]) == 130
    assert capsys.readouterr().err.strip().splitlines()[-1] == (
        "lerobot-meat-chunk-error measure: interrupted; nothing was written"
    )
    assert not out.exists()


def test_errors_by_phase_are_averaged_over_seeds_and_tabled():
    from lerobot_meat.evaluation.chunk_error_report import to_markdown

    def run(scale: float) -> ChunkErrors:
        counts = [[2.0, 2.0, 2.0]]
        return ChunkErrors(
            "c", "meat", 3, [0], [[2 * scale] * 3], counts, phase_names=["reach", "lift"],
            phase_sums=[[scale, scale, scale], [0.0, 0.0, 0.0]], phase_counts=[[1, 1, 1], [0, 0, 0]],
        )  # fmt: skip

    row = model_errors("meat", [run(1.0), run(3.0)])
    assert row.phase_mean == {"reach": {"near": 2.0, "middle": 2.0, "distal": 2.0, "all": 2.0}}  # no lift
    assert "| meat | 2.0000 / 2.0000 |" in to_markdown([row], [])
