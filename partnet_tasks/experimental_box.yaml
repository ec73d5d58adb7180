# Activation tasks on the built-in experimental box (qdtraj_maniskill/assets/experimental_box.py):
# a 40 x 44 x 80 cm cabinet whose front faces -x, with a door on a vertical hinge (door_hinge,
# 0 = shut, 90deg = wide open, handle: vertical bar) below a drawer on a slider (drawer_slider,
# 0 = shut, 30 cm = fully out, handle: horizontal bar). The robot stands at x = -0.80 facing +x.
#
# Joint values: a number with a unit is a world quantity (90deg, 20cm); a plain number is in the
# URDF's units (scaled with the object for prismatic joints); "50%" is a fraction of the range.
# Reference a task as "experimental_box:<name>", e.g. experimental_box:hinge_close.
suite: experimental_box
object:
  urdf: builtin:experimental_box
  scale: 1.0
  pose: [0, 0, 0, 1, 0, 0, 0]
defaults:
  robot: panda
  robot_pose: [-0.80, 0, 0, 1, 0, 0, 0]
tasks:
  hinge_close:
    joint: door_hinge
    s_init: 90deg
    s_target: 0deg
    description: "Gamma_1 of the paper: close the hinged door from wide open (90 deg) to shut."
  hinge_open:
    joint: door_hinge
    s_init: 0deg
    s_target: 90deg
    description: "Open the hinged door from shut to wide open (90 deg), pulling its vertical bar handle."
  slider_open:
    joint: drawer_slider
    s_init: 0cm
    s_target: 20cm
    description: "Gamma_2 of the paper: pull the drawer out 20 cm from shut, by its horizontal bar handle."
  slider_close:
    joint: drawer_slider
    s_init: 20cm
    s_target: 0cm
    description: "Push the drawer shut from 20 cm out."
