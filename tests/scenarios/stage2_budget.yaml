# Failure mode: stage 1 of global converges, stage 2 (energy at the same force) runs out of iterations.
# Expected: the status says stage 2's budget was reached; the verified stage-1 solution is kept.
name: stage2_budget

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
  - {id: global_none, method: global}

solver:
  certify_bound: false          # a status under test, not the bound
  segment_refine: 0             # nor the refinement at the segments' peaks
  ipopt_max_iter: 500
  stage2_max_iter: 1
  global_refine: 1
