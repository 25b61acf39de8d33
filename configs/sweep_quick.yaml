# A small sweep that runs in about a minute on 2 cores: the seed spiral at 101 poses,
# three platform sizes, two DOKR combinations, the PPMP and the whole-trajectory NLP.
#   python -m prpr_nlp sweep configs/sweep_quick.yaml --out sweep_quick --workers 2
# then open sweep_quick/sweep.md (docs/sweeps.md describes the file and the outputs).
name: sweep_quick
base: spiral.yaml               # relative to this file
set:
  trajectory.poses: 101         # every point: 101 poses instead of the seed's 801
vary:
  manipulator.platform_side_m: [0.04, 0.05, 0.06]
cases:                          # replace the seed's 37 cases
  - {method: ppmp, fixed: ["11", "31"]}
  - {method: ppmp, fixed: ["21"]}
  - {method: global, fixed: ["11", "31"]}
  - {method: global, fixed: ["21"]}
