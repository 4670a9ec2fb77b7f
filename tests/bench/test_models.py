"""The models under test: Diffusion Policy only when asked for, with a clear error when it cannot be."""

import subprocess
import sys
import textwrap

import pytest

from lerobot_meat.bench import models, policies, run_benchmark
from lerobot_meat.bench.models import DiffusionUnavailableError, build_policy, make_inputs
from lerobot_meat.bench.settings import quick_settings

DIFFUSION_MODULE = "lerobot.policies.diffusion.modeling_diffusion"


@pytest.fixture
def no_diffusion_policy(monkeypatch):
    """Diffusion Policy fails to import, as on LeRobot 0.6 without the `diffusion` extra."""
    monkeypatch.setitem(sys.modules, DIFFUSION_MODULE, None)


def test_importing_the_benchmark_loads_no_simulator_and_no_diffusion_policy():
    """Counted beyond what LeRobot's own ACT modules load (on 0.6 they import gymnasium and every policy)."""
    code = textwrap.dedent(
        f"""
        import sys
        import lerobot.configs.policies, lerobot.policies.act.modeling_act
        baseline = set(sys.modules)
        import lerobot_meat.bench, lerobot_meat.bench.cli
        unwanted = ("gymnasium", "mujoco", "dm_control", "gym_aloha", "{DIFFUSION_MODULE}")
        added = set(sys.modules) - baseline
        print(sorted(name for name in unwanted if name in added) or "none")
        """
    )
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert result.stdout.split() == ["none"]


def test_without_diffusion_policy_the_other_models_still_run(no_diffusion_policy):
    settings = quick_settings(models=("act",))
    models.check_models_importable(settings)
    assert type(build_policy("act", settings)).__name__ == "ACTPolicy"


def test_asking_for_diffusion_without_it_fails_before_anything_is_built(no_diffusion_policy, monkeypatch):
    def must_not_build(name, settings):
        raise AssertionError(f"built {name} before the import check")

    monkeypatch.setattr(policies, "build_policy", must_not_build)
    with pytest.raises(DiffusionUnavailableError) as error:
        run_benchmark(quick_settings(models=("meat", "diffusion"), run_layer=False))
    message = str(error.value)
    assert "--models" in message and 'pip install "lerobot[diffusion]"' in message
    with pytest.raises(DiffusionUnavailableError):
        build_policy("diffusion", quick_settings())
    # Only the layer micro-benchmark: no policy is built, so Diffusion Policy is not needed.
    models.check_models_importable(quick_settings(run_policies=False))


def test_inputs_share_the_newest_frame_between_act_and_diffusion_batches():
    settings = quick_settings(cameras=("top", "wrist"))
    inputs = make_inputs(settings, n_obs_steps=2, horizon=16)
    top = "observation.images.top"
    assert inputs.act_batch[top].shape == (2, 3, 32, 32)
    assert inputs.diffusion_batch[top].shape == (2, 2, 3, 32, 32)
    assert (inputs.diffusion_batch[top][:, -1] == inputs.act_batch[top]).all()
    assert inputs.act_batch["action"].shape == (2, settings.chunk_size, settings.action_dim)
    assert inputs.diffusion_batch["action"].shape == (2, 16, settings.action_dim)
    assert inputs.diffusion_observation["observation.images"].shape == (1, 2, 3, 32, 32)
    assert (inputs.observation[top] == inputs.act_batch[top][:1]).all()


def test_unknown_model_is_refused():
    with pytest.raises(ValueError, match="unknown model"):
        build_policy("gpt", quick_settings())
