# The experimental box (qdtraj_maniskill/assets/experimental_box.py) at 30 % of its size, for the
# Koch v1.1 (docs/guide/robots.md), whose arm is a fifth shorter than the SO-100's: a 12 x 13 x
# 24 cm cabinet, the door's bar handle 10 cm above the ground. The robot stands beside the hinge,
# on the door's outer side (the side its handle faces), 6 cm in front of the box's front and 10 cm
# beyond its side: the closing door turns away from the arm instead of into it, and the door's
# upper edge stays within the arm's reach from wide open to shut. (A base in front of the open
# door's free edge is swept into by the closing door: the evaluation does not count a part that
# pushes the arm's own links, docs/concepts.md.)
# The tasks are those of experimental_box.yaml; reference one as "experimental_box_koch:<name>".
suite: experimental_box_koch
object:
  urdf: builtin:experimental_box
  scale: 0.30
  pose: [0, 0, 0, 1, 0, 0, 0]
defaults:
  robot: koch-v1.1
  robot_pose: [-0.12, 0.17, 0, 1, 0, 0, 0]
tasks:
  hinge_close:
    joint: door_hinge
    s_init: 90deg
    s_target: 0deg
    description: "Gamma_1 at the Koch's scale: close the hinged door from wide open (90 deg) to shut."
  slider_open:
    joint: drawer_slider
    s_init: 0cm
    s_target: 6cm
    description: "Gamma_2 at the Koch's scale: pull the drawer out 6 cm (20 cm at full size) from shut."
