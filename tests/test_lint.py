"""The tree is lint-clean: ruff's checks (pyflakes, pycodestyle, import order, the line length in
pyproject.toml) find nothing and its formatter would change nothing."""

from __future__ import annotations

import importlib.util
import subprocess
import sys

import pytest

from support.paths import REPO

pytestmark = pytest.mark.skipif(
    importlib.util.find_spec("ruff") is None, reason="ruff is not installed (pip install -e '.[test]')"
)


def run_ruff(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "ruff", *args], cwd=REPO, capture_output=True, text=True)


def test_ruff_check_finds_nothing():
    completed = run_ruff("check", "--no-cache", ".")
    assert completed.returncode == 0, completed.stdout + completed.stderr


def test_ruff_format_would_change_nothing():
    completed = run_ruff("format", "--check", "--no-cache", ".")
    assert completed.returncode == 0, completed.stdout + completed.stderr
