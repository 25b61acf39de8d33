# A first run in seconds: the paper's spiral at 101 poses (every other key is the
# seed's default, as configs/spiral.yaml lists them), a few cases:
#   python -m prpr_nlp run configs/quickstart.yaml --out results --plots
# then open results/report.md.
name: quickstart

trajectory:
  kind: spiral
  poses: 101

cases:
  - manipulator: 3-RPR          # the non-redundant manipulator: Table 1's last row
    method: evaluate
  - method: evaluate            # every base actuator held at 0.29 m
    initial_rho1_m: [0.29, 0.29, 0.29]
  - method: ppmp                # the paper's two-step PPMP with 11 and 31 held
    fixed: ["11", "31"]
  - method: ppmp                # ... with nothing held (3 DOKR)
  - method: global              # the whole-trajectory NLP, nothing held
