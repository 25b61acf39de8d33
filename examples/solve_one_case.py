"""Solve one case in code and plot it: the paper's PPMP with base actuators 11 and 31 held.

    python examples/solve_one_case.py [OUT_DIR]
"""

from pathlib import Path
import sys

import matplotlib

matplotlib.use("Agg")  # figures to files; drop this line in a notebook

import prpr_nlp  # noqa: E402

out = Path(sys.argv[1] if len(sys.argv) > 1 else ".")
out.mkdir(parents=True, exist_ok=True)

scenario = prpr_nlp.load_scenario(prpr_nlp.configs_dir() / "quickstart.yaml")
result = prpr_nlp.solve(scenario, method="ppmp", fixed=["11", "31"])

print(f"{result.case}: {result.status} ({result.kind.name})")
print(f"max force {result.max_force_N:.1f} N at the poses, {result.max_force_between_steps_N:.3g} N between them")
print(f"energy {result.energy_J:.1f} J, {result.singularity_crossings} singularity crossing(s), "
      f"start rho_11, rho_21, rho_31 = {result.initial_rho1_m} m")
print(f"arrays: tau {result.tau.shape}, rho1 {result.rho1.shape}, det_J2 {result.det_J2.shape}")

fig = result.plot("forces")
fig.savefig(out / "ppmp_fixed-11-31_forces.png", dpi=120)
print(f"wrote {out / 'ppmp_fixed-11-31_forces.png'}")
