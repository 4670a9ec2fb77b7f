"""How every `lerobot-meat-*` command reads its flags: LeRobot's flag language.

Each command (or subcommand) is one typed config dataclass parsed by draccus, as LeRobot's own scripts are:
dotted groups (`--dataset.root=DIR`, `--policy.path=DIR`), underscores (`--output_dir`, `--batch_size`), lists
in brackets (`--cameras='[top,front]'`, `--efforts='[2,1]'`), booleans with a value (`--overwrite=true`) and a
whole config from a file (`--config_path=FILE.yaml`, flags on top of it). A config validates itself in
`__post_init__`; what it refuses there, and what the command refuses later with `CommandError`, ends the
command with one line on stderr, `<prog>: error: <why>`, and exit status 2.

One spelling per concept, across the commands:

| concept | spelling |
|---|---|
| where output goes | `--output_dir` (a dataset: `--dataset.root` / `--dataset.repo_id`) |
| image size | `--image_height`, `--image_width` |
| cameras | `--cameras='[top,front]'` |
| episodes | `--dataset.num_episodes` when recording, `--episodes` when reading |
| seeds | `--seed` (a base seed), `--seeds='[0,1,2]'` (a list) |
| a checkpoint | `--policy.path` (upcycling's source: `--act.path`) |
"""

from __future__ import annotations

import argparse
import re
import sys
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Generic, TypeVar

Config = TypeVar("Config")

EXIT_STATUS = "exit status: 0 when done, 2 for a bad flag or input (one line), 130 on Ctrl-C"


class CommandError(Exception):
    """Bad input found once the flags are parsed (a missing file, an output inside an input): exit 2."""


@dataclass
class PolicyPathConfig:
    """`--policy.path`, `--policy.device`: a trained policy to load, as lerobot-eval takes it."""

    path: str | None = None  # a pretrained_model folder or a Hub repo id
    device: str = "cpu"


@dataclass
class DatasetConfig:
    """`--dataset.repo_id`, `--dataset.root`: a LeRobotDataset to read, as lerobot-train takes it."""

    repo_id: str | None = None  # default: local/<the root's folder name>
    root: Path | None = None

    def resolved_repo_id(self) -> str:
        if self.repo_id is not None:
            return self.repo_id
        if self.root is None:
            raise CommandError("--dataset.repo_id or --dataset.root is required")
        return f"local/{Path(self.root).name}"


@dataclass
class DatasetRecordConfig(DatasetConfig):
    """`--dataset.root`, `--dataset.repo_id`, `--dataset.num_episodes`: a LeRobotDataset to write, as
    lerobot-record takes it. The root is required: these commands write a local dataset, not the Hub cache."""

    num_episodes: int | None = None  # the episodes to write (default: the command's)

    def __post_init__(self) -> None:
        if self.root is None:
            raise ValueError("--dataset.root is required: where to write the dataset")
        if self.num_episodes is not None and self.num_episodes < 1:
            raise ValueError(f"--dataset.num_episodes must be >= 1, got {self.num_episodes}")


@dataclass
class PhasedDatasetConfig(DatasetConfig):
    """`--dataset.phase_column` too: a LeRobotDataset read with its per-frame phase labels, as the held-out
    chunk error and the routing report read one."""

    phase_column: str | None = None  # the per-frame phase label column (default: phase_index, ... if present)


def _innermost_message(error: BaseException) -> str:
    """The message of the error that started it: draccus wraps a config's own `__post_init__` refusal in
    "Couldn't instantiate class ...", which names neither the field nor what is allowed."""
    while error.__cause__ is not None and str(error).startswith("Couldn't instantiate"):
        error = error.__cause__
    text = str(error).strip()
    if not text:
        return type(error).__name__
    lines = [line.strip() for line in text.splitlines() if line.strip()]
    first = lines[0]
    if first.endswith(":") and len(lines) > 1:  # "Could not decode the value into any of the given types:"
        first = f"{first} {lines[1]}"
    if first.startswith("Missing required field(s)"):  # "... for StagesConfig": the class means nothing here
        first = first.partition(" for ")[0]
    # draccus names a field as `dataset.root`: say it as the flag the user typed.
    return re.sub(r"`([A-Za-z_][\w.]*)`", r"--\1", first)


def _yaml_message(error: BaseException) -> str:
    """What a value draccus cannot read as YAML says: the value, what is wrong, and how to quote it."""
    mark = getattr(error, "problem_mark", None)
    value = getattr(mark, "buffer", "").rstrip("\0") if mark is not None else ""
    problem = getattr(error, "problem", None) or str(error).splitlines()[0]
    return (
        f"the value {value!r} is not valid YAML ({problem}); quote an item that starts with *, &, ! or %, "
        "e.g. \"['*/meat/*']\""
    )


@dataclass(frozen=True)
class Command(Generic[Config]):
    """A command: its name, its config dataclass, what it does with a parsed config, and its help text.

    `run` returns the exit status (None means 0), raises `CommandError` for bad input (2); Ctrl-C gives 130.
    """

    prog: str
    config_class: type[Config]
    run: Callable[[Config], int | None]
    description: str
    exit_status: str = EXIT_STATUS
    interrupted: str = "interrupted"  # what Ctrl-C leaves behind, said on stderr

    def parser(self):
        from draccus.argparsing import ArgumentParser  # noqa: PLC0415 - a command's help needs no draccus

        return ArgumentParser(
            self.config_class,
            prog=self.prog,
            description=self.description,
            epilog=self.exit_status,
            exit_on_error=False,
            allow_abbrev=False,  # `--output` must not pass for `--output_dir`
        )

    def parse(self, argv: Sequence[str]) -> Config:
        """The config the flags describe; `CommandError` naming the flag when they describe none."""
        import yaml  # noqa: PLC0415 - draccus's own dependency
        from draccus.utils import DraccusException  # noqa: PLC0415

        try:
            return self.parser().parse_args(list(argv))
        except (DraccusException, argparse.ArgumentError, ValueError, TypeError, OSError) as error:
            raise CommandError(_innermost_message(error)) from error
        except yaml.YAMLError as error:
            # draccus reads a list or mapping value as YAML: `--only=[*/meat/*]` starts an alias there.
            raise CommandError(_yaml_message(error)) from error

    def main(self, argv: Sequence[str] | None = None) -> int:
        argv = sys.argv[1:] if argv is None else list(argv)
        try:
            status = self.run(self.parse(argv))
        except CommandError as error:
            print(f"{self.prog}: error: {error}", file=sys.stderr)
            return 2
        except KeyboardInterrupt:
            print(f"{self.prog}: {self.interrupted}", file=sys.stderr)
            return 130
        return 0 if status is None else status


@dataclass(frozen=True)
class Subcommands:
    """A command whose first word picks one of several `Command`s, each with its own config dataclass."""

    prog: str
    description: str
    commands: Mapping[str, Command]
    exit_status: str = EXIT_STATUS

    def usage(self) -> str:
        names = ",".join(self.commands)
        lines = [f"usage: {self.prog} {{{names}}} [--flag=value ...]", "", self.description, ""]
        lines += [f"  {name:<12} {command.description}" for name, command in self.commands.items()]
        lines += ["", f"`{self.prog} <subcommand> --help` lists a subcommand's flags.", "", self.exit_status]
        return "\n".join(lines)

    def command(self, argv: Sequence[str]) -> tuple[Command, list[str]]:
        """The subcommand the first word names, and the flags after it."""
        if not argv or argv[0] not in self.commands:
            given = f"invalid choice: {argv[0]!r}" if argv else "a subcommand is required"
            raise CommandError(f"{given} (choose from {', '.join(self.commands)})")
        return self.commands[argv[0]], list(argv[1:])

    def main(self, argv: Sequence[str] | None = None) -> int:
        argv = sys.argv[1:] if argv is None else list(argv)
        if argv[:1] in (["-h"], ["--help"]):
            print(self.usage())
            return 0
        try:
            command, rest = self.command(argv)
        except CommandError as error:
            print(f"{self.prog}: error: {error}", file=sys.stderr)
            return 2
        return command.main(rest)


def subcommand(prog: str, name: str) -> str:
    """The name a subcommand's messages and help go by: `lerobot-meat-trials add`."""
    return f"{prog} {name}"
