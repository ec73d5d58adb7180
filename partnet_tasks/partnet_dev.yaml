# Development suite: activation tasks on all 24 PartNet-Mobility objects of
# ../shared/partnet-mobility (its README lists every object's joints, limits and sources): the 10
# sample objects' tasks (the same as partnet_sample.yaml, which stays the reference suite) and
# the 14 objects added for development. Every usable joint, in both directions where the physics
# allows; each task's description says what it asks.
#
# Same loader defaults as partnet_sample.yaml (metric scale per category, ground or pedestal
# (raised where a part would sweep through the floor),
# masses clamped into [0.02, 3] kg, joint damping 1, one convex hull per mesh except the body
# pieces whose hull swallows the task's moving part, which `collision: auto` decomposes). Joint values are fractions of each joint's range (0% = lower limit);
# which end is "closed" was read off the geometry (the moving link's box inside the body's box).
#
# Left out, and why:
# - continuous joints (the oven's seven knobs, 7119's turntable): no range to move through;
# - joints the GenSim2 copies set to `fixed` (101564's keypad buttons, 102622's flush button,
#   103480's buttons and knob, 102155's wheels, 100550's handle): not movable in these files;
# - releasing a pressed button and opening from fully closed where the part lies flush on the
#   body (see partnet_sample.yaml): those tasks start 10% open.
#
# Reference a task as "partnet_dev:<name>" (with the dataset folder set) or by file path.
suite: partnet_dev
# No robot_pose: each task's robot base is placed from its geometry, for the whole motion of its
# part (the loader's default, qdtraj_maniskill/tasks/robot_placement.py; docs/guide/placement-and-diagnosis.md);
# the sample suite keeps the fixed base at x = -0.80 it was measured with.
defaults:
  robot: panda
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

  # --- 100129 Box (0.30 m, on the pedestal): two top flaps meeting in the middle, joint_0 the
  # back one (+x), joint_1 the front one (-x); both lie flat on the box at their lower limit.
  box_100129_back_flap_open:
    object: &box_100129 {partnet: 100129}
    joint: joint_0
    s_init: 10%
    s_target: 50%
    description: "Raise the back flap of the box from 10% to 50% of its range (about upright)."
  box_100129_back_flap_close:
    object: *box_100129
    joint: joint_0
    s_init: 50%
    s_target: 0%
    description: "Lower the back flap from upright onto the box."
  box_100129_front_flap_open:
    object: *box_100129
    joint: joint_1
    s_init: 10%
    s_target: 50%
    description: "Raise the front flap of the box from 10% to 50% of its range (about upright)."
  box_100129_front_flap_close:
    object: *box_100129
    joint: joint_1
    s_init: 50%
    s_target: 0%
    description: "Lower the front flap from upright onto the box."

  # --- 101943 Oven (0.60 m, on a 0.10 m plinth): the door hinges at its bottom edge and folds
  # down towards the robot (joint_0, 0 = shut, 90 deg = flat).
  oven_101943_door_open:
    object: &oven_101943 {partnet: 101943}
    joint: joint_0
    s_init: 0%
    s_target: 50%
    description: "Fold the oven door down 45 deg from shut by its handle."
  oven_101943_door_close:
    object: *oven_101943
    joint: joint_0
    s_init: 50%
    s_target: 0%
    description: "Lift the oven door from 45 deg down back to shut."

  # --- 7119 Microwave (0.50 m, on the pedestal): side-hinged door (joint_0, 0 = shut, 90 deg).
  microwave_7119_door_open:
    object: &microwave_7119 {partnet: 7119}
    joint: joint_0
    s_init: 10%
    s_target: 60%
    description: "Open the microwave door from 9 deg to 54 deg."
  microwave_7119_door_close:
    object: *microwave_7119
    joint: joint_0
    s_init: 60%
    s_target: 0%
    description: "Close the microwave door from 54 deg to shut."

  # --- 46108 StorageFurniture (wall cabinet, 0.80 m, on the ground): four flap doors (0..100
  # deg), joint_0 and joint_1 fold down from the lower half, joint_2 and joint_3 up from the
  # upper half.
  cabinet_46108_lower_door0_open:
    object: &cabinet_46108 {partnet: 46108}
    joint: joint_0
    s_init: 0%
    s_target: 50%
    description: "Fold lower flap door 0 down 50 deg from shut."
  cabinet_46108_lower_door0_close:
    object: *cabinet_46108
    joint: joint_0
    s_init: 50%
    s_target: 0%
    description: "Fold lower flap door 0 back up to shut from 50 deg."
  cabinet_46108_lower_door1_open:
    object: *cabinet_46108
    joint: joint_1
    s_init: 0%
    s_target: 50%
    description: "Fold lower flap door 1 down 50 deg from shut."
  cabinet_46108_lower_door1_close:
    object: *cabinet_46108
    joint: joint_1
    s_init: 50%
    s_target: 0%
    description: "Fold lower flap door 1 back up to shut from 50 deg."
  cabinet_46108_upper_door2_open:
    object: *cabinet_46108
    joint: joint_2
    s_init: 0%
    s_target: 50%
    description: "Swing upper flap door 2 up 50 deg from shut."
  cabinet_46108_upper_door2_close:
    object: *cabinet_46108
    joint: joint_2
    s_init: 50%
    s_target: 0%
    description: "Swing upper flap door 2 back down to shut from 50 deg."
  cabinet_46108_upper_door3_open:
    object: *cabinet_46108
    joint: joint_3
    s_init: 0%
    s_target: 50%
    description: "Swing upper flap door 3 up 50 deg from shut."
  cabinet_46108_upper_door3_close:
    object: *cabinet_46108
    joint: joint_3
    s_init: 50%
    s_target: 0%
    description: "Swing upper flap door 3 back down to shut from 50 deg."

  # --- 45594 StorageFurniture (tall narrow cabinet, 0.80 m): two side-hinged doors, joint_0
  # the lower, joint_1 the upper (0 = shut, 92 deg).
  cabinet_45594_lower_door_open:
    object: &cabinet_45594 {partnet: 45594}
    joint: joint_0
    s_init: 0%
    s_target: 50%
    description: "Open the lower door of the tall cabinet 46 deg from shut."
  cabinet_45594_lower_door_close:
    object: *cabinet_45594
    joint: joint_0
    s_init: 50%
    s_target: 0%
    description: "Close the lower door of the tall cabinet from 46 deg."
  cabinet_45594_upper_door_open:
    object: *cabinet_45594
    joint: joint_1
    s_init: 0%
    s_target: 50%
    description: "Open the upper door of the tall cabinet 46 deg from shut."
  cabinet_45594_upper_door_close:
    object: *cabinet_45594
    joint: joint_1
    s_init: 50%
    s_target: 0%
    description: "Close the upper door of the tall cabinet from 46 deg."

  # --- 11622 Dishwasher (0.85 m, on the ground): the door folds down towards the robot
  # (joint_0, 0 = shut, 90 deg = flat).
  dishwasher_11622_door_open:
    object: &dishwasher_11622 {partnet: 11622}
    joint: joint_0
    s_init: 0%
    s_target: 50%
    description: "Fold the dishwasher door down 45 deg from shut."
  dishwasher_11622_door_close:
    object: *dishwasher_11622
    joint: joint_0
    s_init: 50%
    s_target: 0%
    description: "Lift the dishwasher door from 45 deg down back to shut."

  # --- 103100 Stapler (0.18 m, on the pedestal): the upper arm (joint_0, the "stapler_body",
  # -4..160 deg) and the magazine lid (joint_1, -10..114 deg); both lie on the base at their
  # lower limit.
  stapler_103100_arm_raise:
    object: &stapler_103100 {partnet: 103100}
    joint: joint_0
    s_init: 10%
    s_target: 40%
    description: "Raise the stapler's arm from 12 deg to 65 deg."
  stapler_103100_arm_lower:
    object: *stapler_103100
    joint: joint_0
    s_init: 40%
    s_target: 0%
    description: "Lower the stapler's arm from 65 deg onto the base."
  stapler_103100_lid_open:
    object: *stapler_103100
    joint: joint_1
    s_init: 10%
    s_target: 50%
    description: "Open the stapler's lid from 10% to 50% of its range."
  stapler_103100_lid_close:
    object: *stapler_103100
    joint: joint_1
    s_init: 50%
    s_target: 0%
    description: "Close the stapler's lid from 50% of its range."

  # --- 11178 Refrigerator (1.20 m, on the ground): one tall door (joint_0, 0 = shut, 180 deg).
  fridge_11178_door_open:
    object: &fridge_11178 {partnet: 11178}
    joint: joint_0
    s_init: 0%
    s_target: 40%
    description: "Open the refrigerator door 72 deg from shut."
  fridge_11178_door_close:
    object: *fridge_11178
    joint: joint_0
    s_init: 40%
    s_target: 0%
    description: "Close the refrigerator door from 72 deg."

  # --- 101564 Safe (0.50 m, on a 0.20 m pedestal): the door (joint_13, 0 = shut, 170 deg),
  # flush in the front.
  safe_101564_door_open:
    object: &safe_101564 {partnet: 101564}
    joint: joint_13
    s_init: 10%
    s_target: 40%
    description: "Open the safe's door from 17 deg to 68 deg."
  safe_101564_door_close:
    object: *safe_101564
    joint: joint_13
    s_init: 40%
    s_target: 0%
    description: "Close the safe's door from 68 deg to shut."

  # --- 102622 Toilet (0.75 m, on the ground): the lid (joint_0, 0 = down, 90 deg = upright).
  toilet_102622_lid_open:
    object: &toilet_102622 {partnet: 102622}
    joint: joint_0
    s_init: 10%
    s_target: 60%
    description: "Raise the toilet lid from 9 deg to 54 deg."
  toilet_102622_lid_close:
    object: *toilet_102622
    joint: joint_0
    s_init: 60%
    s_target: 0%
    description: "Lower the toilet lid from 54 deg to down."

  # --- 103480 WashingMachine (0.85 m, on the ground): front-loader door (joint_6, shut at its
  # lower limit, 108 deg of range).
  washer_103480_door_open:
    object: &washer_103480 {partnet: 103480}
    joint: joint_6
    s_init: 10%
    s_target: 50%
    description: "Open the washing machine's door from 11 deg to 54 deg."
  washer_103480_door_close:
    object: *washer_103480
    joint: joint_6
    s_init: 50%
    s_target: 0%
    description: "Close the washing machine's door from 54 deg to shut."

  # --- 102155 TrashCan (0.60 m, on the ground): the lid hinges at the back (joint_2, 0 = shut,
  # 90 deg = upright, 180 deg = folded down the back).
  trashcan_102155_lid_open:
    object: &trashcan_102155 {partnet: 102155}
    joint: joint_2
    s_init: 10%
    s_target: 45%
    description: "Raise the trash can's lid from 18 deg to 81 deg."
  trashcan_102155_lid_close:
    object: *trashcan_102155
    joint: joint_2
    s_init: 45%
    s_target: 0%
    description: "Lower the trash can's lid from 81 deg to shut."

  # --- 100550 Suitcase (0.60 m, standing on a 0.20 m pedestal): the lid faces the robot and
  # folds down towards it (joint_0, 0 = shut, 90 deg).
  suitcase_100550_lid_open:
    object: &suitcase_100550 {partnet: 100550}
    joint: joint_0
    s_init: 10%
    s_target: 60%
    description: "Fold the suitcase's lid down from 9 deg to 54 deg."
  suitcase_100550_lid_close:
    object: *suitcase_100550
    joint: joint_0
    s_init: 60%
    s_target: 0%
    description: "Lift the suitcase's lid from 54 deg to shut."

  # --- 19179 Table (0.90 m, on the ground): one wide drawer (joint_1, 0 = shut, 74 cm).
  table_19179_drawer_open:
    object: &table_19179 {partnet: 19179}
    joint: joint_1
    s_init: 0%
    s_target: 40%
    description: "Pull the table's drawer out 30 cm from shut."
  table_19179_drawer_close:
    object: *table_19179
    joint: joint_1
    s_init: 40%
    s_target: 0%
    description: "Push the table's drawer shut from 30 cm out."
