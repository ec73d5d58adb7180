"""part_relief: how far a sliding part stands proud of the body around it, from the collision
geometry's triangles (a button on a panel, recessed in it, a drawer, a hinge)."""

from __future__ import annotations

import pytest

from qdtraj_maniskill.tasks import load_task
from qdtraj_maniskill.tasks.part_relief import PRESS_STROKE, part_relief
from support.paths import needs_dev
from support.procedural_button import button_task, panel_with_button

GEOMETRY_TOLERANCE = 1e-6
"""Metres: rays cast on flat box faces meet them exactly, up to float rounding."""


def _task(urdf: str, **overrides):
    return load_task(button_task(urdf, **overrides))


def test_a_button_on_a_panel_stands_as_proud_as_built_and_loses_its_press(tmp_path):
    relief = part_relief(_task(panel_with_button(tmp_path, proud=0.003)))
    assert relief.protrusion == pytest.approx(0.003, abs=GEOMETRY_TOLERANCE)  # the wall beside it does not count
    assert relief.inward_stroke == pytest.approx(0.002, abs=GEOMETRY_TOLERANCE)
    assert relief.footprint == pytest.approx((0.02, 0.02), abs=GEOMETRY_TOLERANCE)
    assert relief.left_at(0.5) == pytest.approx(0.002, abs=GEOMETRY_TOLERANCE)
    assert relief.least_until(0.5) == pytest.approx(0.002, abs=GEOMETRY_TOLERANCE)


def test_a_pull_only_adds_to_the_relief(tmp_path):
    relief = part_relief(_task(panel_with_button(tmp_path, proud=0.003), s_init="100%", s_target="0%"))
    assert relief.inward_stroke == pytest.approx(-0.002, abs=GEOMETRY_TOLERANCE)
    assert relief.least_until(1.0) == pytest.approx(relief.protrusion, abs=GEOMETRY_TOLERANCE)


def test_a_recessed_button_stands_below_the_surface_around_it(tmp_path):
    relief = part_relief(_task(panel_with_button(tmp_path, proud=-0.001)))
    assert relief.protrusion == pytest.approx(-0.001, abs=GEOMETRY_TOLERANCE)


def test_a_hinge_a_long_slide_or_a_builtin_object_has_no_relief(tmp_path):
    assert part_relief(_task(panel_with_button(tmp_path, proud=0.003, joint="revolute"), s_target="50%")) is None
    assert part_relief(_task(panel_with_button(tmp_path, proud=0.003, stroke=2 * PRESS_STROKE))) is None
    assert part_relief(load_task("experimental_box:slider_open")) is None


@needs_dev
@pytest.mark.slow
def test_the_dev_suite_buttons_stand_a_few_millimetres_proud_or_recessed():
    from support.paths import SAMPLE_DIR

    coffee = part_relief(load_task("partnet_dev:coffee_103127_button1_press", partnet_dir=SAMPLE_DIR))
    microwave = part_relief(load_task("partnet_dev:microwave_7128_button_press", partnet_dir=SAMPLE_DIR))
    assert 0.001 < coffee.protrusion < 0.005 and coffee.inward_stroke > 0
    assert microwave.protrusion < 0.001
