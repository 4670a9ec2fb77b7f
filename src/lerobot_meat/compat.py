"""Where LeRobot 0.4 (Python 3.10 / 3.11) and LeRobot 0.7 (Python >= 3.12) differ, and how this package copes.

The plugin supports both lines from one code base without version checks: every difference below is met
by code that is correct on both (it asks LeRobot for what it has, never for its version). This module names
them all in one place, and holds the values and the small adapters that have to be shared by the lines.
Items 1-8 arrived with LeRobot 0.5 / 0.6 and hold on 0.7; items 9-17 are new in 0.7.

1. `PreTrainedPolicy.push_model_to_hub` calls `generate_model_card(dataset_repo_id, model_type, license,
   tags)` on 0.4 and adds `cfg=` (the train config) and `dataset_meta=` on 0.6: `MEATPolicy`'s override
   accepts both keywords as optional.
2. `make_pre_post_processors` has an `isinstance(cfg, ACTConfig)` branch on 0.4 (a subclass gets ACT's
   processors) and looks up `make_<type>_pre_post_processors` in the sibling `processor_<type>` module on
   0.6: `processor_meat.make_meat_pre_post_processors` serves both.
3. `lerobot-eval` builds its envs in forkserver worker processes (`eval.use_async_envs` defaults to true on
   0.6): a worker re-creates the env config from its class, so the gym ids register when a config's
   `gym_id` is read (`envs.configs`), not only when the simulator module is imported. The 0.6 env check
   also reads `task` and `task_description` from every env, and a missing attribute kills an async worker:
   `AlohaFastEnv` has both.
4. On 0.6, `lerobot.envs.configs` imports gymnasium and `lerobot.policies` imports every policy it ships
   (Diffusion Policy included): the plugin's import-cost tests measure against what LeRobot's own modules
   load, so that LeRobot's imports are not counted as ours.
5. Datasets, training and Diffusion Policy are extras of LeRobot 0.5+ (`lerobot[dataset,training]`,
   `lerobot[diffusion]`); `pyproject.toml` asks for them on Python >= 3.12 only.
6. `DiffusionConfig`'s defaults changed from 0.4 to 0.6 (horizon 16 -> 64, 8 -> 32 action steps, group
   norm -> batch norm, one shared image encoder -> one per camera, no backbone weights -> ImageNet weights).
   The benchmark builds Diffusion Policy with the 0.4 defaults below on both lines, so its figures compare.
7. LeRobot 0.6 moved `predict_action` to `lerobot.common.control_utils` and the dataset feature helpers
   (`build_dataset_frame`, `hw_to_dataset_features`, ...) to `lerobot.utils.feature_utils`: the Lite 6
   control-loop measurement imports them from either place.
8. LeRobot 0.5+ runs a policy on a robot with `lerobot-rollout` (its episodic strategy records the episodes,
   into a dataset named `rollout_*`); `lerobot-record --policy.path` (datasets named `eval_*`) is 0.4's way.
   The robots need nothing for either; the tests and examples call whichever the installed LeRobot has.
9. LeRobot 0.7 publishes a trained policy with `publish_trained_model` (`lerobot.common.train_utils`), which
   renders the model card with that module's free function `generate_model_card(model_cfg, cfg,
   dataset_meta)` and never calls the policy's method: `model_card.install_meat_model_card` makes that
   function append MEAT's section to LeRobot's card for a MEAT config (and leave every other card
   alone), and is called when the plugin is imported into a process that already holds the module
   (`lerobot-train` does) and when a MEAT policy is pushed (which publishing does before it renders the
   card).
10. `lerobot-train` tracks runs with Weights & Biases (`--wandb.*`, off by default) up to 0.6 and with Trackio
   (`--trackio.*`, on by default) on 0.7: `tracking_off_flags()` gives the flag that keeps a run untracked.
11. `make_env` keys its vector envs by the config's type up to 0.6 and by task suite on 0.7
   (`{suite: {task_id: env}}` either way): `only_vector_env` takes the one env of a single-task result.
   0.7's vector envs also return observations under the policy's keys (the config's `features_map`
   applied), where 0.4's return the gym env's own keys and `lerobot-eval` maps them.
12. LeRobot 0.7 builds an env from its config's `sim_settings()` and reports the instruction found there as
   the env's `task_description` (the env's own attribute is not read): the lab's env configs add the task's
   instruction to LeRobot's gym settings (`envs.configs.LabEnvConfig.sim_settings`). Its `lerobot-eval`
   also takes the eval videos from each observation's first image (it never calls `render()`): state-only
   envs observe their video frame there (`envs.frames`), on 0.7 only.
13. LeRobot 0.7's `lerobot-rollout --inference.type=remote` holds the robot between actions and refuses a
   robot that declares no hold: the Lite 6 follower declares `supports_position_hold` (all its actions are
   position targets).
14. LeRobot 0.7's env workers get only the gym id and import its namespace (`lerobot_meat`) to register it,
   where 0.4's workers rebuilt the config and read its `gym_id` (item 3): importing `lerobot_meat` registers
   the lab's gym ids when gymnasium is already loaded (so the plugin's import still loads no gymnasium).
15. Mixed precision in `lerobot-train`: 0.7's `--accelerator.mixed_precision=bf16`; 0.4 has no flag (its
   `--policy.use_amp` is not read by training), so there it is the policy's own `torch.autocast`
   (`mixed_precision_flags`).
16. The ALOHA env config class is 0.4's `AlohaEnv` and 0.7's `AlohaEnvConfig`: code that needs it looks it
   up by its registry name, `EnvConfig.get_choice_class("aloha")` (`routing.cli.default_env`).
17. Sharded training (FSDP2, `--parallelism.dp_shard`) exists on 0.7 only, on accelerators: MEAT inherits
   ACT's wrap units (`_fsdp_wrap_modules`, the layers that hold its MoE blocks) and needs no code here.
"""

import dataclasses
from typing import Any

# LeRobot 0.4.4's `DiffusionConfig` defaults for the fields whose defaults LeRobot 0.6 changed.
DIFFUSION_DEFAULTS_OF_LEROBOT_0_4: dict[str, Any] = {
    "horizon": 16,
    "n_action_steps": 8,
    "use_group_norm": True,
    "use_separate_rgb_encoder_per_camera": False,
    "pretrained_backbone_weights": None,
}


def tracking_off_flags() -> list[str]:
    """The `lerobot-train` flags that keep a run off every experiment tracker, for the installed LeRobot."""
    from lerobot.configs import default  # noqa: PLC0415 - read only when a command is built

    return ["--trackio.enable=false"] if hasattr(default, "TrackioConfig") else ["--wandb.enable=false"]


def mixed_precision_flags(dtype: str = "bf16") -> list[str] | None:
    """The `lerobot-train` flags that train under autocast to `dtype` on the installed LeRobot: 0.7's
    `--accelerator.mixed_precision`; None on 0.4, whose `lerobot-train` has no such flag (it ignores
    `--policy.use_amp`), so there mixed precision is the policy's own `torch.autocast`."""
    from lerobot.configs.train import TrainPipelineConfig  # noqa: PLC0415 - read only when a command is built

    fields = {field.name for field in dataclasses.fields(TrainPipelineConfig)}
    return [f"--accelerator.mixed_precision={dtype}"] if "accelerator" in fields else None


def only_vector_env(envs: dict[str, dict[int, Any]]) -> Any:
    """The vector env of a single-task `make_env` result (keyed by env type or by suite, per LeRobot line)."""
    vector_envs = [env for suite in envs.values() for env in suite.values()]
    if len(vector_envs) != 1:
        raise ValueError(f"expected the vector env of one task, make_env returned {len(vector_envs)}")
    return vector_envs[0]
