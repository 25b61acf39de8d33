# Failure mode: held base lengths that leave some pose out of reach of the distal strokes.
# Expected: "infeasible at pose K", the poses before K kept in the CSV.
name: held_base_unreachable

manipulator:
  base_side_m: 0.3
  platform_side_m: 0.05
  leg_angles_deg: [90, 210, 330]
  stroke_m: [0.01, 0.29]
  max_speed_m_s: 0.15

trajectory:
  kind: spiral
  center_m: [-0.05, 0.0]
  a_m: 0.03
  psi_deg: 75
  beta_start_deg: 0
  beta_end_deg: 360
  poses: 41
  speed_m_s: 0.005
  phi_deg: 30

wrench:
  kind: tangential
  force_N: 100
  moment_Nm: 10

cases:
  - {id: evaluate_held, method: evaluate, initial_rho1_m: [0.25, 0.25, 0.25]}
  - {id: ppmp_held, method: ppmp, fixed: ["11", "21", "31"], initial: given, initial_rho1_m: [0.25, 0.25, 0.25]}
