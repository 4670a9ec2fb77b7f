"""`lerobot-meat-chunk-error`: held-out prediction error by chunk position, and its comparison across models.

    lerobot-meat-chunk-error measure --policy.path=outputs/train/act/checkpoints/last/pretrained_model \\
        --dataset.root=data/heldout --output_dir=outputs/act_seed0

    lerobot-meat-chunk-error compare --baseline=act --output_dir=outputs/chunk_error \\
        --models='{act: [act_seed0/chunk_error.json, act_seed1/chunk_error.json], meat: [meat_seed0/...]}'

`measure` writes `<output_dir>/chunk_error.json`; `compare` reads one such file per training seed of each
model and writes `chunk_error.json` (the table with intervals), `chunk_error.md` and the figures into its
`--output_dir`. The held-out dataset is recorded like the training data but on other seeds
(`lerobot-meat-scripted --seed=200000 ...`).
"""

from __future__ import annotations

import json
import sys
from dataclasses import dataclass, field
from pathlib import Path

from lerobot_meat.command_line import (
    Command,
    CommandError,
    PhasedDatasetConfig,
    PolicyPathConfig,
    Subcommands,
    subcommand,
)
from lerobot_meat.evaluation.chunk_error import ChunkErrors
from lerobot_meat.outputs import OutputConflictError, check_outside_inputs

PROG = "lerobot-meat-chunk-error"
MEASURE_FILE = "chunk_error.json"  # what `measure` writes into its --output_dir, and the harness reads


@dataclass
class ChunkErrorOutputConfig:
    """What both subcommands share: the folder their files go to."""

    output_dir: Path  # measure: chunk_error.json; compare: chunk_error.json / .md and the figures


@dataclass
class MeasureConfig(ChunkErrorOutputConfig):
    policy: PolicyPathConfig = field(default_factory=PolicyPathConfig)
    dataset: PhasedDatasetConfig = field(default_factory=PhasedDatasetConfig)
    episodes: int | None = None  # the first N held-out episodes (default all)
    batch_size: int = 32  # frames per forward pass

    def __post_init__(self) -> None:
        if self.policy.path is None:
            raise ValueError("--policy.path is required: the checkpoint to measure (.../pretrained_model)")
        if self.dataset.root is None:
            raise ValueError("--dataset.root is required: the held-out LeRobotDataset")
        if self.episodes is not None and self.episodes < 1:
            raise ValueError(f"--episodes must be >= 1, got {self.episodes}")
        if self.batch_size < 1:
            raise ValueError(f"--batch_size must be >= 1, got {self.batch_size}")

    @property
    def output_file(self) -> Path:
        return Path(self.output_dir) / MEASURE_FILE


@dataclass
class CompareConfig(ChunkErrorOutputConfig):
    models: dict[str, list[Path]]  # one chunk-error JSON per training seed of each model, by model name
    baseline: str  # the model every other model is compared with

    def __post_init__(self) -> None:
        empty = [name for name, files in self.models.items() if not files]
        if not self.models or empty:
            raise ValueError(
                "--models maps each model to its chunk-error files, e.g. '{act: [a.json], meat: [m.json]}'"
                + (f"; {empty} list none" if empty else "")
            )
        if self.baseline not in self.models:
            raise ValueError(f"--baseline={self.baseline} is not one of the models {sorted(self.models)}")

    def inputs(self) -> list[Path]:
        return [Path(path) for files in self.models.values() for path in files]


def _check_outside_inputs(output: Path, inputs: list) -> None:
    try:
        check_outside_inputs(output, inputs, "--output_dir")
    except OutputConflictError as error:
        raise CommandError(str(error)) from error


def measure(config: MeasureConfig) -> None:
    from lerobot_meat.evaluation.chunk_error import measure_chunk_errors  # noqa: PLC0415 - torch, lerobot
    from lerobot_meat.routing.sources import PolicyPathError, load_policy  # noqa: PLC0415

    root = Path(config.dataset.root)
    if not (root / "meta" / "info.json").is_file():
        raise CommandError(f"--dataset.root={root} holds no LeRobotDataset (no meta/info.json)")
    # The file, not the folder: a run folder holding the checkpoint is where the harness puts it.
    _check_outside_inputs(config.output_file, [config.policy.path, root])
    try:
        loaded = load_policy(config.policy.path, device=config.policy.device, policy_type=None)
    except PolicyPathError as error:
        raise CommandError(str(error)) from error
    errors = measure_chunk_errors(
        loaded,
        config.dataset.resolved_repo_id(),
        root,
        config.episodes,
        config.batch_size,
        config.dataset.phase_column,
    )
    errors.save(config.output_file)
    thirds = ", ".join(f"{k} {v:.4f}" for k, v in errors.by_third().items())
    print(f"{config.policy.path}: held-out L1 {errors.overall():.4f} ({thirds}) -> {config.output_file}")


def _load_models(config: CompareConfig) -> dict[str, list[ChunkErrors]]:
    models = {}
    for name, files in config.models.items():
        missing = [str(path) for path in files if not Path(path).is_file()]
        if missing:
            raise CommandError(f"--models: chunk-error file(s) of {name!r} not found: {missing}")
        try:
            models[name] = [ChunkErrors.load(path) for path in files]
        except (ValueError, json.JSONDecodeError) as error:
            raise CommandError(f"--models: {error}") from error
    return models


def compare(config: CompareConfig) -> None:
    from lerobot_meat.evaluation.chunk_error_report import (  # noqa: PLC0415 - matplotlib
        chunk_error_table,
        plot_decoder_usage,
        plot_error_by_position,
        to_dict,
        to_markdown,
    )

    out = Path(config.output_dir)
    _check_outside_inputs(out, config.inputs())
    models = _load_models(config)
    pairs = [(name, config.baseline) for name in models if name != config.baseline]
    try:
        table = chunk_error_table(models, pairs)
    except ValueError as error:
        raise CommandError(str(error)) from error
    out.mkdir(parents=True, exist_ok=True)
    (out / "chunk_error.json").write_text(json.dumps(to_dict(table), indent=2))
    text = to_markdown(table.models, table.differences)
    (out / "chunk_error.md").write_text(text)
    plot_error_by_position(models, out / "chunk_error_by_position.png")
    for name, runs in models.items():
        plot_decoder_usage(
            runs, out / f"decoder_usage_{name}.png", title=f"{name}: decoder routing by position"
        )
    sys.stdout.write(text)


COMMAND = Subcommands(
    prog=PROG,
    description="Held-out L1 error of predicted action chunks by position.",
    commands={
        "measure": Command(
            prog=subcommand(PROG, "measure"),
            config_class=MeasureConfig,
            run=measure,
            description="measure one checkpoint on a held-out dataset: <output_dir>/chunk_error.json",
            exit_status="exit status: 0 when chunk_error.json is written, 2 for a bad flag, checkpoint or "
            "dataset, or a chunk_error.json that would be or lie inside an input (one line), 130 on Ctrl-C "
            "(nothing is written then).",
            interrupted="interrupted; nothing was written",
        ),
        "compare": Command(
            prog=subcommand(PROG, "compare"),
            config_class=CompareConfig,
            run=compare,
            description="compare models over their training seeds: the table with intervals and figures",
            exit_status="exit status: 0 when the table and figures are written, 2 for a bad flag, a missing "
            "or malformed chunk-error file, or an --output_dir that is, contains or lies inside an input "
            "(one line), 130 on Ctrl-C.",
            interrupted="interrupted; --output_dir may hold part of the comparison",
        ),
    },
    exit_status="exit status: 0 when the output is written, 2 for a bad flag, path or an output that is, "
    "contains or lies inside an input (one line), 130 on Ctrl-C (measure writes nothing then).",
)


def main(argv: list[str] | None = None) -> int:
    return COMMAND.main(argv)


if __name__ == "__main__":
    sys.exit(main())
