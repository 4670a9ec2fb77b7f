"""`lerobot-meat-routing`: one command from a MEAT checkpoint to the paper's routing report.

    lerobot-meat-routing --policy.path=outputs/train/meat/checkpoints/last/pretrained_model \\
        --source=dataset --dataset.repo_id=local/aloha --dataset.root=data/aloha --episodes=5 \\
        --output_dir=outputs/routing

    lerobot-meat-routing --policy.path=... --compare=<aux-free checkpoint> \\
        --source=env --env.type=aloha_fast --env.task=AlohaTransferCube-v0 --episodes=10 --output_dir=...

One draccus config, `RoutingConfig`: the env is LeRobot's `EnvConfig` choice type, so `--env.type` picks the
env and every `--env.<field>` is that type's, parsed exactly as `lerobot-eval` parses them (default:
`aloha` on `AlohaTransferCube-v0`; another `--env.type` starts from that type's own defaults).

A thin wrapper: loading is `sources.load_policy`, collection `sources.replay_dataset` / `sources.rollout_env`,
analysis and files `report.write_report` / `report.write_comparison`.
"""

from __future__ import annotations

import dataclasses
import math
import os
import sys
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

from lerobot.envs.configs import EnvConfig

import lerobot_meat.envs.configs  # noqa: F401 - registers the lab's env types (--env.type=aloha_fast, ...)
from lerobot_meat.command_line import Command, CommandError, PhasedDatasetConfig, PolicyPathConfig
from lerobot_meat.outputs import OutputConflictError, check_outside_inputs
from lerobot_meat.tasks import TASKS

LABELS = {"aux_loss": "MEAT", "aux_free": "Aux-free", "none": "No balancing"}
SOURCES = ("dataset", "env")
VIDEO_BACKENDS = ("pyav", "torchcodec", "video_reader")


def default_env() -> EnvConfig:
    """The env of `--source=env` when no `--env.type` is given: gym-aloha's transfer-cube task."""
    # By its registry name: LeRobot 0.4 calls the class AlohaEnv, 0.7 AlohaEnvConfig.
    return EnvConfig.get_choice_class("aloha")(task=TASKS["transfer_cube"].gym_id)


@dataclass
class RoutingDatasetConfig(PhasedDatasetConfig):
    """The replayed LeRobotDataset and how its frames get their phase labels."""

    phase_names: list[str] | None = None  # names of the phase labels 0, 1, ..., e.g. '[reach,grasp,lift]'
    # No phase column: label frames by the grasp cycles of observation.state's gripper.pos (0 open, 1 closed):
    # reach_1, hold_1, reach_2, ...
    gripper_phases: bool = False
    video_backend: str | None = None  # video decoder of a dataset with videos: pyav or torchcodec

    def __post_init__(self) -> None:
        if self.gripper_phases and (self.phase_column or self.phase_names):
            raise ValueError(
                "--dataset.gripper_phases=true labels and names the phases by the grasp cycles: leave out "
                "--dataset.phase_column and --dataset.phase_names"
            )
        if self.video_backend is not None and self.video_backend not in VIDEO_BACKENDS:
            raise ValueError(
                f"--dataset.video_backend must be one of {list(VIDEO_BACKENDS)}, got {self.video_backend!r}"
            )


@dataclass
class RoutingConfig:
    policy: PolicyPathConfig = field(default_factory=PolicyPathConfig)
    compare: str | None = None  # a second checkpoint reported side by side (Table 3)
    label: str | None = None  # name of the first model (default from its balancing)
    compare_label: str | None = None  # name of the --compare model
    source: str | None = None  # replay a dataset or roll out an env (default: dataset if one is given)
    dataset: RoutingDatasetConfig = field(default_factory=RoutingDatasetConfig)
    env: EnvConfig = field(default_factory=default_env)  # --source=env: the env, as lerobot-eval's --env.*
    # dataset: the first N episodes, or these episodes '[0,50,100]' (default all); env: N rollouts (default 1)
    episodes: int | list[int] | None = None
    max_steps: int | None = None  # steps (frames) per episode at most; env: overrides --env.episode_length
    batch_size: int = 8  # frames per forward pass in dataset replay
    output_dir: Path = Path("outputs/routing")
    seed: int = 0  # env seeds seed, seed+1, ...; reservoir sampling
    k: int = 5  # nearest neighbours for NN agreement / cosine
    layer: str | None = None  # layer of the Fig. 10 PCA, e.g. decoder.6 (default: the last decoder layer)
    hidden_samples: int = 2000  # tokens per layer whose hidden state is kept for the PCA (reservoir sample)
    progress: bool = True  # progress bars

    def __post_init__(self) -> None:
        if self.policy.path is None:
            raise ValueError("--policy.path is required: a MEAT checkpoint (.../pretrained_model) or Hub id")
        given_dataset = self.dataset.root is not None or self.dataset.repo_id is not None
        if self.source is None:
            self.source = "dataset" if given_dataset else "env"
        if self.source not in SOURCES:
            raise ValueError(f"--source must be one of {list(SOURCES)}, got {self.source!r}")
        if self.source == "dataset" and not given_dataset:
            raise ValueError("--source=dataset needs --dataset.root and/or --dataset.repo_id")
        if self.source == "dataset" and self.env != default_env():
            raise ValueError("--env.* flags apply to --source=env only")
        listed = isinstance(self.episodes, list)
        if listed and (self.source != "dataset" or not self.episodes or min(self.episodes) < 0):
            raise ValueError(f"a list of --episodes are dataset episode indices >= 0, got {self.episodes}")
        for name in ("episodes", "max_steps", "batch_size", "k", "hidden_samples"):
            value = getattr(self, name)
            if isinstance(value, int) and value < 1:
                raise ValueError(f"--{name} must be >= 1, got {value}")
        if self.source == "env" and self.max_steps is not None:
            # As `--env.episode_length=<max_steps>` would: the env config's own checks see the value.
            self.env = dataclasses.replace(self.env, episode_length=self.max_steps)


def _label(loaded, requested: str | None, taken: Sequence[str]) -> str:
    label = requested or LABELS.get(getattr(loaded.policy.config, "load_balancing", ""), "MEAT")
    while label in taken:
        label += " (2)"
    return label


def _collect(loaded, config: RoutingConfig):
    from lerobot_meat.routing import sources  # noqa: PLC0415 - torch, lerobot's datasets

    if config.source == "dataset":
        dataset = config.dataset
        return sources.replay_dataset(
            loaded,
            dataset.resolved_repo_id(),
            dataset.root,
            episodes=config.episodes,
            max_steps=config.max_steps,
            batch_size=config.batch_size,
            phase_column=dataset.phase_column,
            phase_names=dataset.phase_names,
            gripper_phases=dataset.gripper_phases,
            video_backend=dataset.video_backend,
            hidden_samples=config.hidden_samples,
            seed=config.seed,
            progress_bar=config.progress,
        )
    return sources.rollout_env(
        loaded,
        config.env,
        n_episodes=config.episodes or 1,
        seed=config.seed,
        hidden_samples=config.hidden_samples,
        progress_bar=config.progress,
    )


def _summary_line(label: str, result: dict) -> str:
    mean = result["mean"]

    def pct(x):
        return "n/a" if x is None or not math.isfinite(x) else f"{100 * x:.1f}%"

    def pp(x):
        return "n/a" if x is None or not math.isfinite(x) else f"{100 * x:+.1f} pp"

    def num(x):
        return "n/a" if x is None or not math.isfinite(x) else f"{x:.3f}"

    return (
        f"{label:>14}: {result['n_records']} records, {len(result['layers'])} MoE layers | "
        f"entropy {num(mean['normalized_entropy'])}  eff. experts {num(mean['effective_experts'])}  "
        f"KL {num(mean['kl_to_uniform'])}  NN agree {pct(mean['nn_agreement'])}  "
        f"lift {pp(mean['lift'])}  phase NMI {num(mean['phase_nmi'])}  switch {pct(mean['switch_rate'])}"
    )


def routing_report(config: RoutingConfig) -> None:
    from lerobot_meat.routing import report, sources  # noqa: PLC0415 - torch, matplotlib

    output_dir = Path(config.output_dir)
    try:
        inputs = [config.policy.path, config.compare, config.dataset.root]
        check_outside_inputs(output_dir, inputs, "--output_dir")
    except OutputConflictError as error:
        raise CommandError(str(error)) from error
    paths = [(config.policy.path, config.label)]
    if config.compare:
        paths.append((config.compare, config.compare_label))
    models: dict = {}
    source_info: dict = {}
    for path, requested in paths:
        try:
            loaded = sources.load_policy(path, config.policy.device)
        except sources.PolicyPathError as error:
            raise CommandError(f"--policy.path / --compare: {error}") from None
        label = _label(loaded, requested, list(models))
        try:
            recorder, source_info = _collect(loaded, config)
        except sources.DatasetFlagError as error:
            raise CommandError(str(error)) from None
        records = recorder.records()
        model_dir = output_dir / report.slug(label) if config.compare else output_dir
        result = report.write_report(
            records,
            model_dir,
            label=label,
            source={**source_info, "policy": str(path)},
            k=config.k,
            layer=config.layer,
        )
        models[label] = (records, result)
    if config.compare:
        report.write_comparison(models, output_dir, source_info)

    print(f"\nMEAT routing report ({config.source}) written to {output_dir}/")
    for label, (_, result) in models.items():
        print(_summary_line(label, result))
        excluded = [result["layers"][n]["name"] for n in result["excluded_saturated"]]
        if excluded:
            print(
                f"{'':>16}saturated (Appendix B, left out of the representative table): {', '.join(excluded)}"
            )
    print(f"Tables: table3.md, layers.md; figures: fig6/7/8/10_*.png; report: {output_dir / 'report.md'}")


@dataclass(frozen=True)
class RoutingCommand(Command[RoutingConfig]):
    """A `Command` that names a missing `--env.type` (draccus says "Expected a dict with a 'type' key")."""

    def parse(self, argv: Sequence[str]) -> RoutingConfig:
        names = [arg.partition("=")[0] for arg in argv]
        if "--env.type" not in names and any(name.startswith("--env.") for name in names):
            raise CommandError(
                "--env.type is required with other --env.* flags: it picks the env they configure, as in "
                "lerobot-eval (e.g. --env.type=aloha --env.task=AlohaInsertion-v0)"
            )
        return super().parse(argv)


COMMAND = RoutingCommand(
    prog="lerobot-meat-routing",
    config_class=RoutingConfig,
    run=routing_report,
    description="Routing statistics and figures of a MEAT checkpoint (Table 3, Tables 6/7, Figs. 6-10).",
    exit_status="exit status: 0 when the report is written, 2 for a bad flag, checkpoint, dataset or an "
    "--output_dir that is, contains or lies inside an input (one line), 130 on Ctrl-C.",
    interrupted="interrupted; --output_dir may hold part of a report",
)


def main(argv: Sequence[str] | None = None) -> int:
    os.environ.setdefault("MUJOCO_GL", "egl")  # gym-aloha renders on CPU only through EGL here
    from lerobot.utils.import_utils import register_third_party_plugins  # noqa: PLC0415

    # As lerobot-eval does, before its flags are parsed: plugins may register policy and env types.
    register_third_party_plugins()
    return COMMAND.main(argv)


if __name__ == "__main__":
    sys.exit(main())
