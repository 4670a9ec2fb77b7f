"""`lerobot-meat-routing`: one command from a MEAT checkpoint to the paper's routing report.

    lerobot-meat-routing --policy.path=outputs/train/meat/checkpoints/last/pretrained_model \\
        --source=dataset --dataset.repo_id=local/aloha --dataset.root=data/aloha --episodes=5 \\
        --output-dir=outputs/routing

    lerobot-meat-routing --policy.path=... --compare=<aux-free checkpoint> \\
        --source=env --env.type=aloha_fast --env.task=AlohaTransferCube-v0 --episodes=10 --output-dir=...

Flags follow the lab's one style: what LeRobot configures keeps LeRobot's dotted names (`--policy.path`,
`--dataset.root`, and every `--env.<field>`, parsed by draccus into the env type's `EnvConfig` exactly as
`lerobot-eval` parses them); the command's own options are dashed (`--output-dir`).

A thin wrapper: loading is `sources.load_policy`, collection `sources.replay_dataset` / `sources.rollout_env`,
analysis and files `report.write_report` / `report.write_comparison`.
"""

import argparse
import math
import os
import sys
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from lerobot_meat.outputs import OutputConflictError, check_outside_inputs
from lerobot_meat.tasks import TASKS

LABELS = {"aux_loss": "MEAT", "aux_free": "Aux-free", "none": "No balancing"}


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="lerobot-meat-routing",
        description="Routing statistics and figures of a MEAT checkpoint (Table 3, Tables 6/7, Figs. 6-10).",
        epilog="exit status: 0 when the report is written, 2 for a bad flag, checkpoint, dataset or an "
        "--output-dir that is, contains or lies inside an input (one line), 130 on Ctrl-C.",
    )
    parser.add_argument(
        "--policy.path",
        dest="policy_path",
        required=True,
        help="checkpoint dir (.../pretrained_model) or Hub repo id",
    )
    parser.add_argument("--compare", default=None, help="a second checkpoint reported side by side (Table 3)")
    parser.add_argument("--label", default=None, help="name of the first model (default from its balancing)")
    parser.add_argument("--compare-label", default=None, help="name of the --compare model")
    parser.add_argument(
        "--source",
        choices=("dataset", "env"),
        default=None,
        help="replay a LeRobotDataset or roll out in simulation (default: dataset if given)",
    )
    parser.add_argument("--dataset.repo_id", dest="dataset_repo_id", default=None)
    parser.add_argument("--dataset.root", dest="dataset_root", default=None)
    parser.add_argument(
        "--dataset.phase_column",
        dest="phase_column",
        default=None,
        help="per-frame phase label column (default: phase_index, phase, ... if present)",
    )
    parser.add_argument(
        "--dataset.phase_names",
        dest="phase_names",
        default=None,
        help="comma-separated names of the phase labels 0, 1, ...",
    )
    parser.add_argument(
        "--dataset.gripper_phases",
        dest="gripper_phases",
        action="store_true",
        help="no phase column: label frames by the grasp cycles of observation.state's gripper.pos "
        "(0 open, 1 closed): reach_1, hold_1, reach_2, ...",
    )
    parser.add_argument(
        "--dataset.video_backend",
        dest="video_backend",
        choices=("pyav", "torchcodec", "video_reader"),
        default=None,
        help="video decoder of a dataset with videos: pyav or torchcodec (default: LeRobot's)",
    )
    # `--env.<field>=<value>` flags (default: DEFAULT_ENV_FLAGS) are not argparse options:
    # `parse_env_config` hands them to draccus.
    parser.add_argument(
        "--episodes",
        type=int,
        default=None,
        help="dataset: the first N episodes (default all); env: N rollouts (default 1)",
    )
    parser.add_argument(
        "--max-steps",
        type=int,
        default=None,
        help="steps (frames) per episode at most; for env it overrides --env.episode_length",
    )
    parser.add_argument("--batch-size", type=int, default=8, help="frames per forward pass in dataset replay")
    parser.add_argument("--output-dir", default="outputs/routing")
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--seed", type=int, default=0, help="env seeds seed, seed+1, ...; reservoir sampling")
    parser.add_argument("--k", type=int, default=5, help="nearest neighbours for NN agreement / cosine")
    parser.add_argument(
        "--layer",
        default=None,
        help="layer of the Fig. 10 PCA, e.g. decoder.6 (default: the last decoder layer)",
    )
    parser.add_argument(
        "--hidden-samples",
        type=int,
        default=2000,
        help="tokens per layer whose hidden state is kept for the PCA (reservoir sample)",
    )
    parser.add_argument("--no-progress", action="store_true", help="no progress bars")
    return parser


def _label(loaded, requested: str | None, taken: Sequence[str]) -> str:
    label = requested or LABELS.get(getattr(loaded.policy.config, "load_balancing", ""), "MEAT")
    while label in taken:
        label += " (2)"
    return label


def _collect(loaded, args):
    from lerobot_meat.routing import sources

    if args.source == "dataset":
        if args.dataset_root is None and args.dataset_repo_id is None:
            raise RoutingInputError("--source=dataset needs --dataset.root and/or --dataset.repo_id")
        repo_id = args.dataset_repo_id or f"local/{Path(args.dataset_root).name}"
        names = args.phase_names.split(",") if args.phase_names else None
        return sources.replay_dataset(
            loaded,
            repo_id,
            args.dataset_root,
            episodes=args.episodes,
            max_steps=args.max_steps,
            batch_size=args.batch_size,
            phase_column=args.phase_column,
            phase_names=names,
            gripper_phases=args.gripper_phases,
            video_backend=args.video_backend,
            hidden_samples=args.hidden_samples,
            seed=args.seed,
            progress_bar=not args.no_progress,
        )
    return sources.rollout_env(
        loaded,
        args.env_config,
        n_episodes=args.episodes or 1,
        seed=args.seed,
        hidden_samples=args.hidden_samples,
        progress_bar=not args.no_progress,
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


DEFAULT_ENV_FLAGS = ("--env.type=aloha", f"--env.task={TASKS['transfer_cube'].gym_id}")


def parse_env_config(env_flags: Sequence[str], max_steps: int | None = None) -> Any:
    """The `EnvConfig` that `--env.<field>=<value>` flags describe, parsed by draccus as lerobot-eval does.

    The env types that plugins register must be registered first (`register_third_party_plugins`).

    Raises:
        RoutingInputError: with one line naming the bad flag or field.
    """
    import draccus  # noqa: PLC0415
    from lerobot.envs.configs import EnvConfig  # noqa: PLC0415

    @dataclass
    class _EnvFlags:
        env: EnvConfig

    given = {flag.partition("=")[0] for flag in env_flags}
    flags = [flag for flag in DEFAULT_ENV_FLAGS if flag.partition("=")[0] not in given]
    if "--env.type" in given and "--env.task" not in given:
        flags = []  # another env type: its own default task
    flags += list(env_flags)
    if max_steps is not None:
        flags.append(f"--env.episode_length={max_steps}")
    try:
        return draccus.parse(config_class=_EnvFlags, args=flags).env
    except draccus.utils.ParsingError as error:
        cause = error.__cause__ or error.__context__
        raise RoutingInputError(f"bad --env flags {flags}: {cause or error}") from None


class RoutingInputError(ValueError):
    """A bad flag, checkpoint or dataset, found before or while reading it: one line, exit status 2."""


def main(argv: Sequence[str] | None = None) -> int:
    """Exit status 0 when the report is written, 2 for a bad flag, path or dataset (one line), 130 on
    Ctrl-C."""
    try:
        return _report(argv)
    except (RoutingInputError, OutputConflictError) as error:
        print(f"lerobot-meat-routing: {error}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("lerobot-meat-routing: interrupted; --output-dir may hold part of a report", file=sys.stderr)
        return 130


def _report(argv: Sequence[str] | None) -> int:
    parser = build_parser()
    args, extra = parser.parse_known_args(argv)
    unknown = [item for item in extra if not (item.startswith("--env.") and "=" in item)]
    if unknown:
        parser.error(f"unrecognized arguments: {' '.join(unknown)}")
    os.environ.setdefault("MUJOCO_GL", "egl")  # gym-aloha renders on CPU only through EGL here
    if args.source is None:
        args.source = "dataset" if (args.dataset_root or args.dataset_repo_id) else "env"

    from lerobot.utils.import_utils import register_third_party_plugins

    from lerobot_meat.routing import report, sources

    # As lerobot-eval does: plugins may register policy and env types (e.g. an `aloha_fast` env).
    register_third_party_plugins()
    if args.source == "dataset" and extra:
        parser.error(f"--env.* flags apply to --source=env only, got {' '.join(extra)}")
    args.env_config = parse_env_config(extra, args.max_steps) if args.source == "env" else None
    output_dir = Path(args.output_dir)
    check_outside_inputs(output_dir, [args.policy_path, args.compare, args.dataset_root], "--output-dir")
    paths = [(args.policy_path, args.label)] + ([(args.compare, args.compare_label)] if args.compare else [])
    models: dict = {}
    source_info: dict = {}
    for path, requested in paths:
        try:
            loaded = sources.load_policy(path, args.device)
        except sources.PolicyPathError as error:
            raise RoutingInputError(f"--policy.path / --compare: {error}") from None
        label = _label(loaded, requested, list(models))
        try:
            recorder, source_info = _collect(loaded, args)
        except sources.DatasetFlagError as error:
            raise RoutingInputError(str(error)) from None
        records = recorder.records()
        model_dir = output_dir / report.slug(label) if args.compare else output_dir
        result = report.write_report(
            records,
            model_dir,
            label=label,
            source={**source_info, "policy": str(path)},
            k=args.k,
            layer=args.layer,
        )
        models[label] = (records, result)
    if args.compare:
        report.write_comparison(models, output_dir, source_info)

    print(f"\nMEAT routing report ({args.source}) written to {output_dir}/")
    for label, (_, result) in models.items():
        print(_summary_line(label, result))
        excluded = [result["layers"][n]["name"] for n in result["excluded_saturated"]]
        if excluded:
            print(
                f"{'':>16}saturated (Appendix B, left out of the representative table): {', '.join(excluded)}"
            )
    print(f"Tables: table3.md, layers.md; figures: fig6/7/8/10_*.png; report: {output_dir / 'report.md'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
