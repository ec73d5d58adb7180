"""Every qdtraj --help is for people: plain text (no Sphinx roles, no double backticks), its first
line saying what the command does, an example, and the defaults of the options that have one."""

from __future__ import annotations

import argparse
import re
import subprocess
import sys

import pytest

from qdtraj_maniskill.cli.commands import build_parser, main

SPHINX_MARKUP = re.compile(r":(?:func|mod|class|meth|attr|data|exc|obj|ref|doc|py:\w+):`|``")


def _commands_action() -> argparse._SubParsersAction:
    return next(action for action in build_parser()._actions if isinstance(action, argparse._SubParsersAction))


COMMANDS = sorted(_commands_action().choices)


def _help(argv: list[str], capsys) -> str:
    with pytest.raises(SystemExit) as exit_status:
        main(argv)
    assert exit_status.value.code == 0
    return capsys.readouterr().out


def _options_with_a_default(parser: argparse.ArgumentParser) -> list[argparse.Action]:
    """The options whose value, when not given, is something (not a flag, not required, not None)."""
    return [
        action
        for action in parser._actions
        if action.option_strings and action.nargs != 0 and not action.required and action.default is not None
    ]


@pytest.mark.parametrize("command", COMMANDS)
def test_command_help_is_plain_text_with_what_it_does_an_example_and_the_defaults(command, capsys):
    text = _help([command, "--help"], capsys)
    markup = SPHINX_MARKUP.search(text)
    assert markup is None, f"qdtraj {command} --help shows {markup.group(0)!r}"
    summary = {choice.dest: choice.help for choice in _commands_action()._choices_actions}[command]
    assert summary, f"qdtraj {command} has no one-line summary in qdtraj --help"
    first_line = text.split("\n\n", 1)[1].lstrip("\n").splitlines()[0]
    assert first_line.lower().startswith(summary.split()[0].lower()), first_line
    assert re.search(rf"^Examples?:\n  qdtraj {command}\b", text, re.M), f"no example of qdtraj {command}"
    for action in _options_with_a_default(_commands_action().choices[command]):
        assert "default" in (action.help or ""), f"qdtraj {command} {action.option_strings[0]}: no default in its help"


def test_the_programs_help_lists_every_command_and_an_example(capsys):
    text = _help(["--help"], capsys)
    assert SPHINX_MARKUP.search(text) is None
    for command in COMMANDS:
        assert re.search(rf"^    {command}\b", text, re.M), command
    assert re.search(r"^Examples?:\n  qdtraj ", text, re.M)


def test_the_installed_program_prints_the_same_help():
    completed = subprocess.run(
        [sys.executable, "-m", "qdtraj_maniskill.cli", "inspect", "--help"], capture_output=True, text=True, timeout=120
    )
    assert completed.returncode == 0, completed.stderr
    assert completed.stdout.startswith("usage: qdtraj inspect") and "Examples:" in completed.stdout
