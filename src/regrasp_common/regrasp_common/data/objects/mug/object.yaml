# The mug of pybullet_data. Frame (shared by mug_col.obj and mug.obj, metres): origin at
# the centre of the cup's bottom, z up the cup's axis, handle towards +y; rest_z = 0.
# mug_col.obj (six overlapping convex pieces, cavity filled) is the collision surface
# and the one the distance field describes; mug.obj is hollow, not watertight, display only.
name: mug
mesh: pybullet_data:objects/mug_col.obj
visual_mesh: pybullet_data:objects/mug.obj
mass: 0.3  # [kg], a ceramic mug
symmetry:
  type: none  # the cup is axisymmetric about z but the handle breaks the symmetry
  axis: [0.0, 0.0, 1.0]
  order: 1
  body_axis: [0.0, 0.0, 1.0]  # axis of the cup body, for reasoning about the ambiguity
# Top grasp: the palm comes straight down the object's z axis (palm z = -z), finger
# row on the object's -x side, thumb on +x, finger row along y (a mug's handle points
# along +y, between the row and the thumb). The palm stops 3 cm above the top; the open pre-shape cages
# the object so that a straight descent clears belief errors up to ~3 cm, and the closing
# presses the distal phalanges on the sides (docs/grasp.md). Checked: test_grasping.py
# (clearances), test_world.py (closure, sensed links), `regrasp bench grasp` (tolerance).
grasp:
  description: "top grasp around the cup body"
  pregrasp_wrist:  # palm frame in the object frame
    position: [0.0, 0.0, 0.17]
    quaternion_xyzw: [0.0, 1.0, 0.0, 0.0]
  pregrasp_fingers:  # open, caging: root opened, middle joint back to about vertical
    index_joint_0: -0.7
    index_joint_1: 0.7
    index_joint_2: 0.1
    middle_joint_0: -0.7
    middle_joint_1: 0.7
    middle_joint_2: 0.1
    ring_joint_0: -0.7
    ring_joint_1: 0.7
    ring_joint_2: 0.1
    little_joint_0: -0.7
    little_joint_1: 0.7
    little_joint_2: 0.1
    thumb_joint_0: -0.7
    thumb_joint_1: 0.7
  closed_fingers:  # closing targets; each finger stops where it meets the object (the distal
    # joint closes less than the middle one, so the distal phalanx meets the side across,
    # loading its own joint; a tip poking the side end-on loads only the proximal joints and
    # torque sensing would name the middle phalanx)
    index_joint_0: 0.8
    index_joint_1: 1.3
    index_joint_2: 0.6
    middle_joint_0: 0.8
    middle_joint_1: 1.3
    middle_joint_2: 0.6
    ring_joint_0: 0.8
    ring_joint_1: 1.3
    ring_joint_2: 0.6
    little_joint_0: 0.8
    little_joint_1: 1.3
    little_joint_2: 0.6
    thumb_joint_0: 0.9
    thumb_joint_1: 1.3
  approach_offset: 0.10  # [m] back-off along the palm's approach axis
  # Position error [m] of the believed pose one straight attempt still grasps: `regrasp bench grasp`'s
  # tolerance (24 attempts per 1 cm band, >= 50 % success up to it; `regrasp object check` measures it
  # too). The planner's regrasp_lookahead scores the next grasp with it.
  capture_radius: 0.03
  # The equivalent pre-grasps the planner chooses among (docs/planner.md): turned 180° about the
  # cup's axis the handle still points along the finger row, into the gap at its other end
  # (test_grasping.py: same cage clearances); a quarter turn would put it under a finger.
  entry_yaws_deg: [0, 180]
