"""Plans: the committed ones, draccus decoding with field-named errors, and the resolved values."""

import dataclasses
import json
import re
from pathlib import Path

import pytest

from lerobot_meat import MEATConfig
from lerobot_meat.experiments.plan import (
    MEAT_DEFAULTS,
    Plan,
    PlanError,
    Run,
    load_plan,
    parse_plan,
    select_runs,
)

PLANS = Path(__file__).resolve().parents[2] / "examples" / "plans"
COMMITTED_PLANS = sorted(PLANS.glob("*.yaml"))
# The plans of other questions than the four-model comparison.
# cpu_metaworld_pilot is a one-seed cost pilot; cpu_metaworld_task_count two models across task counts
OTHER_PLANS = {"cpu_upcycling.yaml", "cpu_vision_pilot.yaml", "cpu_metaworld_pilot.yaml",
               "cpu_metaworld_task_count.yaml"}  # fmt: skip
COMPARISON_PLANS = [path for path in COMMITTED_PLANS if path.name not in OTHER_PLANS]


def test_meat_defaults_match_meatconfig():
    defaults = {f.name: f.default for f in dataclasses.fields(MEATConfig)}
    assert {key: defaults[key] for key in MEAT_DEFAULTS} == MEAT_DEFAULTS


@pytest.mark.parametrize("path", COMMITTED_PLANS, ids=lambda p: p.name)
def test_committed_plans_validate_and_round_trip(path):
    plan = load_plan(path)
    assert plan.runs()
    assert parse_plan(json.loads(json.dumps(plan.to_dict()))) == plan


@pytest.mark.parametrize("path", COMPARISON_PLANS, ids=lambda p: p.name)
def test_comparison_plans_hold_the_four_models(path):
    plan = load_plan(path)
    assert {"act", "meat", "meat_aux_free", "dense_act"} <= set(plan.models)
    assert plan.model_flags("meat_aux_free")["load_balancing"] == "aux_free"
    meat = plan.model_flags("meat")
    assert plan.model_flags("dense_act")["dim_feedforward"] == meat["dim_feedforward"] * 3
    pairs = plan.comparison_pairs()
    assert ("meat", "dense_act") in pairs and ("meat", "act") in pairs
    assert len(plan.seeds) >= 3 and plan.eval.n_episodes == 50  # the paper's 3 seeds at least


def test_the_upcycling_plan_continues_and_upcycles_the_same_act_runs():
    plan = load_plan(PLANS / "cpu_upcycling.yaml")
    act, continued, upcycled = (plan.models[name] for name in ("act", "act_continued", "meat_upcycled"))
    assert act.start_from is None and continued.start_from == upcycled.start_from == "act"
    assert upcycled.upcycles(plan.models) and not continued.upcycles(plan.models)
    assert upcycled.flags == {"n_shared_experts": 0}  # its actions at step 0 are exactly ACT's
    assert plan.comparison_pairs() == [("act", "act_continued"), ("meat_upcycled", "act_continued")]
    assert len(plan.seeds) >= 3


def test_the_vision_pilot_sees_the_cube_only_through_the_top_camera():
    plan = load_plan(PLANS / "cpu_vision_pilot.yaml")
    seen = plan.observation
    assert (seen.cameras, seen.image_height, seen.image_width) == (["top"], 120, 160)
    assert not seen.environment_state
    assert set(plan.models) == {"act", "meat", "dense_act"} and len(plan.seeds) >= 3
    meat = plan.model_flags("meat")
    assert plan.model_flags("dense_act")["dim_feedforward"] == meat["dim_feedforward"] * 3  # FLOP-matched
    pairs = plan.comparison_pairs()
    assert ("meat", "dense_act") in pairs and ("dense_act", "act") in pairs


def test_calibration_plan_differs_from_cpu_transfer_cube_only_in_steps_and_added_seeds():
    calibration = load_plan(PLANS / "cpu_calibration.yaml")
    reference = load_plan(PLANS / "cpu_transfer_cube.yaml")
    assert calibration.models == reference.models and calibration.policy_flags == reference.policy_flags
    assert calibration.comparison_pairs() == reference.comparison_pairs()
    assert calibration.routing == reference.routing
    assert calibration.seeds[: len(reference.seeds)] == reference.seeds  # the same seeds, and more
    assert calibration.train.steps == 2 * reference.train.steps
    assert dataclasses.replace(calibration.train, steps=reference.train.steps) == reference.train
    assert (calibration.eval, calibration.dataset, calibration.observation) == (
        reference.eval,
        reference.dataset,
        reference.observation,
    )


def test_gpu_plan_keeps_imagenet_weights_and_paper_settings():
    plan = load_plan(PLANS / "gpu_paper.yaml")
    assert plan.seeds == [0, 42, 100] and plan.observation.cameras == ["top"]
    assert (plan.observation.image_height, plan.observation.image_width) == (480, 640)
    for name in plan.models:
        flags = plan.model_flags(name)
        assert "pretrained_backbone_weights" not in flags  # the default: ImageNet ResNet18
        assert flags["chunk_size"] == 100 and flags["n_decoder_layers"] == 7


def test_flop_match_uses_the_meat_models_flags(plan_dict):
    plan_dict["models"] = {
        "meat": {"type": "meat", "flags": {"dim_feedforward": 100, "top_k": 1, "n_shared_experts": 0}},
        "dense": {"type": "act", "flop_match": "meat"},
    }
    plan = parse_plan(plan_dict)
    assert plan.model_flags("dense")["dim_feedforward"] == 100
    assert "dim_feedforward" not in plan.models["dense"].flags  # what the plan wrote stays as written


def test_model_flags_layer_the_plan_wide_flags_under_the_models_own(plan_dict):
    plan_dict["policy_flags"] = {"chunk_size": 10, "dim_model": 16}
    plan_dict["models"]["meat"]["flags"] = {"chunk_size": 20}
    plan = parse_plan(plan_dict)
    assert plan.model_flags("meat") == {"chunk_size": 20, "dim_model": 16}
    assert plan.model_flags("act") == {"chunk_size": 10, "dim_model": 16}


def test_defaults_that_depend_on_other_fields(plan_dict):
    plan_dict["train"]["device"] = "cuda"
    plan_dict["eval"].update(n_episodes=3, batch_size=10)
    del plan_dict["eval"]["episode_length"]
    plan = parse_plan(plan_dict)
    assert plan.eval.device == "cuda"  # eval.device follows train.device
    assert plan.eval.batch_size == 3  # never more envs than episodes
    assert plan.eval.episode_length_for("transfer_cube") is None
    assert plan.output_dir == Path("outputs/experiments/tiny")
    assert plan.baseline == "act" and plan.comparison_pairs() == [("meat", "act")]
    assert plan.observation.shadows is False  # follows dataset.shadows, what the recorder renders


def test_a_written_null_baseline_means_no_baseline(plan_dict):
    plan_dict.update(baseline=None, comparisons=[["act", "meat"]])
    assert parse_plan(plan_dict).comparison_pairs() == [("act", "meat")]
    plan_dict["models"] = {"meat": {"type": "meat"}, "other": {"type": "meat"}}
    plan_dict.pop("baseline")
    plan_dict.pop("comparisons")
    assert parse_plan(plan_dict).baseline is None  # no act model: no default baseline


def test_episode_length_per_task(plan_dict):
    plan_dict["tasks"] = ["transfer_cube", "insertion"]
    plan_dict["eval"]["episode_length"] = {"insertion": 500}
    plan = parse_plan(plan_dict)
    assert plan.eval.episode_length_for("insertion") == 500
    assert plan.eval.episode_length_for("transfer_cube") is None


def test_a_key_written_with_no_value_means_its_default(plan_dict):
    plan_dict.update(routing=None, policy_flags=None, comparisons=None)
    plan_dict["models"]["act"]["flags"] = None
    plan = parse_plan(plan_dict)
    assert plan.routing.enabled and plan.routing.episodes == 5
    assert plan.model_flags("act") == {}


def test_runs_are_task_major_and_selected_by_glob(plan_dict):
    plan_dict.update(tasks=["transfer_cube", "insertion"], seeds=[0, 1])
    runs = parse_plan(plan_dict).runs()
    assert [run.id for run in runs[:4]] == [
        "transfer_cube/act/seed_0",
        "transfer_cube/act/seed_1",
        "transfer_cube/meat/seed_0",
        "transfer_cube/meat/seed_1",
    ]
    assert select_runs(runs, ["*/meat/*", "insertion/act/seed_1"]) == [
        Run("transfer_cube", "meat", 0),
        Run("transfer_cube", "meat", 1),
        Run("insertion", "act", 1),
        Run("insertion", "meat", 0),
        Run("insertion", "meat", 1),
    ]
    assert select_runs(runs, None) == runs


@pytest.mark.parametrize(
    ("change", "message"),
    [
        (lambda p: p.pop("seeds"), "'<plan>': missing required key(s) ['seeds']"),
        (lambda p: p.update(seed=[0]), "'<plan>': unknown key(s) ['seed']"),
        (lambda p: p.update(tasks=["pick_place"]), "'tasks'"),
        (lambda p: p.update(seeds=[0, 0]), "'seeds' has duplicates"),
        (lambda p: p.update(seeds=[0, "1"]), "'seeds[1]' must be an integer"),
        (lambda p: p.update(seeds=[-1]), "'seeds[0]' must be >= 0"),
        (lambda p: p.update(name="a b"), "'name'"),
        (lambda p: p["train"].update(steps=0), "'train.steps' must be >= 1"),
        (lambda p: p["train"].update(steps=True), "'train.steps' must be an integer, got True"),
        (lambda p: p["train"].update(step=5), "'train': unknown key(s) ['step']"),
        (lambda p: p["train"].update(flags=["steps=3"]), "'train.flags'"),
        (lambda p: p.update(train=5), "'train' must be a mapping"),
        (lambda p: p["eval"].update(n_episodes="50"), "'eval.n_episodes' must be an integer, got '50'"),
        (lambda p: p["eval"].pop("seed"), "'eval': missing required key(s) ['seed']"),
        (lambda p: p["eval"].update(episode_length={"insertion": 10}), "'eval.episode_length'"),
        (
            lambda p: p["eval"].update(episode_length={"transfer_cube": 0}),
            "'eval.episode_length.transfer_cube'",
        ),
        (lambda p: p["eval"].update(env_flags={"cameras": ["top"]}), "'eval.env_flags'"),
        (lambda p: p["eval"].update(env_flags={"shadows": True}), "'eval.env_flags'"),  # dataset.shadows
        (
            lambda p: p["eval"].update(episode_length={"transfer_cube": "x"}),
            "'eval.episode_length.transfer_cube'",
        ),
        (lambda p: p["eval"].update(env_flags={"a": {"b": 1}}), "'eval.env_flags.a'"),
        (lambda p: p["dataset"].update(only_success="yes"), "'dataset.only_success' must be true or false"),
        (lambda p: p["routing"].update(max_steps=None, episodes=0), "'routing.episodes'"),
        (lambda p: p["models"]["act"].update(type=""), "'models.act.type'"),
        (lambda p: p["models"]["act"].update(type=5), "'models.act.type' must be a string"),
        (lambda p: p["models"]["act"].pop("type"), "'models.act': missing required key(s) ['type']"),
        (lambda p: p["models"]["act"].update(flag={}), "'models.act': unknown key(s) ['flag']"),
        (
            lambda p: p["models"].update(dense={"type": "act", "flop_match": "act"}),
            "'models.dense.flop_match'",
        ),
        (lambda p: p["models"]["act"].update(flags={"device": "cuda"}), "'models.act.flags'"),
        (
            lambda p: p["models"]["act"].update(start_from="meat"),
            "'models.act.start_from' must name a model listed before",
        ),
        (
            lambda p: p["models"]["meat"].update(start_from="dp"),
            "'models.meat.start_from' must name a model listed",
        ),
        (
            lambda p: p["models"].update(act2={"type": "act", "start_from": "meat"}),
            "'models.act2.start_from' names a meat model; a act model continues one of its own type",
        ),
        (
            lambda p: p["models"].update(dense={"type": "act", "start_from": "act", "flop_match": "meat"}),
            "'models.dense.start_from' and flop_match are both set",
        ),
        (
            lambda p: p["models"].update(
                up={"type": "meat", "start_from": "act"}, dense={"type": "act", "flop_match": "up"}
            ),
            "'models.dense.flop_match' names 'up', whose width is its checkpoint's",
        ),
        (
            lambda p: p["models"].update(
                more={"type": "act", "start_from": "act", "flags": {"dim_model": 8}}
            ),
            "'models.more.flags' must be empty: a continued checkpoint keeps its architecture",
        ),
        (
            lambda p: p["models"].update(up={"type": "meat", "start_from": "act", "flags": {"dim_model": 8}}),
            "'models.up.flags' sets ['dim_model'], which upcycling takes from the ACT checkpoint",
        ),
        (lambda p: p["models"]["act"].update(flags={"bad-name": 1}), "'models.act.flags'"),
        (lambda p: p["models"].update({"a b": {"type": "act"}}), "'models'"),
        (lambda p: p.update(models={}), "'models'"),
        (lambda p: p["policy_flags"].update(path="x"), "'policy_flags'"),
        (lambda p: p.update(baseline="dp"), "'baseline'"),
        (lambda p: p.update(comparisons=[["meat", "meat"]]), "'comparisons[0]'"),
        (lambda p: p.update(comparisons=["meat"]), "'comparisons[0]' must be a list"),
        (lambda p: p.update(timeout_s=0), "'timeout_s'"),
        (lambda p: p.update(timeout_s="1h"), "'timeout_s' must be a number"),
        (lambda p: p["observation"].update(environment_state=False), "`observation.cameras` is empty"),
        (lambda p: p["observation"].update(cameras=["side"]), "`observation.cameras` entries must be in"),
        (lambda p: p["observation"].update(camera=["top"]), "'observation': unknown key(s) ['camera']"),
        (lambda p: p["observation"].update(shadows=False), "'observation.shadows'"),
    ],
)
def test_plan_validation_names_the_field(plan_dict, change, message):
    change(plan_dict)
    with pytest.raises(PlanError, match=re.escape(message)):
        parse_plan(plan_dict)


def test_a_plan_that_is_not_a_mapping():
    with pytest.raises(PlanError, match=re.escape("'<plan>' must be a mapping")):
        parse_plan(["name", "tiny"])


def test_plan_dataclasses_can_be_built_in_python(plan_dict):
    plan = parse_plan(plan_dict)
    rebuilt = Plan(
        name=plan.name,
        tasks=list(plan.tasks),
        seeds=list(plan.seeds),
        train=plan.train,
        eval=plan.eval,
        models=plan.models,
        observation=plan.observation,
        dataset=plan.dataset,
        routing=plan.routing,
        policy_flags=plan.policy_flags,
    )
    assert rebuilt == plan


def test_load_plan_reads_yaml_and_json(tmp_path, plan_dict):
    import yaml

    (tmp_path / "p.yaml").write_text(yaml.safe_dump(plan_dict))
    (tmp_path / "p.json").write_text(json.dumps(plan_dict))
    assert load_plan(tmp_path / "p.yaml") == load_plan(tmp_path / "p.json")
    (tmp_path / "bad.yaml").write_text("name: [unclosed")
    with pytest.raises(PlanError, match="not valid YAML"):
        load_plan(tmp_path / "bad.yaml")
    (tmp_path / "bad.json").write_text("{")
    with pytest.raises(PlanError, match="not valid JSON"):
        load_plan(tmp_path / "bad.json")


def _robomimic_plan(plan_dict: dict, **changes) -> dict:
    plan_dict.update(tasks=["tool_hang"], observation={"cameras": ["agentview"], "image_height": 32,
                                                       "image_width": 32})  # fmt: skip
    plan_dict["dataset"] = {"source": {"tool_hang": "ph/low_dim_v15.hdf5"}, "num_episodes": 2}
    plan_dict["eval"]["env_type"] = "robomimic"
    plan_dict.update(changes)
    return plan_dict


@pytest.mark.parametrize(
    ("changes", "message"),
    [
        ({"success_summary": "best"}, r"'success_summary' must be one of \['seeds', 'checkpoints'\]"),
        ({"success_summary": "checkpoints"}, r"'success_summary' is 'checkpoints', which needs eval.every"),
        ({"task_policy_flags": {"transport": {"chunk_size": 100}}}, r"'task_policy_flags' names task\(s\)"),
        (
            {"task_policy_flags": {"tool_hang": {"device": "cpu"}}},
            r"'task_policy_flags.tool_hang' sets 'device'",
        ),
        ({"dataset": {"num_episodes": 2}}, r"'dataset.source' has no file for 'tool_hang': RoboMimic tasks"),
        ({"dataset": {"source": {"lift": "x.hdf5"}}}, r"'dataset.source' names task\(s\) \['lift'\]"),
    ],
)
def test_robomimic_plan_fields_are_checked(plan_dict, changes, message):
    with pytest.raises(PlanError, match=message):
        parse_plan(_robomimic_plan(plan_dict, **changes))


def test_eval_every_must_divide_the_steps_and_lists_the_checkpoints(plan_dict):
    plan_dict["train"]["steps"] = 6
    plan_dict["eval"]["every"] = 4
    with pytest.raises(PlanError, match=r"'eval.every' must divide train.steps \(6\), got 4"):
        parse_plan(plan_dict)
    plan_dict["eval"]["every"] = 2
    assert parse_plan(plan_dict).eval_steps() == [2, 4, 6]
    del plan_dict["eval"]["every"]
    assert parse_plan(plan_dict).eval_steps() == [6]


def test_task_policy_flags_sit_between_the_plans_and_the_models(plan_dict):
    plan_dict.update(tasks=["transfer_cube", "insertion"], policy_flags={"chunk_size": 10, "kl_weight": 1})
    plan_dict["task_policy_flags"] = {"insertion": {"chunk_size": 20, "kl_weight": 2}}
    plan_dict["models"]["meat"]["flags"] = {"kl_weight": 3}
    plan = parse_plan(plan_dict)
    assert plan.model_flags("meat", "transfer_cube") == {"chunk_size": 10, "kl_weight": 3}
    assert plan.model_flags("meat", "insertion") == {"chunk_size": 20, "kl_weight": 3}
    assert plan.model_flags("act", "insertion") == {"chunk_size": 20, "kl_weight": 2}


@pytest.mark.parametrize(
    "changes, message",
    [
        (
            {"chunk_error": {"enabled": True, "seed": 1}},
            "'chunk_error.seed'.*overlap the dataset seeds 0..1",
        ),
        ({"chunk_error": {"enabled": True, "seed": 998, "episodes": 5}}, "overlap the eval seeds 1000..1000"),
        ({"chunk_error": {"enabled": True, "episodes": 0}}, "'chunk_error.episodes' must be >= 1"),
    ],
)
def test_chunk_error_seeds_must_be_held_out(plan_dict, changes, message):
    plan_dict["dataset"]["seed"] = 0
    plan_dict["dataset"]["num_episodes"] = 2
    with pytest.raises(PlanError, match=message):
        parse_plan({**plan_dict, **changes})


def test_the_executor_section_defaults_to_local_and_is_checked(plan_dict):
    plan = parse_plan(plan_dict)
    assert (plan.executor.type, plan.executor.cpus_per_run, plan.executor.gpus_per_run) == ("local", 1, None)
    plan_dict["executor"] = {"type": "ray", "ray_address": "10.0.0.1:6379", "gpus_per_run": 0.5}
    assert parse_plan(plan_dict).executor.gpus_per_run == 0.5
    plan_dict["executor"] = {"type": "slurm"}
    with pytest.raises(PlanError, match=r"'executor.type' must be one of \['local', 'ray'\], got 'slurm'"):
        parse_plan(plan_dict)
    plan_dict["executor"] = {"type": "ray", "max_parallel": 0}
    with pytest.raises(PlanError, match="'executor.max_parallel' must be >= 1"):
        parse_plan(plan_dict)


def test_the_metaworld_task_count_sweep_shares_every_setting_with_mt10():
    """The sweep's 1 and 4 tasks and MT10's 10 are one comparison: the same settings, MEAT and dense ACT."""
    sweep = load_plan(PLANS / "cpu_metaworld_task_count.yaml")
    mt10 = load_plan(PLANS / "cpu_metaworld_mt10.yaml")
    assert set(sweep.models) == {"meat", "dense_act"} and ("meat", "dense_act") in sweep.comparison_pairs()
    assert all(sweep.models[name] == mt10.models[name] for name in sweep.models)
    sections = ("train", "eval", "dataset", "observation", "chunk_error", "routing", "seeds", "policy_flags")
    for section in sections:
        assert getattr(sweep, section) == getattr(mt10, section), section
    assert [len(sweep.members(task)) for task in sweep.tasks] == [1, 4]
    assert len(mt10.members("mt10")) == 10 and set(sweep.evaluated_tasks()) <= set(mt10.evaluated_tasks())
    assert sweep.dataset.task_code and mt10.eval.env_type == "mw_state"
