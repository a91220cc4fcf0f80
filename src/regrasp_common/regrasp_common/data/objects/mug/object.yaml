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
# grasp values are set by the hand-model author
grasp:
  pregrasp_wrist:
    position: [0.0, 0.0, 0.0]
    quaternion_xyzw: [0.0, 0.0, 0.0, 1.0]
  pregrasp_fingers: {}
  closed_fingers: {}
  approach_offset: 0.10  # [m]
  description: ""
