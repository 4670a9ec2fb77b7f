"""The command lines a plan's stages run."""

from pathlib import Path

import pytest

from lerobot_meat.compat import tracking_off_flags
from lerobot_meat.experiments.commands import (
    bin_dir,
    dataset_command,
    eval_command,
    flag_value,
    record_command,
    routing_command,
    run_commands,
    source_run,
    start_checkpoint,
    train_command,
    upcycle_command,
)
from lerobot_meat.experiments.plan import PlanError, Run, load_plan, parse_plan
from lerobot_meat.experiments.store import RunStore

PLANS = Path(__file__).resolve().parents[2] / "examples" / "plans"
OUT = RunStore(Path("/out"))


def test_commands_use_the_same_eval_seed_and_the_run_seed(plan_dict):
    plan_dict["seeds"] = [3, 4]
    plan = parse_plan(plan_dict)
    for run in plan.runs():
        train = train_command(plan, OUT, run)
        evaluation = eval_command(plan, OUT, run)
        assert f"--seed={run.seed}" in train and "--seed=1000" in evaluation
        assert "--env.cameras=[]" in evaluation and "--env.environment_state=true" in evaluation
        assert "--policy.pretrained_backbone_weights=null" in train
        assert ("routing" in run_commands(plan, OUT, run)) == (run.model == "meat")


def test_the_cpu_plans_commands():
    """The command lines of one committed plan, argument by argument: resumed plans depend on them."""
    plan = load_plan(PLANS / "cpu_transfer_cube.yaml")
    run = Run("transfer_cube", "dense_act", 2)
    data = "--dataset.root=/out/data/transfer_cube"
    checkpoint = "/out/runs/transfer_cube/dense_act/seed_2/train/checkpoints/last/pretrained_model"
    assert record_command(plan, OUT, "transfer_cube") == [
        str(bin_dir() / "lerobot-meat-scripted"),
        "--task=transfer_cube",
        "--dataset.root=/out/data/transfer_cube",
        "--dataset.repo_id=local/transfer_cube",
        "--dataset.num_episodes=50",
        "--cameras=[]",
        "--image_height=480",
        "--image_width=640",
        "--seed=0",
        "--overwrite=true",
        "--environment_state=true",
        "--shadows=false",
    ]
    assert train_command(plan, OUT, run)[1:] == [
        "--policy.type=act",
        "--policy.dim_model=128",
        "--policy.n_heads=4",
        "--policy.dim_feedforward=1536",
        "--policy.n_encoder_layers=2",
        "--policy.n_decoder_layers=2",
        "--policy.n_vae_encoder_layers=2",
        "--policy.chunk_size=50",
        "--policy.n_action_steps=50",
        "--policy.optimizer_lr=1e-4",
        "--policy.pretrained_backbone_weights=null",
        "--policy.device=cpu",
        "--policy.push_to_hub=false",
        "--dataset.repo_id=local/transfer_cube",
        data,
        "--output_dir=/out/runs/transfer_cube/dense_act/seed_2/train",
        "--seed=2",
        "--steps=2000",
        "--save_freq=2000",
        "--batch_size=16",
        "--num_workers=0",
        "--log_freq=100",
        *tracking_off_flags(),
    ]
    assert eval_command(plan, OUT, run)[1:] == [
        f"--policy.path={checkpoint}",
        "--policy.device=cpu",
        "--env.type=aloha_fast",
        "--env.task=AlohaTransferCube-v0",
        "--env.cameras=[]",
        "--env.environment_state=true",
        "--env.observation_height=480",
        "--env.observation_width=640",
        "--env.shadows=false",
        "--env.visualization_height=240",
        "--env.visualization_width=320",
        "--eval.n_episodes=50",
        "--eval.batch_size=10",
        "--seed=100000",
        "--output_dir=/out/runs/transfer_cube/dense_act/seed_2/eval",
    ]
    meat = Run("transfer_cube", "meat", 0)
    assert routing_command(plan, OUT, meat)[1:] == [
        "--policy.path=/out/runs/transfer_cube/meat/seed_0/train/checkpoints/last/pretrained_model",
        "--source=dataset",
        "--dataset.repo_id=local/transfer_cube",
        data,
        "--episodes=5",
        "--policy.device=cpu",
        "--output_dir=/out/runs/transfer_cube/meat/seed_0/routing",
        "--progress=false",
    ]
    assert list(run_commands(plan, OUT, run)) == ["train", "eval", "chunk_error"]
    assert list(run_commands(plan, OUT, meat)) == ["train", "eval", "chunk_error", "routing"]
    assert run_commands(plan, OUT, run)["chunk_error"][1:] == [
        "measure",
        f"--policy.path={checkpoint}",
        "--dataset.root=/out/data/transfer_cube_heldout",
        "--dataset.repo_id=local/transfer_cube_heldout",
        "--batch_size=32",
        "--policy.device=cpu",
        "--output_dir=/out/runs/transfer_cube/dense_act/seed_2",
    ]
    assert record_command(plan, OUT, "transfer_cube", heldout=True)[2:6] == [
        "--dataset.root=/out/data/transfer_cube_heldout",
        "--dataset.repo_id=local/transfer_cube_heldout",
        "--dataset.num_episodes=20",
        "--cameras=[]",
    ]


def test_optional_settings_appear_only_when_set(plan_dict):
    plan_dict["tasks"] = ["transfer_cube", "insertion"]
    plan_dict["dataset"].update(only_success=True, shadows=True)
    plan_dict["eval"].update(episode_length={"insertion": 500}, env_type="other_env", env_flags={"fps": 25})
    plan_dict["train"]["flags"] = ["--policy.use_amp=true"]
    plan_dict["routing"].pop("max_steps")
    plan = parse_plan(plan_dict)
    record = record_command(plan, OUT, "insertion")
    assert "--only_success=true" in record and "--episode_length=60" in record
    assert "--shadows=false" not in record
    insertion, cube = Run("insertion", "meat", 0), Run("transfer_cube", "meat", 0)
    assert "--env.episode_length=500" in eval_command(plan, OUT, insertion)
    assert not any("episode_length" in arg for arg in eval_command(plan, OUT, cube))
    # The observation flags are aloha_fast's; another env type gets only what the plan names.
    assert not any(arg.startswith("--env.cameras") for arg in eval_command(plan, OUT, cube))
    assert "--env.fps=25" in eval_command(plan, OUT, cube)
    assert train_command(plan, OUT, cube)[-1] == "--policy.use_amp=true"
    assert not any(arg.startswith("--max_steps") for arg in routing_command(plan, OUT, cube))
    assert not any(arg.startswith("--subtasks") for arg in record)


def test_the_kitchen_plan_records_the_complete_set_and_can_record_the_partial_set():
    plan = load_plan(PLANS / "cpu_kitchen.yaml")
    record = record_command(plan, OUT, "franka_kitchen")
    assert not any(arg.startswith("--subtasks") for arg in record)  # the recorder's default: complete
    evaluation = eval_command(plan, OUT, Run("franka_kitchen", "meat", 0))
    complete = '--env.tasks_to_complete=["microwave", "kettle", "light switch", "slide cabinet"]'
    assert complete in evaluation  # evaluated on the subtasks it recorded
    # The partial set: the dataset's subtasks, and the eval env's follow them.
    plan.dataset.subtasks = "partial"
    assert "--subtasks=partial" in record_command(plan, OUT, "franka_kitchen")
    evaluation = eval_command(plan, OUT, Run("franka_kitchen", "meat", 0))
    assert '--env.tasks_to_complete=["microwave", "kettle", "bottom burner", "light switch"]' in evaluation
    # A list of subtasks: the recorder's list flag, in the plan's order.
    plan.dataset.subtasks = "slide cabinet, microwave"
    assert '--subtasks=["slide cabinet", "microwave"]' in record_command(plan, OUT, "franka_kitchen")


def test_routing_is_left_out_when_disabled(plan_dict):
    plan_dict["routing"]["enabled"] = False
    plan = parse_plan(plan_dict)
    assert "routing" not in run_commands(plan, OUT, Run("transfer_cube", "meat", 0))


@pytest.mark.parametrize(
    ("value", "text"),
    [
        (None, "null"),
        (True, "true"),
        (False, "false"),
        (["top", "angle"], '["top", "angle"]'),
        ("1e-4", "1e-4"),
    ],
)
def test_flag_values_as_draccus_reads_them(value, text):
    assert flag_value(value) == text


def test_the_robomimic_plans_commands():
    plan = load_plan(PLANS / "gpu_robomimic.yaml")
    assert plan.success_summary == "seeds" and plan.eval_steps() == [16000]
    convert = dataset_command(plan, OUT, "tool_hang")
    assert convert[1:6] == ["-m", "lerobot_meat.datasets.convert", "--format=robomimic",
                            "--source=datasets/tool_hang/ph/low_dim_v15.hdf5",
                            "--dataset.root=/out/data/tool_hang"]  # fmt: skip
    for flag in ('--cameras=["agentview"]', "--image_height=480", "--image_width=640",
                 "--dataset.num_episodes=150", "--filter_key=train", "--environment_state=false",
                 "--overwrite=true", "--progress=false"):  # fmt: skip
        assert flag in convert
    tool_hang, transport = (Run(task, "meat", 0) for task in ("tool_hang", "transport"))
    assert "--policy.chunk_size=20" in train_command(plan, OUT, tool_hang)
    assert "--policy.chunk_size=100" in train_command(plan, OUT, transport)
    dense = train_command(plan, OUT, Run("tool_hang", "dense_act", 0))
    assert "--policy.dim_feedforward=9600" in dense and "--policy.chunk_size=20" in dense
    evaluation = eval_command(plan, OUT, tool_hang)
    expected = ["--env.type=robomimic", "--env.task=ToolHang", '--env.cameras=["agentview"]',
                "--env.observation_height=480", "--env.episode_length=700",
                "--eval.n_episodes=50"]  # fmt: skip
    assert all(flag in evaluation for flag in expected)
    assert not any(flag.startswith("--env.shadows") for flag in evaluation)


def test_intermediate_checkpoints_get_their_own_eval(plan_dict):
    plan_dict["train"]["steps"] = 4
    plan_dict["eval"]["every"] = 2
    plan = parse_plan(plan_dict)
    run = Run("transfer_cube", "act", 0)
    commands = run_commands(plan, OUT, run)
    assert list(commands) == ["train", "eval_2", "eval"]
    assert "--save_freq=2" in commands["train"]
    assert f"--policy.path={OUT.run_dir(run)}/train/checkpoints/000002/pretrained_model" in commands["eval_2"]
    assert f"--output_dir={OUT.run_dir(run)}/eval_2" in commands["eval_2"]
    assert f"--policy.path={OUT.checkpoint(run)}" in commands["eval"]


def test_a_kitchen_plan_evaluates_on_what_it_recorded(plan_dict):
    observation = {"cameras": ["overview"], "image_height": 32, "image_width": 32, "environment_state": True}
    plan_dict.update(tasks=["franka_kitchen"], observation=observation)
    plan_dict["dataset"] = {"num_episodes": 2, "subtasks": "partial"}
    plan_dict["eval"]["env_type"] = "franka_kitchen"
    plan = parse_plan(plan_dict)
    cmd = eval_command(plan, RunStore(Path("out")), plan.runs()[0])
    assert '--env.cameras=["overview"]' in cmd and "--env.observation_height=32" in cmd
    assert '--env.tasks_to_complete=["microwave", "kettle", "bottom burner", "light switch"]' in cmd
    plan_dict["eval"]["env_flags"] = {"tasks_to_complete": ["kettle"]}
    with pytest.raises(PlanError, match="sets \\['tasks_to_complete'\\], which the harness sets"):
        parse_plan(plan_dict)


def test_subtasks_are_for_kitchen_plans_only(plan_dict):
    plan_dict["dataset"]["subtasks"] = "partial"
    with pytest.raises(PlanError, match="'dataset.subtasks' is for franka_kitchen plans only"):
        parse_plan(plan_dict)


def test_the_dataset_and_upcycling_command_lines_parse_with_the_commands_own_configs():
    """What the builders write is what the real commands read: the config each command line describes."""
    from lerobot_meat.datasets.convert.cli import COMMAND as CONVERT
    from lerobot_meat.datasets.scripted.cli import COMMAND as SCRIPTED
    from lerobot_meat.upcycling.cli import COMMAND as UPCYCLE

    cube = load_plan(PLANS / "cpu_transfer_cube.yaml")
    record = SCRIPTED.parse(record_command(cube, OUT, "transfer_cube")[1:])
    assert record.dataset.root == Path("/out/data/transfer_cube") and record.dataset.num_episodes == 50
    assert record.cameras == [] and record.environment_state and not record.shadows and record.overwrite
    kitchen = load_plan(PLANS / "cpu_kitchen.yaml")
    kitchen.dataset.subtasks = "slide cabinet, microwave"
    subtasks = SCRIPTED.parse(record_command(kitchen, OUT, "franka_kitchen")[1:]).subtasks
    assert subtasks == ["slide cabinet", "microwave"]
    robomimic = load_plan(PLANS / "gpu_robomimic.yaml")
    convert = CONVERT.parse(dataset_command(robomimic, OUT, "tool_hang")[3:])
    assert convert.format == "robomimic" and convert.cameras == ["agentview"]
    assert convert.dataset.num_episodes == 150 and convert.dataset.root == Path("/out/data/tool_hang")
    assert not convert.environment_state and not convert.progress and convert.overwrite
    upcycling = load_plan(PLANS / "cpu_upcycling.yaml")
    run = next(run for run in upcycling.runs() if run.model == "meat_upcycled")
    upcycling.models["meat_upcycled"].flags["moe_layers"] = ["encoder", "decoder"]  # a list, as JSON
    upcycle = UPCYCLE.parse(upcycle_command(upcycling, OUT, run)[1:])
    assert upcycle.act.path == str(start_checkpoint(upcycling, OUT, source_run(upcycling, run)))
    assert upcycle.output_dir == OUT.run_dir(run) / "upcycled" and upcycle.seed == run.seed
    assert upcycle.policy.options() == {"n_shared_experts": 0, "moe_layers": ["encoder", "decoder"]}
