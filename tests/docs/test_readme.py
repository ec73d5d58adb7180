"""The README is the front door: short, with CI's own set-up and test commands, and links that resolve."""

from __future__ import annotations

import re
from pathlib import Path

REPOSITORY = Path(__file__).resolve().parents[2]
README = (REPOSITORY / "README.md").read_text(encoding="utf-8")
MAX_README_LINES = 300


def _ci_commands() -> list[str]:
    """CI's set-up and test commands: every line of .ci/run but its comments and shell settings."""
    lines = (REPOSITORY / ".ci" / "run").read_text(encoding="utf-8").splitlines()
    shell = ("#", "set -", 'cd "$(dirname')
    return [line for line in lines if line.strip() and not line.startswith(shell)]


def test_the_readme_is_at_most_300_lines():
    assert len(README.splitlines()) <= MAX_README_LINES


def test_the_readme_shows_exactly_the_commands_ci_runs():
    commands = _ci_commands()
    assert commands, "no command found in .ci/run"
    readme_lines = set(README.splitlines())
    for command in commands:
        assert command in readme_lines, f"the README does not show CI's command: {command}"


def test_every_relative_link_of_the_readme_resolves():
    targets = re.findall(r"\]\(([^)#\s]+)(?:#[^)]*)?\)", README)
    relative = [target for target in targets if "://" not in target]
    assert relative
    missing = [target for target in relative if not (REPOSITORY / target).exists()]
    assert not missing, f"README links to missing files: {missing}"
