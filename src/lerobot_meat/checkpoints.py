"""Checking a policy's weights file against its config before LeRobot loads it: one error that names the file.

Without the check a truncated file fails deep in safetensors with a message that names no file, and weights of
another architecture fail with a dump of size mismatches (or, for a different set of layers, load with random
routers, since LeRobot loads non-strictly).
"""

from collections.abc import Sequence
from pathlib import Path
from typing import Any

from torch import nn


class CheckpointError(ValueError):
    """A policy's weights file cannot be read, or does not fit the model its config.json describes."""


def _shapes_in_file(model_file: str) -> dict[str, tuple[int, ...]]:
    from safetensors import safe_open  # noqa: PLC0415

    try:
        with safe_open(model_file, framework="pt") as weights:
            keys = weights.keys()  # a safe_open handle is not iterable itself
            return {key: tuple(weights.get_slice(key).get_shape()) for key in keys}
    except Exception as error:  # safetensors' own error names no file, and OSError may not either
        raise CheckpointError(
            f"{model_file} cannot be read as safetensors weights ({error}); the file is truncated or "
            "damaged: copy, download or save the checkpoint again"
        ) from error


def _expert_counts(shapes: dict[str, tuple[int, ...]]) -> list[int]:
    # A router is an N x D linear map, so its first dimension is the layer's expert count.
    return [shape[0] for key, shape in shapes.items() if key.endswith(".router.weight")]


def _some(keys: list[str], limit: int = 3) -> str:
    return ", ".join(keys[:limit]) + (f" and {len(keys) - limit} more" if len(keys) > limit else "")


def check_weights_file(model: nn.Module, model_file: str) -> None:
    """`check_weights_files` of a checkpoint saved as one file."""
    check_weights_files(model, [model_file])


def check_weights_files(model: nn.Module, files: Sequence[str]) -> None:
    """Raise one CheckpointError naming the file when a weights file (one, or each shard of a sharded
    checkpoint) cannot be read, or naming the checkpoint when the weights do not fit `model`.

    Without this a truncated file fails deep in safetensors with a message that names no file, and weights
    of another architecture fail with a dump of size mismatches (or, for a different set of layers, load
    with random routers, since LeRobot loads non-strictly). Keys only missing, or only extra, are left to
    LeRobot's warning: an older checkpoint may lack a buffer added since.
    """
    found: dict[str, tuple[int, ...]] = {}
    for file in files:
        found.update(_shapes_in_file(str(file)))
    model_file = str(files[0]) if len(files) == 1 else f"{Path(files[0]).parent} ({len(files)} shards)"
    expected = {key: tuple(value.shape) for key, value in model.state_dict().items()}
    config = getattr(model, "config", None)
    experts_expected, experts_found = set(_expert_counts(expected)), set(_expert_counts(found))
    if experts_expected and experts_found and experts_expected != experts_found:
        said = getattr(config, "n_experts", "/".join(map(str, sorted(experts_expected))))
        held = "/".join(map(str, sorted(experts_found)))
        raise CheckpointError(
            f"{model_file} does not match its config: config.json says n_experts={said}, the weights hold "
            f"{held} experts per MoE layer"
        )
    wrong = [key for key in expected if key in found and found[key] != expected[key]]
    if wrong:
        details = "; ".join(f"{key} is {list(found[key])} in the file, {list(expected[key])} for the config"
                            for key in wrong[:3])  # fmt: skip
        more = f" (and {len(wrong) - 3} more)" if len(wrong) > 3 else ""
        raise CheckpointError(f"{model_file} does not match its config.json: {details}{more}")
    missing = sorted(set(expected) - set(found))
    unexpected = sorted(set(found) - set(expected))
    if missing and unexpected:
        raise CheckpointError(
            f"{model_file} does not match its config.json (its layers differ, e.g. moe_layers, "
            f"n_shared_experts or a layer count): the config needs {_some(missing)}, which the file lacks; "
            f"the file holds {_some(unexpected)}, which the config has no place for"
        )


class CheckedWeights:
    """Mixed into a LeRobot policy class: `from_pretrained` checks the weights files first (`lerobot-eval`,
    `lerobot-record`, the policy servers and the lab's commands all load through it).

    LeRobot 0.4 loads through `_load_as_safetensor` (one file); 0.7 through `_load_checkpoint` (one file or
    the shards of `model.safetensors.index.json`, which 0.7 refuses for a policy that overrides only the
    single-file hook), and its `_load_as_safetensor` goes on to `_load_checkpoint`: each line checks once.
    """

    @classmethod
    def _load_as_safetensor(cls, model: nn.Module, model_file: str, *args: Any, **kwargs: Any) -> nn.Module:
        if not hasattr(super(), "_load_checkpoint"):  # LeRobot 0.4: the only loading hook
            check_weights_file(model, str(model_file))
        return super()._load_as_safetensor(model, model_file, *args, **kwargs)

    @classmethod
    def _load_checkpoint(cls, model: nn.Module, checkpoint: Any, *args: Any, **kwargs: Any) -> nn.Module:
        """LeRobot 0.7's loading hook: `checkpoint` is a `SafetensorsCheckpoint` (its `files`)."""
        check_weights_files(model, [str(file) for file in checkpoint.files])
        return super()._load_checkpoint(model, checkpoint, *args, **kwargs)
