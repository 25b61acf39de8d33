# Failure mode: the trajectory leaves the reachable workspace of the given strokes.
# Expected: a scenario error naming the first unreachable pose, exit status 2, nothing written.
name: unreachable_pose

manipulator:
  base_side_m: 0.3
  platform_side_m: 0.05
  leg_angles_deg: [90, 210, 330]
  stroke_m: [0.01, 0.29]
  max_speed_m_s: 0.15

trajectory:
  kind: line
  start_m: [-0.05, 0.0]
  end_m: [0.4, 0.0]
  poses: 41
  speed_m_s: 0.005
  phi_deg: 30

wrench:
  kind: tangential
  force_N: 100
  moment_Nm: 10

cases:
  - {id: ppmp_given, method: ppmp, initial: given, initial_rho1_m: [0.054, 0.202, 0.290]}
