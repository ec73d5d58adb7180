"""The safe-open helper: a symbolic link is refused whatever the mode (issue 29, 3)."""

from __future__ import annotations

import pytest


def test_the_safe_open_helper_refuses_links_for_every_mode(tmp_path):
    from qdtraj_maniskill.core.atomic import LinkRefusedError, open_no_follow

    target = tmp_path / "target"
    target.write_text("x")
    link = tmp_path / "link"
    link.symlink_to(target)
    for mode in ("r", "a", "r+b", "w"):
        with pytest.raises(LinkRefusedError, match="symbolic link"):
            open_no_follow(link, mode)
    assert target.read_text() == "x"
    with open_no_follow(tmp_path / "fresh", "a") as handle:
        handle.write("ok")
    assert (tmp_path / "fresh").read_text() == "ok"
