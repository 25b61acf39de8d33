"""Load a results folder and make your own figure: det(J2) along the trajectory for every case.

    python -m prpr_nlp run configs/quickstart.yaml --out results
    python examples/own_figure.py results

Without an argument the quick-start scenario is run first, into ./results.
"""

from pathlib import Path
import sys

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

import prpr_nlp  # noqa: E402

folder = Path(sys.argv[1] if len(sys.argv) > 1 else "results")
if not (folder / "summary.json").is_file():
    prpr_nlp.run(prpr_nlp.load_scenario(prpr_nlp.configs_dir() / "quickstart.yaml"), out=folder)
run = prpr_nlp.load_results(folder)  # the same objects as the run that wrote the folder
print(run.table())

fig, ax = plt.subplots(figsize=(9, 5))
for case in run:
    if case.n_poses and case.manipulator == "3-PRPR":
        ax.plot(case.t, case.det_J2, label=f"{case.case} ({case.singularity_crossings} crossings)")
ax.axhline(0.0, color="black", linewidth=0.8)
ax.set_xlabel("time t (s)")
ax.set_ylabel("det(J2) (m)")
ax.set_title("A sign change of det(J2) is a Type-2 singularity crossed between two poses")
ax.legend(fontsize="small")
fig.tight_layout()
fig.savefig(folder / "det_J2.png", dpi=110)
print(f"wrote {folder / 'det_J2.png'}")
