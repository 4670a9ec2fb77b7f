"""A plan's policy types and flag names are checked against LeRobot's config classes before anything runs."""

import json
from pathlib import Path

import pytest

from lerobot_meat.experiments.cli import main
from lerobot_meat.experiments.decoding import PlanError
from lerobot_meat.experiments.plan import parse_plan
from lerobot_meat.experiments.policy_fields import check_policy_fields

PLANS = Path(__file__).resolve().parents[2] / "examples" / "plans"


@pytest.mark.parametrize("path", sorted(PLANS.glob("*.yaml")), ids=lambda path: path.stem)
def test_the_example_plans_pass(path, capsys):
    assert main(["validate", str(path)]) == 0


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
        ["validate", str(path)],
        ["run", str(path), "--dry-run", "--output-dir", str(tmp_path / "o")],
    ):
        assert main(argv) == 2
        assert capsys.readouterr().err.startswith(f"lerobot-meat-experiment: invalid plan {path}: plan field")
    assert not (tmp_path / "o").exists()


def test_a_misspelt_meat_type_named_by_flop_match_says_its_type(plan_dict):
    plan_dict["models"] = {"meat": {"type": "meatt"}, "dense": {"type": "act", "flop_match": "meat"}}
    with pytest.raises(
        PlanError, match=r"'models.dense.flop_match' must name a meat model, got 'meat' \(a 'meatt'"
    ):
        parse_plan(plan_dict)
