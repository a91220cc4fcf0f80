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
# grasp values are set by the hand-model author
grasp:
  pregrasp_wrist:
    position: [0.0, 0.0, 0.0]
    quaternion_xyzw: [0.0, 0.0, 0.0, 1.0]
  pregrasp_fingers: {}
  closed_fingers: {}
  approach_offset: 0.10  # [m]
  description: ""
