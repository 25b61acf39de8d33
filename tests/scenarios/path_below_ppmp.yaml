# The path of method global against a PPMP's (found by an independent check of the CSVs): a larger platform
# and base, a faster actuator, 81 poses of a spiral, the force reversed. Nothing held, the poses' best
# candidate (IPOPT from the DP path, 293.9 N at the poses) has a path whose refinement ended at 380.2 N along
# it (362.6 N after stage 2), while a PPMP pass from the DP's pose 0 kept one sign at 313.2 N at the poses and
# along the path (the PPMP case: 313.2 N and 346.2 N).
# Expected: global's force along the path no higher than any singularity-consistent PPMP's.
name: path_below_ppmp

manipulator:
  base_side_m: 0.32
  platform_side_m: 0.055
  leg_angles_deg: [90, 210, 330]
  stroke_m: [0.01, 0.30]
  max_speed_m_s: 0.2

trajectory:
  kind: spiral
  center_m: [-0.03, 0.01]
  a_m: 0.025
  psi_deg: 70
  beta_start_deg: 0
  beta_end_deg: 300
  poses: 81
  speed_m_s: 0.008
  phi_deg: 25

wrench:
  kind: tangential
  force_N: 120
  force_sign: -1
  moment_Nm: 12

cases:
  - method: ppmp
  - method: global
