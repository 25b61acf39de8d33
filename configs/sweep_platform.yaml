# The seed spiral (configs/spiral.yaml, 801 poses) over four platform sizes, every DOKR
# combination with the PPMP and the whole-trajectory NLP: 4 points x 16 cases. About 15 minutes on
# 2 cores; minutes on a cluster:
#   python -m prpr_nlp sweep configs/sweep_platform.yaml --out sweep_platform --scheduler tcp://host:8786
name: sweep_platform
base: spiral.yaml               # relative to this file
vary:
  manipulator.platform_side_m: [0.04, 0.05, 0.06, 0.08]
cases:
  - {method: ppmp, fixed: all-combinations}
  - {method: global, fixed: all-combinations}
