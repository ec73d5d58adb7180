# Activation tasks on the 10 PartNet-Mobility sample objects (the paper's second protocol: many
# articulations of real objects). The objects are referenced by id; the dataset folder is given
# at run time: `--partnet-dir DIR`, `load_suite(..., partnet_dir=DIR)`, or QDTRAJ_PARTNET_DIR
# (in this project the sample lives in ../shared/partnet-mobility; never copy it into the repo).
#
# Every object uses the loader's defaults (qdtraj_maniskill/partnet/description.py): metric scale from its
# category's target size, standing on the ground (furniture, door) or on a 0.30 m pedestal
# (small objects) with its front 0.58 m in front of the panda, link masses clamped into
# [0.02, 3] kg, joint damping 1, one convex hull per mesh piece (but see `collision: auto` below). Joints outside the task are held
# at their rest position (0 clamped into the limits) unless a task says otherwise.
#
# Joint values are fractions of each joint's range (0% = lower limit). Which end is "closed"
# differs per object and was read off the geometry: 0 rad is closed for the cabinets and the
# microwave, but 8867's door, 100189's lid and 10101's screen are closed at their LOWER limit
# (0 rad is 47 deg, 40 deg and 120 deg open there).
#
# Left out, and why:
# - 7128 joint_2, joint_3 (knobs) and joint_4 (turntable): continuous joints, no range to move
#   through.
# - Releasing a pressed button (7128 joint_1, 103127 joint_0..3): pressed in, the button is
#   level with or below the panel and nothing is left to pinch.
# - Opening from fully closed where the part lies flush on the body (7128's door in its recess,
#   100189's lid, 10101's screen): no pinch exists there, so those tasks start
#   10-15% open; closing still goes all the way to 0%.
# The button presses (7128 joint_1, 103127 joint_0..3): each button lies inside the convex hull
# of a body piece (7128 original-36.obj, 103127 original-2.obj), so with hull collisions no
# finger reaches it. The default `collision: auto` finds such pieces and decomposes them
# (CoACD, minutes per piece the first time, cached); `collision: hull` on the object restores
# the hulls these tasks found no grasp with in the first table.
#
# Reference a task as "partnet_sample:<name>" (with the dataset folder set) or by file path.
suite: partnet_sample
defaults:
  robot: panda
  robot_pose: [-0.80, 0, 0, 1, 0, 0, 0]
tasks:
  # --- 45213 StorageFurniture (kitchen base cabinet, 0.64 x 0.44 x 0.80 m): one door
  # (joint_0, 0..130 deg, handle: vertical bar) in front of two shallow drawers (joint_1 top,
  # joint_2 bottom, 0..49 cm, no handle: pinch the 5 cm front plate). The door must be held open
  # for a drawer to move or be reached.
  cabinet_45213_door_open:
    object: &cabinet_45213 {partnet: 45213}
    joint: joint_0
    s_init: 0%
    s_target: 50%
    description: "Open the cabinet door from shut to 65 deg by its vertical bar handle."
  cabinet_45213_door_close:
    object: *cabinet_45213
    joint: joint_0
    s_init: 50%
    s_target: 0%
    description: "Close the cabinet door from 65 deg to shut."
  cabinet_45213_top_drawer_open:
    object: *cabinet_45213
    joint: joint_1
    s_init: 0%
    s_target: 50%
    hold: {joint_0: 100%}
    description: "Pull the top drawer out 24 cm from shut, door held wide open."
  cabinet_45213_top_drawer_close:
    object: *cabinet_45213
    joint: joint_1
    s_init: 50%
    s_target: 0%
    hold: {joint_0: 100%}
    description: "Push the top drawer shut from 24 cm out, door held wide open."
  cabinet_45213_bottom_drawer_open:
    object: *cabinet_45213
    joint: joint_2
    s_init: 0%
    s_target: 50%
    hold: {joint_0: 100%}
    description: "Pull the bottom drawer out 24 cm from shut, door held wide open."
  cabinet_45213_bottom_drawer_close:
    object: *cabinet_45213
    joint: joint_2
    s_init: 50%
    s_target: 0%
    hold: {joint_0: 100%}
    description: "Push the bottom drawer shut from 24 cm out, door held wide open."

  # --- 44781 StorageFurniture (sink base, 0.45 x 0.80 x 0.77 m): two doors meeting in the
  # middle (joint_0 on the robot's right at -y, joint_1 on its left at +y, 0..90 deg, vertical
  # bar handles) under a drawer (joint_2, 0..25 cm, horizontal bar handle).
  sinkbase_44781_right_door_open:
    object: &sinkbase_44781 {partnet: 44781}
    joint: joint_0
    s_init: 0%
    s_target: 50%
    description: "Open the door on the -y side from shut to 45 deg by its vertical bar handle."
  sinkbase_44781_right_door_close:
    object: *sinkbase_44781
    joint: joint_0
    s_init: 50%
    s_target: 0%
    description: "Close the door on the -y side from 45 deg to shut."
  sinkbase_44781_left_door_open:
    object: *sinkbase_44781
    joint: joint_1
    s_init: 0%
    s_target: 50%
    description: "Open the door on the +y side from shut to 45 deg by its vertical bar handle."
  sinkbase_44781_left_door_close:
    object: *sinkbase_44781
    joint: joint_1
    s_init: 50%
    s_target: 0%
    description: "Close the door on the +y side from 45 deg to shut."
  sinkbase_44781_drawer_open:
    object: *sinkbase_44781
    joint: joint_2
    s_init: 0%
    s_target: 50%
    description: "Pull the drawer out 13 cm from shut by its horizontal bar handle."
  sinkbase_44781_drawer_close:
    object: *sinkbase_44781
    joint: joint_2
    s_init: 50%
    s_target: 0%
    description: "Push the drawer shut from 13 cm out."

  # --- 7128 Microwave (0.32 x 0.50 x 0.26 m, on the pedestal): door (joint_0, 0..90 deg, no
  # handle, flush in a recess with a 0.9 cm gap) and a door-release button (joint_1, 2.6 mm).
  microwave_7128_door_open:
    object: &microwave_7128 {partnet: 7128}
    joint: joint_0
    s_init: 15%
    s_target: 65%
    description: "Open the microwave door from 13.5 deg (a fully shut door has no pinch) to 58.5 deg by its edge."
  microwave_7128_door_close:
    object: *microwave_7128
    joint: joint_0
    s_init: 65%
    s_target: 0%
    description: "Close the microwave door from 58.5 deg to shut."
  microwave_7128_button_press:
    object: *microwave_7128
    joint: joint_1
    s_init: 0%
    s_target: 100%
    description: "Press the door-release button in (2.6 mm); it sits inside a body piece's convex hull, which collision: auto decomposes (see the header)."

  # --- 148 Faucet (0.25 m, on the pedestal): a single-lever mixer (joint_0, -90..90 deg about
  # the vertical, 0 = lever centred pointing forward).
  faucet_148_lever_left:
    object: &faucet_148 {partnet: 148}
    joint: joint_0
    s_init: 50%
    s_target: 100%
    description: "Turn the faucet lever from centred to 90 deg towards +y."
  faucet_148_lever_right:
    object: *faucet_148
    joint: joint_0
    s_init: 50%
    s_target: 0%
    description: "Turn the faucet lever from centred to 90 deg towards -y."

  # --- 100032 KitchenPot (0.30 m, on the pedestal): lid on a vertical slider (joint_0); the
  # dataset's range is 0.02 units, 3 mm at metric scale.
  pot_100032_lid_lift:
    object: &pot_100032 {partnet: 100032}
    joint: joint_0
    s_init: 0%
    s_target: 100%
    description: "Lift the pot lid off its rim (3 mm, the whole annotated range)."
  pot_100032_lid_lower:
    object: *pot_100032
    joint: joint_0
    s_init: 100%
    s_target: 0%
    description: "Lower the pot lid back onto its rim (3 mm)."

  # --- 8867 Door (a door in its frame, scaled to 1.0 m tall so the panda reaches the lever):
  # the door (joint_1, shut at the lower limit -47 deg, opens towards the robot up to +86 deg)
  # and its lever handle (joint_2, -45..45 deg, on the door, 0 = at rest).
  door_8867_door_open:
    object: &door_8867 {partnet: 8867}
    joint: joint_1
    s_init: 0%
    s_target: 35%
    description: "Pull the door open from shut to 47 deg towards the robot, by its lever handle."
  door_8867_door_close:
    object: *door_8867
    joint: joint_1
    s_init: 35%
    s_target: 0%
    description: "Push the door from 47 deg open to shut."
  door_8867_lever_turn_positive:
    object: *door_8867
    joint: joint_2
    s_init: 50%
    s_target: 100%
    hold: {joint_1: 0%}
    description: "Turn the door's lever handle 45 deg one way from rest, door held shut."
  door_8867_lever_turn_negative:
    object: *door_8867
    joint: joint_2
    s_init: 50%
    s_target: 0%
    hold: {joint_1: 0%}
    description: "Turn the door's lever handle 45 deg the other way from rest, door held shut."

  # --- 100189 Box (0.30 m, on the pedestal): hinged lid (joint_0, shut at the lower limit,
  # 50% = standing upright, 100% = folded back 179 deg).
  box_100189_lid_open:
    object: &box_100189 {partnet: 100189}
    joint: joint_0
    s_init: 10%
    s_target: 50%
    description: "Raise the box lid from 18 deg open (a shut lid lies flush) to upright (90 deg)."
  box_100189_lid_close:
    object: *box_100189
    joint: joint_0
    s_init: 50%
    s_target: 0%
    description: "Lower the box lid from upright to shut."

  # --- 103127 CoffeeMachine (0.35 m, on the pedestal): four push buttons (joint_0..3, 1.9 mm
  # each) on the top panel; see the header about the hull they sit in.
  coffee_103127_button0_press:
    object: &coffee_103127 {partnet: 103127}
    joint: joint_0
    s_init: 0%
    s_target: 100%
    description: "Press button 0 in (1.9 mm)."
  coffee_103127_button1_press:
    object: *coffee_103127
    joint: joint_1
    s_init: 0%
    s_target: 100%
    description: "Press button 1, the large one, in (1.9 mm)."
  coffee_103127_button2_press:
    object: *coffee_103127
    joint: joint_2
    s_init: 0%
    s_target: 100%
    description: "Press button 2 in (1.9 mm)."
  coffee_103127_button3_press:
    object: *coffee_103127
    joint: joint_3
    s_init: 0%
    s_target: 100%
    description: "Press button 3 in (1.9 mm)."

  # --- 103498 Toaster (0.30 m, on the pedestal): the bread lever on the front (joint_0, a
  # vertical slider, 0% = up, 100% = 12 cm down); undriven it slides down under gravity.
  toaster_103498_lever_press:
    object: &toaster_103498 {partnet: 103498}
    joint: joint_0
    s_init: 0%
    s_target: 100%
    description: "Push the toaster lever down 12 cm from the top."
  toaster_103498_lever_raise:
    object: *toaster_103498
    joint: joint_0
    s_init: 100%
    s_target: 0%
    description: "Lift the toaster lever 12 cm from the bottom back to the top."

  # --- 10101 Laptop (0.35 m, on the pedestal): screen hinge (joint_1, shut at the lower limit,
  # 67% = 120 deg open, 100% = folded flat back).
  laptop_10101_screen_open:
    object: &laptop_10101 {partnet: 10101}
    joint: joint_1
    s_init: 10%
    s_target: 60%
    description: "Open the laptop screen from 18 deg (a shut screen lies flush) to 108 deg."
  laptop_10101_screen_close:
    object: *laptop_10101
    joint: joint_1
    s_init: 60%
    s_target: 0%
    description: "Close the laptop screen from 108 deg to shut."
