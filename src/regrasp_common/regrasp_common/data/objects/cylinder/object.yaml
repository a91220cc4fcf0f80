# A bottle-sized cylinder, radius 0.035 m, height 0.16 m, generated with
#   trimesh.creation.cylinder(radius=0.035, height=0.16, sections=64).apply_translation((0, 0, 0.08))
# Frame: origin at the bottom centre, z up; rest_z = 0.
name: cylinder
mesh: cylinder.obj
mass: 0.4  # [kg]
symmetry:
  type: continuous  # any turn about z (the upside-down flip is not modelled)
  axis: [0.0, 0.0, 1.0]
  order: 1
# grasp values are set by the hand-model author
grasp:
  pregrasp_wrist:
    position: [0.0, 0.0, 0.0]
    quaternion_xyzw: [0.0, 0.0, 0.0, 1.0]
  pregrasp_fingers: {}
  closed_fingers: {}
  approach_offset: 0.10  # [m]
  description: ""
