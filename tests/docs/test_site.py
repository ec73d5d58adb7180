"""The documentation site builds with --strict: a broken link, a missing page or a nav entry
without its page fails, and the generated reference pages come from the code as it is."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

REPOSITORY = Path(__file__).resolve().parents[2]


def test_the_site_builds_strictly(tmp_path):
    environment = {**os.environ, "NO_MKDOCS_2_WARNING": "1"}
    completed = subprocess.run(
        [sys.executable, "-m", "mkdocs", "build", "--strict", "--quiet", "--site-dir", str(tmp_path / "site")],
        cwd=REPOSITORY, env=environment, capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert completed.returncode == 0, completed.stdout + completed.stderr
    site = tmp_path / "site"
    cli_page = (site / "reference" / "cli" / "index.html").read_text(encoding="utf-8")
    assert "qdtraj inspect" in cli_page and "--partnet-dir" in cli_page
    yaml_page = (site / "reference" / "task-yaml" / "index.html").read_text(encoding="utf-8")
    assert "s_target" in yaml_page and "robot_pose" in yaml_page
