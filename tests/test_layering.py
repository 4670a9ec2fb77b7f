"""The architecture's one-way arrows: the policy core imports no lab module, the plugin loads no simulator,
and a checkpoint saved before the package was split into subpackages still loads."""

import ast
import json
import subprocess
import sys
import textwrap
from pathlib import Path

import torch
from safetensors.torch import load_file

from lerobot_meat import MEATPolicy

PACKAGE = Path(__file__).resolve().parents[1] / "src" / "lerobot_meat"
CORE = {"configuration_meat", "modeling_meat", "processor_meat", "moe", "routing_health", "model_card",
        "checkpoints", "compat", "extras"}  # fmt: skip
# What the plugin entry point may load: the core, and the light registry, spec and env configs.
PLUGIN_MODULES = {
    "lerobot_meat",
    *(f"lerobot_meat.{name}" for name in CORE),
    "lerobot_meat.tasks",
    "lerobot_meat.observation",
    "lerobot_meat.envs",
    "lerobot_meat.envs.configs",
    "lerobot_meat.extras",
    "lerobot_meat.robots",
    "lerobot_meat.robots.lite6",
    "lerobot_meat.robots.lite6.arm",
    "lerobot_meat.robots.lite6.backend",
    "lerobot_meat.robots.lite6.camera_config",
    "lerobot_meat.robots.lite6.safety",
    "lerobot_meat.robots.lite6_follower",
    "lerobot_meat.robots.lite6_follower.config_lite6_follower",
    "lerobot_meat.teleoperators",
    "lerobot_meat.teleoperators.lite6_leader",
    "lerobot_meat.teleoperators.lite6_leader.config_lite6_leader",
}
# Simulators, robot SDKs and the keyboard library: none of them loads when the plugin is imported.
SIMULATORS = (
    "mujoco",
    "dm_control",
    "gym_aloha",
    "gymnasium",
    "robosuite",
    "gymnasium_robotics",
    "xarm",
    "pynput",
)
# Optional heavy engines that only the lab command using them imports.
ENGINES = ("ray",)
FIXTURE = Path(__file__).parent / "data" / "meat_checkpoint_flat_layout"


def run_python(code: str) -> dict:
    result = subprocess.run(
        [sys.executable, "-c", textwrap.dedent(code)], capture_output=True, text=True, check=True
    )
    return json.loads(result.stdout.strip().splitlines()[-1])


def test_the_policy_core_imports_nothing_else_of_the_package():
    for name in sorted(CORE):
        tree = ast.parse((PACKAGE / f"{name}.py").read_text())
        for node in ast.walk(tree):
            if isinstance(node, ast.ImportFrom) and node.level > 0:  # `from . import x`, `from .x import y`
                module = (node.module or node.names[0].name).split(".")[0]
                assert node.level == 1 and module in CORE, f"{name}.py imports .{module}, not the core"
            elif isinstance(node, ast.ImportFrom) and (node.module or "").startswith("lerobot_meat"):
                module = node.module.removeprefix("lerobot_meat").lstrip(".")
                assert module in CORE, f"{name}.py imports lerobot_meat.{module}, which is not the core"
            if isinstance(node, ast.Import):
                for alias in node.names:
                    assert not alias.name.startswith("lerobot_meat."), f"{name}.py imports {alias.name}"


def imported_package_modules(path: Path) -> set[str]:
    """The `lerobot_meat.*` modules a file imports, at any depth (function-level imports included)."""
    names = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom) and (node.module or "").startswith("lerobot_meat"):
            names.add(node.module)
        elif isinstance(node, ast.Import):
            names.update(alias.name for alias in node.names if alias.name.startswith("lerobot_meat"))
    return names


def test_devices_import_no_evaluation_and_no_task_at_module_level():
    """Robots and teleoperators are devices: they score nothing (`evaluation`), and a task room (the
    Chopsticks scene) is imported only where a simulated device is put in that scene."""
    for room in ("robots", "teleoperators"):
        for path in sorted((PACKAGE / room).rglob("*.py")):
            imported = imported_package_modules(path)
            assert not {m for m in imported if m.startswith("lerobot_meat.evaluation")}, path
            top_level = {
                node.module for node in ast.parse(path.read_text()).body if isinstance(node, ast.ImportFrom)
            }
            assert not {m for m in top_level if (m or "").startswith("lerobot_meat.chopsticks")}, path


def test_no_module_is_over_500_lines():
    """A module holds one thing; past a few hundred lines it has seams worth splitting along."""
    sizes = {path: len(path.read_text().splitlines()) for path in PACKAGE.rglob("*.py")}
    assert {str(path.relative_to(PACKAGE)): n for path, n in sizes.items() if n > 500} == {}


def test_plugin_import_and_a_policy_load_no_simulator_and_no_lab_module():
    """Measured against what LeRobot's own modules that the plugin uses load (LeRobot 0.6 imports gymnasium
    in its env configs; that is LeRobot's cost, not the plugin's)."""
    loaded = run_python(
        """
        import json, sys
        import lerobot.configs.policies, lerobot.envs.configs, lerobot.policies.act.modeling_act
        import lerobot.policies.act.processor_act
        baseline = set(sys.modules)
        import lerobot_policy_meat
        from lerobot.configs.types import FeatureType, PolicyFeature
        from lerobot_meat import MEATConfig, MEATPolicy
        config = MEATConfig(
            input_features={"observation.state": PolicyFeature(FeatureType.STATE, (4,)),
                            "observation.environment_state": PolicyFeature(FeatureType.ENV, (3,))},
            output_features={"action": PolicyFeature(FeatureType.ACTION, (4,))},
            dim_model=16, n_heads=2, dim_feedforward=32, n_encoder_layers=1, n_decoder_layers=1,
            n_vae_encoder_layers=1, chunk_size=4, n_action_steps=4, pretrained_backbone_weights=None,
        )
        MEATPolicy(config)
        from lerobot_meat import *  # noqa: F403 - the re-exported names must stay light too
        print(json.dumps(sorted(set(sys.modules) - baseline)))
        """
    )
    simulators = [name for name in loaded if name.split(".")[0] in (*SIMULATORS, *ENGINES)]
    assert not simulators, f"importing the plugin loaded {simulators}"
    ours = {name for name in loaded if name.split(".")[0] in ("lerobot_meat", "lerobot_policy_meat")}
    lab = sorted(ours - PLUGIN_MODULES - {"lerobot_policy_meat"})
    assert not lab, f"importing the plugin loaded lab modules {lab}"
    assert "lerobot_meat.envs.configs" in ours  # the env type is registered
    assert "lerobot_meat.robots.lite6_follower.config_lite6_follower" in ours  # the robot type is registered


def test_env_ids_register_lazily_and_making_the_env_imports_its_simulator():
    state = run_python(
        """
        import json, sys
        import lerobot_policy_meat
        from lerobot.envs.configs import EnvConfig
        cfg = EnvConfig.get_choice_class("aloha_fast")(cameras=[], environment_state=True, episode_length=2)
        gym_id = cfg.gym_id
        import gymnasium
        registered = gym_id in gymnasium.registry
        before_make = "mujoco" in sys.modules or "lerobot_meat.envs.aloha_fast" in sys.modules
        env = gymnasium.make(gym_id, **cfg.gym_kwargs)
        after_make = "lerobot_meat.envs.aloha_fast" in sys.modules
        observation, _ = env.reset(seed=0)
        print(json.dumps([gym_id, registered, before_make, after_make, list(observation)]))
        """
    )
    assert state == [
        "lerobot_meat/AlohaTransferCube-v0",
        True,
        False,
        True,
        ["agent_pos", "environment_state"],
    ]


def test_a_checkpoint_saved_before_the_split_into_subpackages_loads_with_the_same_outputs():
    """The fixture was written by `save_pretrained` when the package was flat (aux-free, biased routers)."""
    policy = MEATPolicy.from_pretrained(FIXTURE)
    policy.eval()
    expected = load_file(FIXTURE / "expected_outputs.safetensors")
    batch = {key: value for key, value in expected.items() if key.startswith("observation.")}
    with torch.no_grad():
        chunk = policy.predict_action_chunk(batch)
    torch.testing.assert_close(chunk, expected["action_chunk"])
    assert any(moe.expert_bias.abs().sum() > 0 for moe in policy.moe_modules())  # the buffers were loaded


def test_listing_the_converters_formats_loads_no_simulator():
    """`lerobot-meat-convert --help` imports every format; the robomimic one imports robosuite only to
    re-render. Measured against LeRobot's own modules that the formats use, as above."""
    loaded = run_python(
        """
        import json, sys
        import lerobot.datasets.lerobot_dataset, lerobot.envs.configs
        baseline = set(sys.modules)
        from lerobot_meat.datasets.convert import source_formats
        assert "robomimic" in source_formats()
        print(json.dumps(sorted(set(sys.modules) - baseline)))
        """
    )
    simulators = [name for name in loaded if name.split(".")[0] in SIMULATORS]
    assert not simulators, f"listing the formats loaded {simulators}"


def test_the_experiment_cli_and_the_ray_executor_module_load_no_ray():
    """Ray is imported when a Ray executor is built, not when the harness or its executor module loads."""
    loaded = run_python(
        """
        import json, sys
        import lerobot_meat.experiments.cli, lerobot_meat.experiments.executors.ray
        roots = ("ray", "lerobot_meat")
        print(json.dumps(sorted(name for name in sys.modules if name.split(".")[0] in roots)))
        """
    )
    assert "lerobot_meat.experiments.executors.ray" in loaded
    assert [name for name in loaded if name.split(".")[0] in ENGINES] == []
