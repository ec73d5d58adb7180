# The experimental box (qdtraj_maniskill/assets/experimental_box.py) at 35 % of its size, for the
# small arms (SO-100, Koch v1.1; docs/guide/robots.md): a 14 x 15 x 28 cm cabinet, the door's bar
# handle 12 cm above the ground, the robot 30 cm in front of the box's centre and 5 cm to the
# side of the handle's sweep, where the door's free edge, wide open, passes 7 cm from its base.
# The tasks are those of experimental_box.yaml; reference one as "experimental_box_small:<name>".
suite: experimental_box_small
object:
  urdf: builtin:experimental_box
  scale: 0.35
  pose: [0, 0, 0, 1, 0, 0, 0]
defaults:
  robot: so100
  robot_pose: [-0.36, 0.09, 0, 1, 0, 0, 0]
tasks:
  hinge_close:
    joint: door_hinge
    s_init: 90deg
    s_target: 0deg
    description: "Gamma_1 at the small arms' scale: close the hinged door from wide open (90 deg) to shut."
  slider_open:
    joint: drawer_slider
    s_init: 0cm
    s_target: 7cm
    description: "Gamma_2 at the small arms' scale: pull the drawer out 7 cm (20 cm at full size) from shut."
