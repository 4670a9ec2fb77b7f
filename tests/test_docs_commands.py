"""Every `lerobot-meat-*` command line of the README and docs/ names flags its command has.

The docs are where people copy the lab's commands from; a flag renamed in the code but not in the docs fails
only for the reader. Each command line of a fenced code block is split as the shell splits it, its command
looked up in pyproject's `[project.scripts]`, its subcommand picked from the module's `COMMAND`, and each
`--field.path=value` walked through that command's config dataclass (a registry field such as `--env.*`
through the class its `--env.type` picks); values are left unparsed (they are placeholders, `$VAR`s or paths
that do not exist here), so nothing runs. Flags are written `--name=value`, as LeRobot's docs write them.
"""

from __future__ import annotations

import importlib
import re
import shlex
import sys
from collections.abc import Callable, Iterator
from dataclasses import dataclass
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


def _policy_server_flags(args: list[str]) -> str | None:
    """`lerobot-meat-policy-server` runs LeRobot 0.4's draccus `serve`: its flags are `PolicyServerConfig`'s
    fields. LeRobot 0.7 has no such server (the command says so): there only the flag form is checked."""
    if malformed := _malformed(args):
        return malformed
    try:
        from lerobot.async_inference.configs import PolicyServerConfig
    except ModuleNotFoundError:  # LeRobot 0.7
        return None
    return _flag_errors(PolicyServerConfig, args)


# Commands that are LeRobot's own draccus scripts: the config class their flags go to.
LEROBOT_SCRIPTS: dict[str, Callable[[list[str]], str | None]] = {
    "lerobot-meat-policy-server": _policy_server_flags
}


def lab_command(script: str):
    """The `Command` or `Subcommands` a lab console script runs."""
    module = importlib.import_module(SCRIPTS[script].partition(":")[0])
    return module.COMMAND


def _malformed(args: list[str]) -> str | None:
    """The words that are not `--name=value`, as an error, or None."""
    malformed = [arg for arg in args if not (arg.startswith("--") and "=" in arg)]
    return f"not --field=value: {' '.join(malformed)}" if malformed else None


def _flag_errors(config_class: type, args: list[str]) -> str | None:
    from lerobot_meat.experiments.flag_fields import FieldError, check_path, flag_path, flag_types

    args = [arg for arg in args if arg not in ("-h", "--help")]
    if malformed := _malformed(args):
        return malformed
    chosen = flag_types(args)
    for arg in args:
        try:
            check_path(config_class, flag_path(arg), chosen)
        except FieldError as error:
            return f"{arg}: {error}"
    return None


def command_error(argv: tuple[str, ...]) -> str | None:
    """Why the command's config refuses the command line's subcommand or flag names, or None."""
    from lerobot_meat.command_line import CommandError, Subcommands

    script, args = argv[0], list(argv[1:])
    if script not in SCRIPTS:
        return f"{script} is not a console script of pyproject.toml (one of {sorted(SCRIPTS)})"
    if script in LEROBOT_SCRIPTS:
        return LEROBOT_SCRIPTS[script](args)
    command = lab_command(script)
    if isinstance(command, Subcommands):
        if args[:1] in (["-h"], ["--help"]):
            return None
        try:
            command, args = command.command(args)
        except CommandError as error:
            return str(error)
    return _flag_errors(command.config_class, args)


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
            "lerobot-meat-scripted --task=transfer_cube --dataset.num_episode=50 --dataset.root=d",
            "no field 'num_episode'",
        ),
        ("lerobot-meat-scripted --task=transfer_cube --dataset.num=50 --dataset.root=d", "no field 'num'"),
        ("lerobot-meat-scriptd --task=transfer_cube --dataset.root=d", "not a console script"),
        ("lerobot-meat-trials ad --log=trials.jsonl", "invalid choice: 'ad'"),
        ("lerobot-meat-trials add --log trials.jsonl", "not --field=value"),
        ("lerobot-meat-upcycle --act.path=a --output-dir=b", "no field 'output-dir'"),
        ("lerobot-meat-routing --policy.path=p --env.type=aloha_fast --env.tsk=Aloha-v0", "no field 'tsk'"),
        ("lerobot-meat-stages --eval_info='[a.json]' --task=insertion --output=t.md", "no field 'output'"),
        ("lerobot-meat-policy-server --host 0.0.0.0", "not --field=value"),
    ],
    ids=["misspelt", "abbreviated", "command", "subcommand", "no-equals", "dashes", "env-field", "old-flag",
         "server"],
)  # fmt: skip
def test_a_misspelt_docs_command_fails(line, refused):
    (command,) = doc_commands(Path("doc.md"), f"```bash\n{line}\n```\n")
    error = command_error(command.argv)
    assert error is not None and refused in error, error
