"""Upcycle an ACT checkpoint directory or Hub repo id into a MEAT checkpoint directory."""

from pathlib import Path

from lerobot.configs.policies import PreTrainedConfig
from lerobot.policies.act.modeling_act import ACTPolicy

from lerobot_meat.checkpoints import CheckedWeights, CheckpointError
from lerobot_meat.outputs import CHECKPOINT, check_destination, writing_directory
from lerobot_meat.upcycling.upcycle import UpcyclingError, upcycle


class _CheckedACTPolicy(CheckedWeights, ACTPolicy):
    """ACT whose weights file is checked as MEAT's is, so a truncated or mismatched one is one message."""


def upcycle_checkpoint(
    act_path: str,
    output_dir: Path,
    overwrite: bool = False,
    noise_std: float = 0.0,
    seed: int = 0,
    **meat_options,
) -> Path:
    """Write a MEAT checkpoint made from the ACT checkpoint `act_path` into `output_dir`.

    The result holds `config.json`, `model.safetensors` and ACT's pre/post processors (normalization
    statistics included), so `lerobot-train --policy.path=<output_dir>` fine-tunes it and `lerobot-eval`
    evaluates it as it is.
    """
    from lerobot.policies.factory import make_pre_post_processors  # noqa: PLC0415

    output_dir = Path(output_dir)
    check_destination(output_dir, CHECKPOINT, overwrite, inputs=(act_path,))
    try:
        config = PreTrainedConfig.from_pretrained(act_path)
    except Exception as error:  # a missing directory, an unknown Hub id, a broken config: one message
        raise UpcyclingError(f"{act_path}: cannot load a policy config ({error})") from error
    if config.type != "act":
        raise UpcyclingError(f"{act_path} is a {config.type!r} checkpoint; upcycling needs an ACT checkpoint")
    try:
        act = _CheckedACTPolicy.from_pretrained(act_path, config=config)
    except CheckpointError as error:
        raise UpcyclingError(str(error)) from error
    meat = upcycle(act, noise_std=noise_std, seed=seed, **meat_options)
    with writing_directory(output_dir) as partial:
        meat.save_pretrained(partial)
        # ACT's processors and statistics, as trained: MEAT's processors are ACT's.
        for processor in make_pre_post_processors(config, pretrained_path=act_path):
            processor.save_pretrained(partial)
    return output_dir
