# The seed case study of the paper (Section 5.1, Table 1), with the conventions of
# ../shared/paper/conventions.md. Every key is listed with its value.
name: spiral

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
  force_sign: 1                 # -1 reverses the force and keeps the moment (Section 5.2)
  moment_Nm: 10

cases:
  - manipulator: 3-RPR          # Table 1, last row
    method: evaluate
  - method: evaluate            # Table 1, "11, 21 and 31" fixed at the printed lengths
    initial_rho1_m: [0.29, 0.29, 0.29]

solver:
  seed: 0
  between_step_samples: 16      # samples of the segment between two poses
