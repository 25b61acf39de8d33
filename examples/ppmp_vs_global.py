"""The paper's PPMP against the whole-trajectory NLP for one DOKR combination (31 held).

The PPMP optimises pose after pose from the best start (Eq. 7); the NLP optimises every
pose at once and never jumps a singularity. Both forces are computed through the same
model, at the poses and between them.

    python examples/ppmp_vs_global.py [OUT_DIR]
"""

from pathlib import Path
import sys

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

import prpr_nlp  # noqa: E402

out = Path(sys.argv[1] if len(sys.argv) > 1 else ".")
out.mkdir(parents=True, exist_ok=True)

scenario = prpr_nlp.load_scenario(prpr_nlp.configs_dir() / "quickstart.yaml")
results = {m: prpr_nlp.solve(scenario, method=m, fixed=["31"]) for m in ("ppmp", "global")}

print(f"{'method':8s} {'status':8s} {'max force N':>12s} {'between poses N':>16s} {'energy J':>9s} crossings")
for m, r in results.items():  # a failed case has no figures: "-"
    num = lambda x, spec: "-" if x is None else format(x, spec)  # noqa: E731
    print(f"{m:8s} {r.status:8s} {num(r.max_force_N, '12.1f')} {num(r.max_force_between_steps_N, '16.4g')} "
          f"{num(r.energy_J, '9.1f')} {r.singularity_crossings}")

fig, axes = plt.subplots(1, 2, figsize=(14, 5), sharey=True)
for ax, (m, r) in zip(axes, results.items()):
    r.plot("forces", ax=ax)
    ax.set_ylim(-400, 400)
fig.savefig(out / "ppmp_vs_global.png", dpi=110)
print(f"wrote {out / 'ppmp_vs_global.png'}")
