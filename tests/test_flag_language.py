"""Every `lerobot-meat-*` command and subcommand speaks one flag language (README, "Flags follow LeRobot's own
language"): each is a `Command` whose config dataclass draccus parses, and one concept has one spelling.

The flags are read from the config classes themselves, walked into their nested groups; a registry field
(`--env`, LeRobot's `EnvConfig`) is LeRobot's own and is not walked.
"""

from __future__ import annotations

import dataclasses
import importlib
import re
import sys
import types
import typing
from pathlib import Path

import pytest

from lerobot_meat.command_line import Command, Subcommands

if sys.version_info >= (3, 11):
    import tomllib
else:  # pytest's own dependency before 3.11
    import tomli as tomllib

ROOT = Path(__file__).resolve().parents[1]
SCRIPTS: dict[str, str] = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["scripts"]
LEROBOT_SCRIPTS = {"lerobot-meat-policy-server"}  # runs LeRobot's own draccus `serve` and its config


def _commands() -> list[Command]:
    commands = []
    for script, target in sorted(SCRIPTS.items()):
        if script in LEROBOT_SCRIPTS:
            continue
        command = importlib.import_module(target.partition(":")[0]).COMMAND
        assert isinstance(command, Command | Subcommands), f"{script}: COMMAND is a {type(command)}"
        commands.extend(command.commands.values() if isinstance(command, Subcommands) else [command])
    return commands


COMMANDS = _commands()


def _is_registry(cls: type) -> bool:
    return hasattr(cls, "get_choice_class")


def flags(config_class: type, prefix: str = "") -> dict[str, typing.Any]:
    """Every flag a config class takes, `dataset.root` -> its annotation, nested groups walked."""
    found = {}
    hints = typing.get_type_hints(config_class)
    for field in dataclasses.fields(config_class):
        if not field.init:
            continue
        name, annotation = f"{prefix}{field.name}", hints[field.name]
        members = [m for m in typing.get_args(annotation) or (annotation,) if isinstance(m, type)]
        groups = [m for m in members if dataclasses.is_dataclass(m) and not _is_registry(m)]
        if groups:
            for group in groups:
                found.update(flags(group, f"{name}."))
        else:
            found[name] = annotation
    return found


FLAGS = {command.prog: flags(command.config_class) for command in COMMANDS}
CASES = [(prog, flag) for prog, names in FLAGS.items() for flag in names]


def _leaf(flag: str) -> str:
    return flag.rpartition(".")[2]


def _base(annotation) -> set:
    """The types an annotation allows, `None` left out, generics reduced to their origin."""
    union = typing.get_origin(annotation) in (typing.Union, types.UnionType)
    members = typing.get_args(annotation) if union else (annotation,)
    return {typing.get_origin(m) or m for m in members if m is not type(None)}


def test_every_command_is_a_config_dataclass():
    assert len(COMMANDS) >= 14  # the subcommands of experiment, chunk-error and trials counted one by one
    for command in COMMANDS:
        assert dataclasses.is_dataclass(command.config_class), command.prog


@pytest.mark.parametrize("command", COMMANDS, ids=[command.prog for command in COMMANDS])
def test_every_command_states_its_exit_status_in_its_help(command):
    epilog = " ".join(command.exit_status.split())
    assert "exit status: 0" in epilog and re.search(r"\b2 for (a )?bad", epilog), epilog
    assert epilog in " ".join(command.parser().parser.format_help().split()), "--help leaves it out"


# Names that spell a concept of the table the other way.
WRONG = {
    "output": "output_dir",
    "out": "output_dir",
    "output_path": "output_dir",
    "output_file": "output_dir",
    "out_dir": "output_dir",
    "dst": "output_dir",
    "destination": "output_dir",
    "image_size": "image_height / image_width",
    "resolution": "image_height / image_width",
    "camera": "cameras",
    "n_episodes": "episodes (reading) or dataset.num_episodes (recording)",
    "max_episodes": "episodes",
    "num_seeds": "seeds (a list) or seed (a base seed)",
    "n_seeds": "seeds (a list) or seed (a base seed)",
    "base_seed": "seed",
    "checkpoint": "policy.path",
    "checkpoint_path": "policy.path",
    "policy_path": "policy.path",
    "model_path": "policy.path",
}


@pytest.mark.parametrize(("prog", "flag"), CASES, ids=[f"{prog}:{flag}" for prog, flag in CASES])
def test_one_spelling_per_concept(prog, flag):
    leaf, annotation = _leaf(flag), FLAGS[prog][flag]
    assert leaf not in WRONG, f"{prog} --{flag}: the table's spelling is --{WRONG[leaf]}"
    assert "-" not in flag and flag == flag.lower(), f"{prog} --{flag}: underscores, lower case"
    if leaf.startswith("output"):
        assert flag == "output_dir", f"{prog} --{flag}: output goes to --output_dir"
    if leaf == "num_episodes":
        assert flag == "dataset.num_episodes", f"{prog} --{flag}: recording counts --dataset.num_episodes"
    if leaf == "path":
        assert flag in ("policy.path", "act.path"), f"{prog} --{flag}: a checkpoint is --policy.path"
    if leaf == "seed":
        assert _base(annotation) == {int}, f"{prog} --seed: one int (a list is --seeds)"
    if leaf == "seeds":
        assert _list_of(annotation, int), f"{prog} --seeds: a list of ints"
    if leaf == "cameras":
        assert _list_of(annotation, str), f"{prog} --cameras: a list of names"
    if "image" in leaf and ("height" in leaf or "width" in leaf):
        assert leaf in ("image_height", "image_width"), f"{prog} --{flag}: --image_height / --image_width"


def _list_of(annotation, item: type) -> bool:
    members = [annotation, *typing.get_args(annotation)]
    return any(typing.get_origin(m) is list and typing.get_args(m) == (item,) for m in members)


@pytest.mark.parametrize("prog", sorted(FLAGS))
def test_image_size_comes_in_pairs(prog):
    names = {_leaf(flag) for flag in FLAGS[prog]}
    assert ("image_height" in names) == ("image_width" in names), prog


@pytest.mark.parametrize("prog", sorted(FLAGS))
def test_a_device_is_the_policys(prog):
    """Where a command loads a policy, its device is `--policy.device`, as lerobot-eval's."""
    if "policy.path" in FLAGS[prog]:
        assert "device" not in FLAGS[prog], f"{prog}: --device; the policy's device is --policy.device"
