"""The routing recorder on a tiny MEAT model, the report files and figures, and `lerobot-meat-routing` end to
end (dataset replay with a second checkpoint to compare, and a short gym-aloha rollout)."""

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from lerobot.datasets.lerobot_dataset import LeRobotDatasetMetadata
from PIL import Image

from helpers import IMAGE_SHAPE, STATE_DIM, tiny_config, write_tiny_dataset
from lerobot_meat import MEATPolicy, make_meat_pre_post_processors
from lerobot_meat.routing import report
from lerobot_meat.routing.recorder import (
    LayerAggregate,
    RoutingRecorder,
    RoutingRecords,
    StepContext,
    _Reservoir,
    token_roles,
)

PHASES = ["approach", "grasp", "lift"]
FIGURES = ("fig6_gating", "fig7_timeline", "fig8_timeline_mean", "fig10_pca")
TABLES = ("metrics.json", "table3.md", "table3.csv", "table3.json", "layers.md", "layers.csv", "layers.json")
OTHER = ("usage_by_role.csv", "usage_by_role.json", "records.csv", "report.md")


def observation_batch(batch_size: int, seed: int) -> dict[str, torch.Tensor]:
    g = torch.Generator().manual_seed(seed)
    return {
        "observation.images.top": torch.rand(batch_size, 3, IMAGE_SHAPE[0], IMAGE_SHAPE[1], generator=g),
        "observation.state": torch.randn(batch_size, STATE_DIM, generator=g),
    }


def tiny_policy(**overrides) -> MEATPolicy:
    torch.manual_seed(0)
    policy = MEATPolicy(tiny_config(n_encoder_layers=2, n_decoder_layers=2, **overrides))
    policy.eval()
    return policy


# --- recorder ------------------------------------------------------------------------------------------
def test_recorder_usage_equals_a_direct_computation_from_last_routing():
    policy = tiny_policy()
    n = policy.config.n_experts
    direct_topk = {}
    direct_top1 = {}
    per_record = []  # (layer, record id, v_r computed directly)
    with RoutingRecorder(policy, hidden_samples=7, seed=0) as recorder:
        for step in range(4):
            recorder.begin_step([StepContext(episode=b, step=step) for b in range(3)])
            chunk = policy.predict_action_chunk(observation_batch(3, seed=step))
            assert recorder.end_step(chunk[:, 0])
            for moe in policy.moe_modules():
                decision = moe.last_routing
                if decision is None:
                    continue
                name = f"{moe.stack}.{moe.layer_index}"
                topk = torch.bincount(decision.expert_indices.flatten(), minlength=n).numpy()
                top1 = torch.bincount(decision.expert_indices[:, 0], minlength=n).numpy()
                direct_topk[name] = direct_topk.get(name, 0) + topk
                direct_top1[name] = direct_top1.get(name, 0) + top1
                s, b = decision.sequence_shape
                first = decision.expert_indices[:, 0].view(s, b)
                for j in range(b):
                    v = torch.bincount(first[:, j], minlength=n).float().numpy() / s
                    per_record.append((name, step * 3 + j, v))
    assert all(not moe._forward_hooks for moe in policy.moe_modules())  # hooks removed on exit
    records = recorder.records()
    # The VAE encoder does not run at inference, so it is not reported.
    assert records.layers == ["encoder.0", "encoder.1", "decoder.0", "decoder.1"]
    assert sorted(records.layers) == sorted(direct_topk)
    assert records.n_records == 12 and records.action.shape == (12, STATE_DIM)
    for name in records.layers:
        np.testing.assert_array_equal(records.aggregates[name].topk_counts, direct_topk[name])
        np.testing.assert_array_equal(records.aggregates[name].top1_counts, direct_top1[name])
        agg = records.aggregates[name]
        assert sum(agg.role_tokens.values()) == agg.n_tokens == direct_top1[name].sum()
        sample = records.hidden[name]
        assert sample.hidden.shape == (7, policy.config.dim_model)
        assert set(sample.record.tolist()) <= set(range(12))
    for name, record, v in per_record:
        np.testing.assert_allclose(records.top1_fraction[record, records.layer_index(name)], v, atol=1e-6)
    np.testing.assert_allclose(records.topk_fraction.sum(-1), 1, atol=1e-5)
    np.testing.assert_allclose(records.mean_prob.sum(-1), 1, atol=1e-5)


def test_recorder_respects_the_padding_mask_in_training_forwards():
    policy = tiny_policy()
    policy.train()
    g = torch.Generator().manual_seed(0)
    batch = observation_batch(2, seed=0) | {
        "action": torch.randn(2, 10, STATE_DIM, generator=g),
        "action_is_pad": torch.tensor([[False] * 6 + [True] * 4, [False] * 10]),
    }
    with RoutingRecorder(policy) as recorder:
        policy.forward(batch)
    records = recorder.records()
    assert "vae_encoder.0" in records.layers  # it runs when training
    for moe in policy.moe_modules():
        aggregate = records.aggregates[f"{moe.stack}.{moe.layer_index}"]
        np.testing.assert_array_equal(aggregate.topk_counts, moe.last_routing.tokens_per_expert.numpy())
        if moe.stack == "decoder":
            assert aggregate.n_tokens == 16  # 6 + 10 real chunk positions


def test_recorder_makes_records_only_when_the_model_runs_and_roles_follow_act():
    policy = tiny_policy(n_action_steps=5)
    policy.reset()
    made = []
    recorder = RoutingRecorder(policy)
    with recorder:
        for step in range(10):
            recorder.begin_step([StepContext(episode=0, step=step)])
            policy.select_action(observation_batch(1, seed=step))
            made.append(recorder.end_step())
    assert made == [True] + [False] * 4 + [True] + [False] * 4
    records = recorder.records()
    np.testing.assert_array_equal(records.step, [0, 5])
    assert records.action is None  # no action was given to end_step
    roles = token_roles("encoder", 5, policy.config)
    assert roles == [("latent", 0), ("state", 0), ("image", 0), ("image", 1), ("image", 2)]
    assert set(records.aggregates["encoder.0"].role_tokens) == {("latent", 0), ("state", 0), ("image", -1)}
    assert set(records.aggregates["decoder.1"].role_tokens) == {("action", s) for s in range(10)}


def test_recorder_removes_hooks_after_an_exception_and_checks_alignment():
    policy = tiny_policy()
    with pytest.raises(RuntimeError, match="boom"), RoutingRecorder(policy):
        raise RuntimeError("boom")
    assert all(not moe._forward_hooks for moe in policy.moe_modules())
    with RoutingRecorder(policy) as recorder:
        recorder.begin_step([StepContext(episode=0, step=0)])  # one context for a batch of two
        with pytest.raises(ValueError, match="contexts"):
            policy.predict_action_chunk(observation_batch(2, seed=0))


def test_reservoir_keeps_a_uniform_sample():
    capacity, n_items, trials = 20, 200, 400
    hits = np.zeros(n_items)
    for trial in range(trials):
        reservoir = _Reservoir(capacity, np.random.default_rng(trial))
        for start in range(0, n_items, 30):  # batches of 30, like tokens of a forward pass
            ids = np.arange(start, min(start + 30, n_items))
            reservoir.offer(len(ids), lambda chosen, ids=ids: {"id": ids[chosen]})
        kept = reservoir.sample()["id"]
        assert len(kept) == capacity and len(set(kept.tolist())) == capacity
        hits[kept] += 1
    rate = hits / trials  # every item should be kept with probability capacity / n_items = 0.1
    assert abs(rate[:100].mean() - 0.1) < 0.01 and abs(rate[100:].mean() - 0.1) < 0.01


# --- sources -------------------------------------------------------------------------------------------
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


def test_env_flags_parse_into_the_env_types_config_as_lerobot_eval_parses_them():
    from lerobot_meat.routing.cli import parse_env_config

    default = parse_env_config([])
    assert (default.type, default.task) == ("aloha", "AlohaTransferCube-v0")
    cfg = parse_env_config(
        [
            "--env.type=aloha_fast",
            "--env.cameras=[top,angle]",
            "--env.shadows=false",
            "--env.episode_length=9",
        ],
        max_steps=5,
    )
    assert (cfg.type, cfg.task, cfg.cameras, cfg.shadows, cfg.episode_length) == (
        "aloha_fast", "AlohaTransferCube-v0", ["top", "angle"], False, 5
    )  # fmt: skip
    with pytest.raises(SystemExit, match="env.cameras"):  # the env config's own message, on one line
        parse_env_config(["--env.type=aloha_fast", "--env.cameras=[wrist]"])


@pytest.mark.parametrize("kind", ["missing", "no_config", "not_meat", "bad_hub_id"])
def test_a_bad_policy_path_is_one_clear_line(kind, tmp_path, capsys):
    from lerobot_meat.routing.cli import main

    if kind == "missing":
        path, expected = tmp_path / "nope" / "pretrained_model", "no such checkpoint directory"
    elif kind == "no_config":
        path, expected = tmp_path, "has no config.json"
    elif kind == "not_meat":
        path, expected = tmp_path / "act", "'act' checkpoint; routing statistics need a MEAT checkpoint"
        from lerobot.configs.types import FeatureType, PolicyFeature
        from lerobot.policies.act.configuration_act import ACTConfig

        ACTConfig(
            input_features={"observation.state": PolicyFeature(FeatureType.STATE, (4,))},
            output_features={"action": PolicyFeature(FeatureType.ACTION, (4,))},
        ).save_pretrained(path)
    else:
        path, expected = "nobody/no-such-model", "cannot load a policy config"
    with pytest.raises(SystemExit) as raised:
        main([f"--policy.path={path}", "--source=env", f"--output-dir={tmp_path / 'out'}"])
    message = str(raised.value)
    assert expected in message and "\n" not in message, message


# --- report --------------------------------------------------------------------------------------------
def synthetic_records(n_episodes=3, n_steps=12, saturate_layer=True, seed=0) -> RoutingRecords:
    """Hand-made records: layer "encoder.0" follows the phase, "decoder.0" always picks E2 (saturated)."""
    rng = np.random.default_rng(seed)
    n, layers = 4, ["encoder.0", "decoder.0"]
    episode = np.repeat(np.arange(n_episodes), n_steps)
    step = np.tile(np.arange(n_steps), n_episodes)
    phase = step * 3 // n_steps
    top1 = np.zeros((len(step), 2, n), dtype=np.float32)
    top1[np.arange(len(step)), 0, phase] = 1.0
    top1[:, 1, 2 if saturate_layer else 1] = 1.0
    aggregates = {}
    for li, name in enumerate(layers):
        agg = LayerAggregate(n)
        agg.topk_counts = top1[:, li].sum(0) * 2 + 1
        agg.top1_counts = top1[:, li].sum(0)
        agg.prob_sum = top1[:, li].sum(0)
        agg.n_tokens = len(step)
        agg.role_topk, agg.role_top1, agg.role_tokens = {("latent", 0): agg.topk_counts}, {}, {}
        agg.role_top1[("latent", 0)], agg.role_tokens[("latent", 0)] = agg.top1_counts, len(step)
        aggregates[name] = agg
    from lerobot_meat.routing.recorder import HiddenSample

    m = 40
    hidden = {
        "decoder.0": HiddenSample(
            hidden=rng.standard_normal((m, 6)).astype(np.float32),
            top1=rng.integers(0, n, m).astype(np.int16),
            topk=rng.integers(0, n, (m, 2)).astype(np.int16),
            record=rng.integers(0, len(step), m),
            role=np.array(["action"] * m),
            position=np.arange(m, dtype=np.int32) % 10,
        )
    }
    return RoutingRecords(
        layers=layers,
        n_experts=n,
        top_k=2,
        aggregates=aggregates,
        episode=episode,
        step=step,
        progress=step / (n_steps - 1),
        phase=phase,
        reward=np.zeros(len(step)),
        state=np.stack([step, rng.standard_normal(len(step)) * 0.01], 1).astype(np.float32),
        action=None,
        top1_fraction=top1,
        topk_fraction=top1,
        mean_prob=top1 * 0.7 + 0.075,
        hidden=hidden,
        phase_names=PHASES,
        lengths=dict.fromkeys(range(n_episodes), n_steps),
    )


def assert_png(path: Path) -> None:
    assert path.stat().st_size > 0, path
    with Image.open(path) as image:
        image.load()
        assert image.width > 200 and image.height > 200, path
        extrema = image.convert("L").getextrema()
        assert extrema[0] < extrema[1], f"{path} is blank"


def test_analyze_and_report_on_hand_made_records(tmp_path):
    records = synthetic_records()
    result = report.write_report(records, tmp_path, label="MEAT", k=2)
    enc, dec = result["layers"]["encoder.0"], result["layers"]["decoder.0"]
    # encoder.0 follows the phase exactly: NMI 1; 3 switches in 11 pairs per episode.
    assert enc["phase_nmi"] == pytest.approx(1.0)
    assert enc["switch_rate"] == pytest.approx(2 / 11)
    assert not enc["saturated"] and dec["saturated"]
    assert dec["nn_agreement"] == dec["random_agreement"] == 1.0 and dec["switch_rate"] == 0.0
    assert result["excluded_saturated"] == ["decoder.0"]
    assert result["mean"]["switch_rate"] == pytest.approx((2 / 11 + 0) / 2)
    for name in TABLES + OTHER:
        assert (tmp_path / name).stat().st_size > 0, name
    for stem in FIGURES:
        assert_png(tmp_path / f"{stem}.png")
        assert (tmp_path / f"{stem}.csv").stat().st_size > 0
        assert json.loads((tmp_path / f"{stem}.json").read_text())
    layers_md = (tmp_path / "layers.md").read_text()
    representative = layers_md.split("### All per-layer figures")[0]
    assert "| Enc. 0 |" in representative and "| Dec. 0 |" not in representative  # Appendix B exclusion
    assert "Dec. 0" in layers_md.split("### All per-layer figures")[1]
    table3 = json.loads((tmp_path / "table3.json").read_text())
    assert table3[0]["variant"] == "MEAT" and table3[0]["phase_nmi"] == pytest.approx(0.5)  # NMI 1 and 0
    fig8 = json.loads((tmp_path / "fig8_timeline_mean.json").read_text())
    assert {row["n_episodes"] for row in fig8} == {3}


def test_comparison_report_puts_models_side_by_side(tmp_path):
    a, b = synthetic_records(seed=0), synthetic_records(saturate_layer=False, seed=1)
    models = {}
    for label, records in (("MEAT", a), ("Aux-free", b)):
        models[label] = (
            records,
            report.write_report(records, tmp_path / report.slug(label), label=label, k=2),
        )
    report.write_comparison(models, tmp_path)
    rows = json.loads((tmp_path / "table3.json").read_text())
    assert [row["variant"] for row in rows] == ["MEAT", "Aux-free"]
    assert "| Aux-free |" in (tmp_path / "table3.md").read_text()
    assert_png(tmp_path / "fig6_gating_compare.png")
    assert "aux-free/fig7_timeline.png" in (tmp_path / "report.md").read_text()


# --- CLI end to end ------------------------------------------------------------------------------------
def write_phase_dataset(root: Path, n_episodes: int = 2, episode_length: int = 12) -> Path:
    """tests/helpers.py's tiny dataset plus a per-frame `phase_index` column with names."""
    return write_tiny_dataset(root, n_episodes, episode_length, phases=list(PHASES))


def save_checkpoint(dataset_root: Path, out: Path, seed: int, **overrides) -> Path:
    """A checkpoint dir laid out as lerobot-train saves `pretrained_model` (weights, config, processors)."""
    torch.manual_seed(seed)
    policy = MEATPolicy(tiny_config(n_encoder_layers=2, n_decoder_layers=2, n_action_steps=5, **overrides))
    policy.save_pretrained(out)
    stats = LeRobotDatasetMetadata("local/phases", root=dataset_root).stats
    for processor in make_meat_pre_post_processors(policy.config, dataset_stats=stats):
        processor.save_pretrained(out)
    return out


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
        [sys.executable, "-m", "lerobot_meat.routing.cli", *args, "--no-progress"],
        cwd=cwd,
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
    )
    output = result.stdout + result.stderr
    assert result.returncode == 0, output[-4000:]
    return result.stdout


def assert_model_report(directory: Path, n_records: int) -> dict:
    for name in TABLES + OTHER:
        assert (directory / name).stat().st_size > 0, name
    for stem in FIGURES:
        assert_png(directory / f"{stem}.png")
        assert (directory / f"{stem}.csv").stat().st_size > 0, stem
        assert (directory / f"{stem}.json").stat().st_size > 0, stem
    result = json.loads((directory / "metrics.json").read_text())
    assert result["n_records"] == n_records
    assert sorted(result["layers"]) == ["decoder.0", "decoder.1", "encoder.0", "encoder.1"]
    return result


@pytest.mark.slow
def test_cli_dataset_replay_with_a_comparison(checkpoints, tmp_path):
    dataset, meat, aux_free = checkpoints
    out = tmp_path / "report"
    stdout = run_cli(
        [
            f"--policy.path={meat}",
            f"--compare={aux_free}",
            "--source=dataset",
            "--dataset.repo_id=local/phases",
            f"--dataset.root={dataset}",
            "--max-steps=10",
            "--batch-size=5",
            f"--output-dir={out}",
            "--hidden-samples=50",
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


@pytest.mark.slow
def test_cli_short_sim_rollout(checkpoints, tmp_path):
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
            f"--output-dir={out}",
        ],
        cwd=tmp_path,
    )
    assert "MEAT routing report (env)" in stdout
    result = assert_model_report(out, n_records=2)  # n_action_steps = 5: the model runs at steps 0 and 5
    assert result["source"]["max_rewards"] and len(result["source"]["successes"]) == 1
    rows = (out / "records.csv").read_text().splitlines()
    assert rows[1].split(",")[1:3] == ["0", "0"] and rows[2].split(",")[1:3] == ["0", "5"]
