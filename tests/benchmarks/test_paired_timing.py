"""The paired timing of two checkouts (benchmarks/paired_timing.py)."""

from __future__ import annotations

import pytest

from benchmarks import paired_timing
from support.paths import REPO


def test_a_folder_that_is_no_checkout_is_named_before_anything_runs(tmp_path):
    with pytest.raises(SystemExit, match=str(tmp_path)):
        paired_timing.compare(str(tmp_path), str(REPO), rounds=1)


@pytest.mark.slow
def test_a_checkout_against_itself_reports_every_case():
    lines = paired_timing.compare(str(REPO), str(REPO), rounds=2)
    assert [line.split(":")[0] for line in lines] == [f"{task}/{robot}" for task, robot in paired_timing.CASES]
    for line in lines:
        old, new = (float(line.split(f" {name} ")[1].split()[0]) for name in ("old", "new"))
        assert 0 < old < 1 and 0 < new < 1, line
