"""A plan's policy types and flag names (policy, train, eval and env flags) are checked against LeRobot's
config classes before anything runs."""

import json
import re
from pathlib import Path

import pytest

from lerobot_meat.experiments.cli import main
from lerobot_meat.experiments.decoding import PlanError
from lerobot_meat.experiments.flag_fields import check_flag_fields
from lerobot_meat.experiments.plan import parse_plan
from lerobot_meat.experiments.policy_fields import check_policy_fields

PLANS = Path(__file__).resolve().parents[2] / "examples" / "plans"


@pytest.mark.parametrize("path", sorted(PLANS.glob("*.yaml")), ids=lambda path: path.stem)
def test_the_example_plans_pass(path, capsys):
    assert main(["validate", f"--plan={path}"]) == 0


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        (
            lambda plan: plan["models"]["act"].update(type="actt"),
            r"plan field 'models.act.type' must be a policy type of the installed LeRobot, one of "
            r"\[.*'meat'.*\]; got 'actt'; did you mean 'act'\?",
        ),
        (
            lambda plan: plan["models"]["meat"].update(flags={"load_balancin": "aux_free"}),
            r"plan field 'models.meat.flags.load_balancin' is not a field of MEATConfig "
            r"\(--policy.type=meat, model 'meat'\); did you mean 'load_balancing'\?",
        ),
        (
            lambda plan: plan["policy_flags"].update(n_experts=4),  # reaches the act model too
            r"plan field 'policy_flags.n_experts' is not a field of ACTConfig "
            r"\(--policy.type=act, model 'act'\)",
        ),
        (
            lambda plan: plan.update(task_policy_flags={"transfer_cube": {"chunk_sise": 10}}),
            r"plan field 'task_policy_flags.transfer_cube.chunk_sise' .* did you mean 'chunk_size'\?",
        ),
        (
            lambda plan: plan["models"]["meat"].update(flags={"load_balancing": "aux_fre"}),
            r"plan field 'models.meat.flags.load_balancing' is refused by MEATConfig \(model 'meat', task "
            r"transfer_cube\): `load_balancing` must be one of \['aux_loss', 'aux_free', 'none'\]",
        ),
        (
            lambda plan: plan["policy_flags"].update(n_action_steps=50),  # more than chunk_size 10
            r"plan field 'policy_flags.n_action_steps' is refused by ACTConfig \(model 'act', task "
            r"transfer_cube\): .*Got 50 for `n_action_steps` and 10 for `chunk_size`",
        ),
        (
            lambda plan: plan["models"]["meat"].update(flags={"n_experts": "four"}),
            r"plan field 'models.meat.flags.n_experts' is refused by MEATConfig .*Couldn't parse 'four'",
        ),
    ],
    ids=["type", "model-flag", "plan-flag", "task-flag", "model-value", "plan-value", "bad-int"],
)
def test_a_misspelt_type_or_flag_is_refused_naming_the_field(plan_dict, tmp_path, capsys, edit, message):
    edit(plan_dict)
    with pytest.raises(PlanError, match=message):
        check_policy_fields(parse_plan(plan_dict))
    path = tmp_path / "plan.json"
    path.write_text(json.dumps(plan_dict))
    for argv in (
        ["validate", f"--plan={path}"],
        ["run", f"--plan={path}", "--dry_run=true", f"--output_dir={tmp_path / 'o'}"],
    ):
        assert main(argv) == 2
        error = capsys.readouterr().err
        assert error.startswith(f"lerobot-meat-experiment {argv[0]}: error: invalid plan {path}: plan field")
    assert not (tmp_path / "o").exists()


def test_a_misspelt_meat_type_named_by_flop_match_says_its_type(plan_dict):
    plan_dict["models"] = {"meat": {"type": "meatt"}, "dense": {"type": "act", "flop_match": "meat"}}
    with pytest.raises(
        PlanError, match=r"'models.dense.flop_match' must name a meat model, got 'meat' \(a 'meatt'"
    ):
        parse_plan(plan_dict)


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        (
            lambda plan: plan["train"].update(
                flags=["--save_checkpoint=true", "--log_freq=1", "--batch_sise=8"]
            ),
            r"plan field 'train.flags\[2\]' \(--batch_sise=8\): TrainPipelineConfig has no field "
            r"'batch_sise'; did you mean 'batch_size'\?",
        ),
        (
            lambda plan: plan["train"].update(flags=["--optimizer.lrr=1"]),
            r"plan field 'train.flags\[0\]' \(--optimizer.lrr=1\): \w+ \(--optimizer.type=\w+\) has no field "
            r"'lrr'; did you mean 'lr'\?",
        ),
        (
            lambda plan: plan["train"].update(flags=["--policy.n_experts=4"]),  # reaches the act model too
            r"plan field 'train.flags\[0\]' \(--policy.n_experts=4\): ACTConfig \(--policy.type=act\) has no "
            r"field 'n_experts'",
        ),
        (
            lambda plan: plan["train"].update(flags=["--env.fps=30"]),  # lerobot-train gets no env type
            r"plan field 'train.flags\[0\]' \(--env.fps=30\): --env.\* fields need --env.type",
        ),
        (
            lambda plan: plan["eval"].update(flags=["--eval.n_episode=5"]),
            r"plan field 'eval.flags\[0\]' \(--eval.n_episode=5\): EvalConfig \(--eval.\*\) has no field "
            r"'n_episode'; did you mean 'n_episodes'\?",
        ),
        (
            lambda plan: plan["eval"].update(env_flags={"visualisation_height": 240}),
            r"plan field 'eval.env_flags.visualisation_height' \(--env.visualisation_height=240\): "
            r"AlohaFastEnvConfig \(--env.type=aloha_fast\) has no field 'visualisation_height'; did you mean "
            r"'visualization_height'\?",
        ),
        (
            lambda plan: plan["eval"].update(env_type="aloha_fst"),
            r"plan field 'eval.env_type' must be an env type of the installed LeRobot, one of \[.*\]; got "
            r"'aloha_fst'; did you mean 'aloha_fast'\?",
        ),
    ],
    ids=[
        "train-flag",
        "nested-train-flag",
        "policy-train-flag",
        "env-without-type",
        "eval-flag",
        "env-flag",
        "env-type",
    ],
)
def test_a_misspelt_command_flag_is_refused_naming_the_field(plan_dict, tmp_path, capsys, edit, message):
    edit(plan_dict)
    plan = parse_plan(plan_dict)
    check_policy_fields(plan)  # the policy flags are right: only the command flags are wrong
    with pytest.raises(PlanError, match=message):
        check_flag_fields(plan)
    path = tmp_path / "plan.json"
    path.write_text(json.dumps(plan_dict))
    for argv in (
        ["validate", f"--plan={path}"],
        ["run", f"--plan={path}", "--dry_run=true", f"--output_dir={tmp_path / 'o'}"],
    ):
        assert main(argv) == 2
        error = capsys.readouterr().err
        assert error.startswith(f"lerobot-meat-experiment {argv[0]}: error: invalid plan {path}: plan field")
        assert re.search(message, error)
    assert not (tmp_path / "o").exists()


def test_correct_command_flags_pass(plan_dict, tmp_path, capsys):
    plan_dict["train"]["flags"] = [
        "--dataset.video_backend=pyav",
        "--dataset.image_transforms.enable=false",  # two dataclasses deep
        "--optimizer.type=sgd",
        "--optimizer.momentum=0.9",  # a field of the chosen optimizer only
        "--policy.temporal_ensemble_coeff=null",  # ACT's and MEAT's
        "--env.type=aloha_fast",
        "--env.shadows=false",  # an env's own field, once the flags pick its type
        "--eval.n_episodes=2",
        "--config_path=train_config.json",  # taken by LeRobot's parser itself
        "--policy.discover_packages_path=lerobot_meat",
    ]
    plan_dict["eval"]["env_flags"] = {"visualization_height": 240, "render_mode": "rgb_array"}
    plan_dict["eval"]["flags"] = [
        "--eval.use_async_envs=true",
        "--policy.n_action_steps=5",
        "--rename_map={}",
    ]
    check_flag_fields(parse_plan(plan_dict))
    path = tmp_path / "plan.json"
    path.write_text(json.dumps(plan_dict))
    assert main(["validate", f"--plan={path}"]) == 0
