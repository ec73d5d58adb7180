"""mkdocs hook: the reference pages generated at build time from the code itself.

* reference/cli.md from the parsers of ``qdtraj_maniskill.cli`` (every command, its help text,
  usage and options with their defaults);
* reference/task-yaml.md from the field table of ``qdtraj_maniskill.tasks.schema``.

Neither page exists in docs/: they cannot drift from the code they describe.
"""

from __future__ import annotations

import argparse
import os
from contextlib import contextmanager

from mkdocs.structure.files import File

CLI_PAGE = "reference/cli.md"
TASK_YAML_PAGE = "reference/task-yaml.md"
PAGE_COLUMNS = 80
"""The terminal width the generated pages show the help at: a code block fits the page's column."""


def on_files(files, config):
    files.append(File.generated(config, CLI_PAGE, content=cli_reference()))
    files.append(File.generated(config, TASK_YAML_PAGE, content=task_yaml_reference()))
    return files


def _text(text: str) -> str:
    """Plain text for markdown: an angle-bracket placeholder (<id>) would be read as HTML."""
    return text.replace("&", "&amp;").replace("<", "&lt;").replace(">", "&gt;")


def _cell(text: str) -> str:
    return _text(text).replace("|", "\\|").replace("\n", " ")


def _subcommands(parser: argparse.ArgumentParser) -> dict[str, argparse.ArgumentParser]:
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            return dict(action.choices)
    return {}


def _argument_name(action: argparse.Action) -> str:
    if not action.option_strings:
        return action.metavar or action.dest
    name = ", ".join(action.option_strings)
    if action.nargs == 0:
        return name
    if action.choices:
        return f"{name} {{{','.join(map(str, action.choices))}}}"
    metavar = action.metavar or action.dest.upper()
    if isinstance(metavar, tuple):
        metavar = " ".join(metavar)
    return f"{name} [{metavar}]" if action.nargs == "?" else f"{name} {metavar}"


def _filled(parser: argparse.ArgumentParser, text: str) -> str:
    """The text as the command's --help lays it out on an 80-column terminal."""
    return parser.formatter_class(prog=parser.prog)._fill_text(text, PAGE_COLUMNS - 2, "").strip("\n")


def _command_section(name: str, parser: argparse.ArgumentParser) -> str:
    lines = [f"## qdtraj {name}", ""]
    if parser.description:
        lines += ["```text", _filled(parser, parser.description), "```", ""]
    lines += ["Usage:", "", "```text", parser.format_usage().strip(), "```", ""]
    actions = [action for action in parser._actions if not isinstance(action, argparse._HelpAction)]
    if actions:
        lines += ["| argument | meaning |", "|:---|:---|"]
        for action in actions:
            help_text = (action.help or "") % {"default": action.default} if action.help else ""
            if action.required and action.option_strings:
                help_text += " (required)"
            lines.append(f"| `{_cell(_argument_name(action))}` | {_cell(help_text)} |")
        lines.append("")
    if parser.epilog:
        lines += ["```text", _filled(parser, parser.epilog), "```", ""]
    return "\n".join(lines)


@contextmanager
def _terminal_width(columns: int):
    """argparse wraps usage lines at $COLUMNS: a fixed width keeps the page the same on every machine."""
    saved = os.environ.get("COLUMNS")
    os.environ["COLUMNS"] = str(columns)
    try:
        yield
    finally:
        if saved is None:
            del os.environ["COLUMNS"]
        else:
            os.environ["COLUMNS"] = saved


def cli_reference() -> str:
    with _terminal_width(PAGE_COLUMNS):
        return _cli_reference()


def _cli_reference() -> str:
    from qdtraj_maniskill.cli.commands import build_parser

    parser = build_parser()
    commands = _subcommands(parser)
    lines = [
        "# Command line reference",
        "",
        "Generated from the `qdtraj` parsers when the site is built: what `qdtraj COMMAND --help` prints, "
        "as tables. Every command that is given bad input prints one line `qdtraj COMMAND: error: ...` "
        "and exits with status 2, having written nothing.",
        "",
        "| command | what it does |",
        "|:---|:---|",
    ]
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for choice in action._choices_actions:
                lines.append(f"| [`qdtraj {choice.dest}`](#qdtraj-{choice.dest}) | {_cell(choice.help or '')} |")
    lines.append("")
    lines += [_command_section(name, sub) for name, sub in commands.items()]
    return "\n".join(lines)


def task_yaml_reference() -> str:
    from qdtraj_maniskill.tasks import schema

    lines = [
        "# Task YAML reference",
        "",
        "Generated from the field table in `qdtraj_maniskill/tasks/schema.py`, the table the loader checks every "
        "key against: a key outside it is refused with the list of the keys allowed there. A guide with a worked "
        "example is [Your own object](../guide/own-object.md).",
        "",
        "```yaml",
        schema.EXAMPLE_SUITE.strip("\n"),
        "```",
        "",
    ]
    for section in schema.SECTIONS:
        lines += [f"## {section.title}", "", f"Where: {_text(section.where)}.", ""]
        lines += ["| field | required | takes | default | meaning |", "|:---|:---|:---|:---|:---|"]
        for field in section.fields:
            cells = ("yes" if field.required else "", field.value, field.default, field.meaning)
            lines.append(f"| `{field.name}` | " + " | ".join(_cell(cell) for cell in cells) + " |")
        lines.append("")
    lines += ["## Joint values", "", "`s_init`, `s_target` and `hold` values take three forms:", ""]
    lines += ["| form | examples | meaning |", "|:---|:---|:---|"]
    lines += [f"| {kind} | `{examples}` | {meaning} |" for kind, examples, meaning in schema.JOINT_VALUES]
    lines += [
        "",
        "A value may pass a limit by a rounding error and is then clamped onto it; anything farther is an error "
        "naming the field and the limits.",
        "",
    ]
    return "\n".join(lines)
