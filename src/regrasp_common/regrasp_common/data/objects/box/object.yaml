# A 0.06 x 0.06 x 0.14 m box, generated with
#   trimesh.creation.box(extents=(0.06, 0.06, 0.14)).apply_translation((0, 0, 0.07))
# Frame: origin at the bottom centre, z up; rest_z = 0.
name: box
mesh: box.obj
mass: 0.3  # [kg]
symmetry:
  type: discrete  # square section: quarter turns about z (the upside-down flip is not modelled)
  axis: [0.0, 0.0, 1.0]
  order: 4
# Top grasp: the palm comes straight down the object's z axis (palm z = -z), finger
# row on the object's -x side, thumb on +x, finger row along y (a mug's handle lies
# beyond the row's span). Values checked in the sim: see test_world.py.
grasp:
  description: "top grasp around the upper half of the box"
  pregrasp_wrist:  # palm frame in the object frame
    position: [0.0, 0.0, 0.25]
    quaternion_xyzw: [0.0, 1.0, 0.0, 0.0]
  pregrasp_fingers:  # open, caging: fingers clear the object by a few mm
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
  closed_fingers:  # closing targets; each finger stops where it meets the object
    index_joint_0: 0.8
    index_joint_1: 1.3
    index_joint_2: 1.2
    middle_joint_0: 0.8
    middle_joint_1: 1.3
    middle_joint_2: 1.2
    ring_joint_0: 0.8
    ring_joint_1: 1.3
    ring_joint_2: 1.2
    little_joint_0: 0.8
    little_joint_1: 1.3
    little_joint_2: 1.2
    thumb_joint_0: 0.9
    thumb_joint_1: 1.3
  approach_offset: 0.10  # [m] back-off along the palm's approach axis
