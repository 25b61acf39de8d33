# Stage 2's start: a figure-eight (a lemniscate of Gerono, 0.06 m, about (-0.03, 0) m) through the 61 waypoints
# of figure_eight.csv, with the seed's manipulator and wrench. The largest force (279.3 N) is set by the wrench,
# so every combination reaches it, with many paths: stage 1's optimum is one of several, and not the cheapest.
# Expected: every combination ok, and freeing a joint never costs energy (a path with a held length is one with
# it free). Before stage 2 started from the cheapest verified candidate within its cap, nothing held ran out of
# stage 2's iterations, 21-31 held ended Infeasible_Problem_Detected (218.6 J), and 11 held cost 82.2 J against
# 11-31's 78.8 J.
name: figure_eight

manipulator:
  base_side_m: 0.3
  platform_side_m: 0.05
  leg_angles_deg: [90, 210, 330]
  stroke_m: [0.01, 0.29]
  max_speed_m_s: 0.15

trajectory:
  kind: csv
  path: figure_eight.csv
  speed_m_s: 0.005
  phi_deg: 30

wrench:
  kind: tangential
  force_N: 100
  moment_Nm: 10

cases:
  - method: global
    fixed: all-combinations

solver:
  segment_refine: 0             # the poses only: stage 2's start under test, not the refinement
