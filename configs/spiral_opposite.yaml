# Section 5.2 of the paper: the seed case study with the force reversed and the
# moment kept. Otherwise identical to configs/spiral.yaml.
name: spiral_opposite

manipulator:
  base_side_m: 0.3              # O_iO_j
  platform_side_m: 0.05         # B_iB_j
  leg_angles_deg: [90, 210, 330]  # polar angles of O_1, O_2, O_3 (and of B_i at phi = 0)
  stroke_m: [0.01, 0.29]        # [min, max] of every prismatic joint, base and distal (Eq. 8)
  max_speed_m_s: 0.15           # |drho/dt| of every prismatic joint (Eq. 9)

trajectory:
  kind: spiral                  # Eq. (10): r = a exp(beta cot psi) about center_m
  center_m: [-0.05, 0.0]
  a_m: 0.03
  psi_deg: 75
  beta_start_deg: 0
  beta_end_deg: 360
  poses: 801                    # beta_k = k pi / 400
  speed_m_s: 0.005              # constant speed along the exact arc length
  phi_deg: 30                   # platform orientation, held constant

wrench:
  kind: tangential              # Eq. (11): force along the motion, constant moment
  force_N: 100
  force_sign: -1                # Section 5.2: the force reversed, the moment kept
  moment_Nm: 10

cases:
  - manipulator: 3-RPR          # Table 1, last row
    method: evaluate
  - method: evaluate            # Table 1, "11, 21 and 31" fixed at the printed lengths
    initial_rho1_m: [0.29, 0.29, 0.29]
  - method: ppmp-initial-pose   # the original method of [16]: forces minimised at pose 0
  - method: ppmp                # step 1 (Eq. 7) then step 2, for the eight DOKR combinations
    fixed: all-combinations
  - method: ppmp                # the same, keeping the sign of det(J2) in every step
    fixed: all-combinations
    singularity_guard: true
  - method: ppmp-initial-pose
    singularity_guard: true
  - method: global              # the whole-trajectory NLP, for the eight combinations
    fixed: all-combinations
  # Table 1's printed initial configurations, rerun as given (step 2 only)
  - {id: printed_16, method: ppmp, initial: given, initial_rho1_m: [0.288, 0.288, 0.283]}
  - {id: printed_none, method: ppmp, initial: given, initial_rho1_m: [0.054, 0.202, 0.290]}
  - {id: printed_11, method: ppmp, fixed: ["11"], initial: given, initial_rho1_m: [0.010, 0.239, 0.280]}
  - {id: printed_21, method: ppmp, fixed: ["21"], initial: given, initial_rho1_m: [0.259, 0.290, 0.017]}
  - {id: printed_31, method: ppmp, fixed: ["31"], initial: given, initial_rho1_m: [0.019, 0.182, 0.290]}
  - {id: printed_11-21, method: ppmp, fixed: ["11", "21"], initial: given, initial_rho1_m: [0.290, 0.290, 0.290]}
  - {id: printed_11-31, method: ppmp, fixed: ["11", "31"], initial: given, initial_rho1_m: [0.290, 0.290, 0.290]}
  - {id: printed_21-31, method: ppmp, fixed: ["21", "31"], initial: given, initial_rho1_m: [0.074, 0.118, 0.255]}
  - {id: printed_11-21-31, method: ppmp, fixed: ["11", "21", "31"], initial: given, initial_rho1_m: [0.290, 0.290, 0.290]}

solver:
  seed: 0                       # seeds every multistart
  between_step_samples: 16      # samples of the segment between two poses
  step2: newton                 # PPMP step 2: projected Newton (fast) or ipopt (reference)
  newton_iterations: 40
  trust_radius_m: 0.002
  multistart_points: 64         # step 1: Latin hypercube points, besides corners, centre and [16]'s start
  local_searches: 4             # compass searches from the best starts
  local_evaluations: 120        # passes per compass search
  initial_pose_grid: 5          # ppmp-initial-pose: 5 x 5 x 5 local solves at pose 0
  threads: 0                    # passes evaluated in parallel (0: every core)
  singularity_guard: false      # default of the cases' singularity_guard
  guard_margin: 0.002           # |det(J2)| kept above this when guarded, and by global
  formulation: lifted           # global: tau2 variables with J2^T tau2 = F (or condensed: tau2 = J2^-T F)
  dp_grid_m: 0.014              # global: cell of the dynamic-programming initialiser
  dp_start_grids_m: []          # global: further DP grids, the best path of each refined too
  global_refine: 2              # global: best starts refined by IPOPT
  global_ppmp_step1: false      # global: also start from the PPMP's step 1 (slower)
  ipopt_max_iter: 500           # global: IPOPT budget per stage-1 solve
  ipopt_max_wall_s: 600         # global: wall-time safety net per IPOPT solve (binding, it makes
                                #   results depend on the machine's speed; the iteration budgets do not)
  second_stage: energy          # global: then minimise energy (or tau2, or none)
  force_slack: 0.005            # global stage 2 keeps the max force within 0.5 % of stage 1
  stage2_max_iter: 2000         # global: IPOPT budget of stage 2
  segment_points: 0             # global: interior points per segment where |tau| <= t too (0: none on
                                #   every segment; docs/whole_trajectory_evidence.md)
  segment_refine: 6             # global: passes adding points at each segment's peak above t (also alone):
                                #   the force bounded along the whole path; 0: at the poses only, the paper's
  segment_tol: 0.002            # global: the relative excess a segment may have before it is refined
  segment_dp_grid_m: 0.010      # global: cell of the DP that charges an interior point a segment, a start
                                #   of the refinement where bounding the path cost force
  lower_bound: true             # global: the problem without coupling between poses, in the stats
  bound_grid_m: 0.002           # global: its fine grid of the held lengths, around the DP grid's best points
  certify_bound: true           # global: prove a lower bound of it (lower_bound_N; false: none claimed)
  certify_boxes: 500            # global: its budget, boxes of held lengths a sign (past it: proved, lower)
