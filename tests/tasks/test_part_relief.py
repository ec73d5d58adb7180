"""part_relief: how far a sliding part stands proud of the body around it, from the collision
geometry's triangles (a button on a panel, recessed in it, a drawer, a hinge)."""

from __future__ import annotations

import pytest

from qdtraj_maniskill.tasks import load_task
from qdtraj_maniskill.tasks.part_relief import PRESS_STROKE, part_relief
from support.paths import needs_dev

GEOMETRY_TOLERANCE = 1e-6
"""Metres: rays cast on flat box faces meet them exactly, up to float rounding."""

_BOX = '<collision><origin xyz="{x} {y} {z}"/><geometry><box size="{sx} {sy} {sz}"/></geometry></collision>'


def _box(x, y, z, sx, sy, sz) -> str:
    return _BOX.format(x=x, y=y, z=z, sx=sx, sy=sy, sz=sz)


def _panel_with_button(tmp_path, *, proud: float, stroke: float = 0.002, joint: str = "prismatic") -> str:
    """A 2 cm thick panel whose front face is at x = -0.10, with a 2 x 2 cm button standing
    ``proud`` metres out of it (negative: set into a recess as deep), pressed along +x by
    ``stroke``; beside it, 5 mm off, a 1 cm wide wall standing 5 cm out of the panel (it must not count)."""
    panel = _box(-0.09, 0, 0.5, 0.02, 0.3, 0.3) + _box(-0.125, 0.02, 0.5, 0.05, 0.01, 0.3)
    if proud < 0:  # the recess: a frame on the panel, around the button, -proud thick
        frame = ((0.0, 0.5175, 0.05, 0.015), (0.0, 0.4825, 0.05, 0.015), (-0.0175, 0.5, 0.015, 0.02))
        frame += ((0.0175, 0.5, 0.015, 0.02),)
        panel += "".join(_box(-0.10 + proud / 2, y, z, -proud, sy, sz) for y, z, sy, sz in frame)
    button = _box(-0.005, 0, 0, 0.01, 0.02, 0.02)  # its front face 1 cm in front of the joint origin
    origin = -0.10 - proud + 0.01 if proud >= 0 else -0.10 + 0.01
    axis = "1 0 0" if joint == "prismatic" else "0 0 1"
    urdf = (
        f'<robot name="panel"><link name="body">{panel}</link><link name="button">{button}</link>'
        f'<joint name="j" type="{joint}"><parent link="body"/><child link="button"/>'
        f'<origin xyz="{origin} 0 0.5"/><axis xyz="{axis}"/><limit lower="0" upper="{stroke}" effort="1" velocity="1"/>'
        "</joint></robot>"
    )
    path = tmp_path / "panel.urdf"
    path.write_text(urdf)
    return str(path)


def _task(urdf: str, **overrides):
    return load_task({"urdf": urdf, "name": "t", "joint": "j", "s_init": "0%", "s_target": "100%", **overrides})


def test_a_button_on_a_panel_stands_as_proud_as_built_and_loses_its_press(tmp_path):
    relief = part_relief(_task(_panel_with_button(tmp_path, proud=0.003)))
    assert relief.protrusion == pytest.approx(0.003, abs=GEOMETRY_TOLERANCE)  # the wall beside it does not count
    assert relief.inward_stroke == pytest.approx(0.002, abs=GEOMETRY_TOLERANCE)
    assert relief.footprint == pytest.approx((0.02, 0.02), abs=GEOMETRY_TOLERANCE)
    assert relief.left_at(0.5) == pytest.approx(0.002, abs=GEOMETRY_TOLERANCE)
    assert relief.least_until(0.5) == pytest.approx(0.002, abs=GEOMETRY_TOLERANCE)


def test_a_pull_only_adds_to_the_relief(tmp_path):
    relief = part_relief(_task(_panel_with_button(tmp_path, proud=0.003), s_init="100%", s_target="0%"))
    assert relief.inward_stroke == pytest.approx(-0.002, abs=GEOMETRY_TOLERANCE)
    assert relief.least_until(1.0) == pytest.approx(relief.protrusion, abs=GEOMETRY_TOLERANCE)


def test_a_recessed_button_stands_below_the_surface_around_it(tmp_path):
    relief = part_relief(_task(_panel_with_button(tmp_path, proud=-0.001)))
    assert relief.protrusion == pytest.approx(-0.001, abs=GEOMETRY_TOLERANCE)


def test_a_hinge_a_long_slide_or_a_builtin_object_has_no_relief(tmp_path):
    assert part_relief(_task(_panel_with_button(tmp_path, proud=0.003, joint="revolute"), s_target="50%")) is None
    assert part_relief(_task(_panel_with_button(tmp_path, proud=0.003, stroke=2 * PRESS_STROKE))) is None
    assert part_relief(load_task("experimental_box:slider_open")) is None


@needs_dev
@pytest.mark.slow
def test_the_dev_suite_buttons_stand_a_few_millimetres_proud_or_recessed():
    from support.paths import SAMPLE_DIR

    coffee = part_relief(load_task("partnet_dev:coffee_103127_button1_press", partnet_dir=SAMPLE_DIR))
    microwave = part_relief(load_task("partnet_dev:microwave_7128_button_press", partnet_dir=SAMPLE_DIR))
    assert 0.001 < coffee.protrusion < 0.005 and coffee.inward_stroke > 0
    assert microwave.protrusion < 0.001
