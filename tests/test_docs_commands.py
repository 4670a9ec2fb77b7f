"""Every `lerobot-meat-*` command line of the README and docs/ parses with that command's own parser.

The docs are where people copy the lab's commands from; a flag renamed in the code but not in the docs fails
only for the reader. Each command line of a fenced code block is split as the shell splits it, its command
looked up in pyproject's `[project.scripts]`, and its subcommand and flag names parsed by the command's
`build_parser()`; values are left unparsed (they are placeholders, `$VAR`s or paths that do not exist here),
so nothing runs. `lerobot-meat-routing`'s `--env.*` flags go to draccus, so their names are walked through
the env config's dataclass fields instead.
"""

from __future__ import annotations

import argparse
import contextlib
import importlib
import io
import re
import shlex
import sys
from collections.abc import Callable, Iterator
from dataclasses import dataclass, make_dataclass
from pathlib import Path

import pytest

if sys.version_info >= (3, 11):
    import tomllib
else:  # pytest's own dependency before 3.11
    import tomli as tomllib

ROOT = Path(__file__).resolve().parents[1]
DOCS = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md")), *sorted((ROOT / "docs").glob("*/*.md"))]
SCRIPTS: dict[str, str] = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["scripts"]
PREFIX = "lerobot-meat-"
FENCE = re.compile(r"^\s*(`{3,}|~{3,})")
# `<run>`, `<meat checkpoint or hub id>`: one value, whatever it holds (not a shell redirection: no space
# after `<`).
PLACEHOLDER = re.compile(r"<[^<>\s][^<>]*>")
ASSIGNMENT = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*=")
SEPARATORS = {";", "&&", "||", "|", "&"}
SHELL_WORDS = {"do", "then", "else", "time", "nohup", "env"}  # what may stand before a command


@dataclass(frozen=True)
class DocCommand:
    """One command line of the docs: where it starts and its words."""

    where: str  # file:line
    argv: tuple[str, ...]


def fenced_lines(text: str) -> Iterator[tuple[int, str]]:
    """(first line number, line) of each line inside a fenced code block, lines continued with a trailing
    backslash joined."""
    fence, pending, start = None, "", 0
    for number, line in enumerate(text.splitlines(), 1):
        match = FENCE.match(line)
        if match and fence is None:
            fence = match.group(1)
            continue
        if match and line.strip() == fence[0] * len(line.strip()) and len(line.strip()) >= len(fence):
            fence, pending = None, ""
            continue
        if fence is None:
            continue
        if line.rstrip().endswith("\\"):
            start = start if pending else number
            pending += line.rstrip()[:-1] + " "
            continue
        yield (start if pending else number), pending + line
        pending = ""


def _without_usage_brackets(tokens: Iterator[str]) -> Iterator[str]:
    """`[--format json]` as `--format json`: a usage line's optional flags are checked as if given."""
    depth = 0
    for token in tokens:
        if token.startswith("[-"):
            token, depth = token[1:], depth + 1
        if depth and token.endswith("]") and token.count("[") < token.count("]"):
            token, depth = token[:-1], depth - 1
        yield token


def commands_in(line: str) -> Iterator[tuple[str, ...]]:
    """The `lerobot-meat-*` commands of one shell line: after `VAR=value` prefixes, in any segment between
    `;`, `&&`, `|`, ...; other lines (a tree, prose in a block) give none."""
    if PREFIX not in line:
        return
    lexer = shlex.shlex(PLACEHOLDER.sub("PLACEHOLDER", line), posix=True, punctuation_chars=True)
    lexer.whitespace_split = True
    segment: list[str] = []
    for token in [*_without_usage_brackets(lexer), ";"]:
        if token not in SEPARATORS:
            segment.append(token)
            continue
        while segment and (ASSIGNMENT.match(segment[0]) or segment[0] in SHELL_WORDS):
            segment.pop(0)
        if segment and segment[0].startswith(PREFIX):
            yield tuple(segment)
        segment = []


def doc_commands(path: Path, text: str | None = None) -> list[DocCommand]:
    """The commands of a Markdown file (or of `text`, named after `path`), each where its line starts."""
    text = path.read_text() if text is None else text
    name = path.relative_to(ROOT) if path.is_absolute() else path
    return [
        DocCommand(f"{name}:{number}", argv)
        for number, line in fenced_lines(text)
        for argv in commands_in(line)
    ]


def _values_unparsed(parser: argparse.ArgumentParser) -> argparse.ArgumentParser:
    """The parser, taking any value: no types, no choices of a flag's value (a positional's choices, a
    subcommand or a source format, stay), no abbreviated flag names."""
    parser.allow_abbrev = False
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for subparser in action.choices.values():
                _values_unparsed(subparser)
            continue
        action.type = None
        if action.option_strings:
            action.choices = None
    return parser


def _routing_env_flags(extra: list[str]) -> str | None:
    """`lerobot-meat-routing`'s `--env.<field>=<value>` flags, by name, against the env type they pick (as its
    `parse_env_config` hands them to draccus)."""
    from lerobot.envs.configs import EnvConfig

    import lerobot_meat.envs.configs  # noqa: F401 - the lab's env types, as the command registers them
    from lerobot_meat.experiments.flag_fields import FieldError, check_path, flag_path, flag_types
    from lerobot_meat.routing.cli import DEFAULT_ENV_FLAGS

    env_flags = make_dataclass("EnvFlags", [("env", EnvConfig)])  # as `parse_env_config` parses them
    unknown = [item for item in extra if not (item.startswith("--env.") and "=" in item)]
    if unknown:
        return f"unrecognized arguments: {' '.join(unknown)}"
    chosen = flag_types([*DEFAULT_ENV_FLAGS, *extra])
    for flag in extra:
        try:
            check_path(env_flags, flag_path(flag), chosen)
        except FieldError as error:
            return f"{flag}: {error}"
    return None


def _policy_server_flags(args: list[str]) -> str | None:
    """`lerobot-meat-policy-server` runs LeRobot 0.4's draccus `serve`: its flags are `PolicyServerConfig`'s
    fields. LeRobot 0.7 has no such server (the command says so): there only the flag form is checked."""
    from lerobot_meat.experiments.flag_fields import FieldError, check_path, flag_path

    malformed = [arg for arg in args if not (arg.startswith("--") and "=" in arg)]
    if malformed:
        return f"not --field=value: {' '.join(malformed)}"
    try:
        from lerobot.async_inference.configs import PolicyServerConfig
    except ModuleNotFoundError:  # LeRobot 0.7
        return None
    for arg in args:
        try:
            check_path(PolicyServerConfig, flag_path(arg), {})
        except FieldError as error:
            return f"{arg}: {error}"
    return None


# Commands whose parser leaves flags to another parser: what checks those.
OTHER_FLAGS: dict[str, Callable[[list[str]], str | None]] = {"lerobot-meat-routing": _routing_env_flags}
# Commands that are LeRobot's draccus scripts: what checks their flags.
DRACCUS_FLAGS: dict[str, Callable[[list[str]], str | None]] = {
    "lerobot-meat-policy-server": _policy_server_flags
}


def command_error(argv: tuple[str, ...]) -> str | None:
    """Why the command's own parser refuses the command line's subcommand or flag names, or None."""
    script, args = argv[0], list(argv[1:])
    if script not in SCRIPTS:
        return f"{script} is not a console script of pyproject.toml (one of {sorted(SCRIPTS)})"
    if script in DRACCUS_FLAGS:
        return DRACCUS_FLAGS[script](args)
    module = importlib.import_module(SCRIPTS[script].partition(":")[0])
    parser = _values_unparsed(module.build_parser())
    stderr = io.StringIO()
    try:
        with contextlib.redirect_stderr(stderr):
            if script in OTHER_FLAGS:
                _, extra = parser.parse_known_args(args)
                return OTHER_FLAGS[script](extra)
            parser.parse_args(args)
    except SystemExit as exit_:
        if exit_.code == 0:  # --help
            return None
        return stderr.getvalue().strip().splitlines()[-1]
    return None


COMMANDS = [command for path in DOCS for command in doc_commands(path)]


def test_the_docs_have_commands():
    assert len(COMMANDS) > 30  # the extraction finds them: a broken one would make every case vanish


@pytest.mark.parametrize("command", COMMANDS, ids=[command.where for command in COMMANDS])
def test_a_docs_command_parses(command):
    error = command_error(command.argv)
    assert error is None, f"{command.where}: {shlex.join(command.argv)}\n{error}"


def test_commands_are_extracted_as_the_shell_splits_them():
    text = "\n".join(
        [
            "lerobot-meat-scripted is named in prose, outside a block",
            "```bash",
            "HF_HUB_OFFLINE=1 MUJOCO_GL=egl lerobot-meat-experiment run plan.yaml \\",
            "    --only 'transfer_cube/*/*'   # a comment",
            'for run in act meat; do lerobot-meat-experiment run plan.yaml --only "t/$run"; done',
            "lerobot-meat-routing --policy.path=<meat checkpoint or hub id> --episodes=5",
            "  upcycling/    a MEAT checkpoint from an ACT checkpoint, lerobot-meat-upcycle",
            "```",
        ]
    )
    commands = doc_commands(Path("doc.md"), text)
    assert commands == [
        DocCommand(
            "doc.md:3", ("lerobot-meat-experiment", "run", "plan.yaml", "--only", "transfer_cube/*/*")
        ),
        DocCommand("doc.md:5", ("lerobot-meat-experiment", "run", "plan.yaml", "--only", "t/$run")),
        DocCommand("doc.md:6", ("lerobot-meat-routing", "--policy.path=PLACEHOLDER", "--episodes=5")),
    ]


@pytest.mark.parametrize(
    ("line", "refused"),
    [
        (
            "lerobot-meat-scripted --task transfer_cube --dataset.num_episode 50 --dataset.root d",
            "num_episode",
        ),
        ("lerobot-meat-scripted --task transfer_cube --dataset.num 50 --dataset.root d", "dataset.num"),
        ("lerobot-meat-scriptd --task transfer_cube --dataset.root d", "not a console script"),
        ("lerobot-meat-trials ad --log trials.jsonl", "invalid choice: 'ad'"),
        ("lerobot-meat-convert minary SRC DST", "invalid choice: 'minary'"),
        ("lerobot-meat-upcycle --act.path=a --output-dir=b --noise_std=0.1", "--noise_std"),
        ("lerobot-meat-routing --policy.path=p --source=env --env.tsk=AlohaInsertion-v0", "no field 'tsk'"),
        ("lerobot-meat-routing --policy.path=p --dataset-root=d", "--dataset-root"),
        ("lerobot-meat-policy-server --host 0.0.0.0", "not --field=value"),
    ],
    ids=[
        "misspelt",
        "abbreviated",
        "command",
        "subcommand",
        "format",
        "dashes",
        "env-field",
        "routing",
        "server",
    ],  # fmt: skip
)
def test_a_misspelt_docs_command_fails(line, refused):
    (command,) = doc_commands(Path("doc.md"), f"```bash\n{line}\n```\n")
    error = command_error(command.argv)
    assert error is not None and refused in error, error


@pytest.mark.parametrize("script", sorted(set(SCRIPTS) - set(DRACCUS_FLAGS)))
def test_every_command_states_its_exit_status_in_its_help(script):
    """The exit-status rule (README): each lab command's `--help` states its own codes."""
    parser = importlib.import_module(SCRIPTS[script].partition(":")[0]).build_parser()
    epilog = " ".join((parser.epilog or "").split())
    assert "exit status: 0" in epilog and re.search(r"\b2 for (a )?bad", epilog), epilog
