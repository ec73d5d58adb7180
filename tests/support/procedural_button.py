"""A tiny procedural push button: a panel with a button on a prismatic joint, collision boxes only
(no mesh to read or decompose), for the relief, the press remedy and the press interaction."""

from __future__ import annotations

_BOX = '<collision><origin xyz="{x} {y} {z}"/><geometry><box size="{sx} {sy} {sz}"/></geometry></collision>'


def _box(x, y, z, sx, sy, sz) -> str:
    return _BOX.format(x=x, y=y, z=z, sx=sx, sy=sy, sz=sz)


def panel_with_button(
    tmp_path, *, proud: float, stroke: float = 0.002, joint: str = "prismatic", wall: bool = True
) -> str:
    """A 2 cm thick panel whose front face is at x = -0.10, with a 2 x 2 cm button standing
    ``proud`` metres out of it (negative: set into a recess as deep), pressed along +x by
    ``stroke``; beside it (``wall``), 5 mm off, a 1 cm wide wall standing 5 cm out of the panel
    (it must not count in the relief)."""
    panel = _box(-0.09, 0, 0.5, 0.02, 0.3, 0.3) + (_box(-0.125, 0.02, 0.5, 0.05, 0.01, 0.3) if wall else "")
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


PANEL_ROBOT_POSE = [-0.7, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0]
"""A panda base 60 cm in front of the panel, facing it (a given pose: no placement to compute)."""


def button_task(urdf: str, **overrides) -> dict:
    """An inline task pressing the button of ``urdf`` fully in."""
    return {"urdf": urdf, "name": "t", "joint": "j", "s_init": "0%", "s_target": "100%", **overrides}
