# ---
# jupyter:
#   jupytext:
#     formats: ipynb,py:percent
#     text_representation:
#       extension: .py
#       format_name: percent
#       format_version: '1.3'
#       jupytext_version: 1.19.8
#   kernelspec:
#     display_name: Python 3
#     language: python
#     name: python3
# ---

# %% [markdown]
# # From the statics to the whole-trajectory NLP: a tutorial that runs
#
# This notebook builds, step by step, the optimisation problems that `prpr_nlp` solves for the kinematically
# redundant **3-PRPR** planar parallel manipulator (the paper in `../shared/paper/`, conventions in
# `conventions.md`). You need calculus and a little Python; no CasADi. Every step runs, prints its numbers and
# draws a figure; the `assert` lines are checks that fail if the numbers move.
#
# 1. The statics of one pose, and what a singularity does to the forces
# 2. The paper's point-to-point scheme (PPMP) as a sequence of small optimisation problems
# 3. The whole trajectory as **one** nonlinear program, written in CasADi's `Opti` (about 40 lines)
# 4. Stage 2: the cheapest trajectory at the same largest force (a lexicographic problem)
# 5. Discretisation: the forces *between* the poses
# 6. Sizes and sparsity, and why an iteration costs time linear in the number of poses
# 7. Exercises
#
# The reference text is `formulation.md`, next to this notebook. The whole notebook runs in about a minute and
# a half on two cores (the scenarios have 101 poses, not the paper's 801, to keep it so).

# %%
import os
import time

import matplotlib

if not os.environ.get("MPLBACKEND"):  # no backend chosen (a CI job without display): draw off-screen
    matplotlib.use("Agg")
import casadi as ca
import matplotlib.pyplot as plt
import numpy as np

import prpr_nlp
from prpr_nlp.evaluation import metrics as M
from prpr_nlp.methods.dp_initialiser import dp_paths

T_START = time.perf_counter()
np.set_printoptions(precision=4, suppress=True)

# The seed case study of the paper, at 101 poses instead of 801 (same spiral, same wrench, coarser sampling).
def scenario(poses=101, **sections):
    """The seed scenario of the paper at `poses` poses, with one case (we solve cases in code)."""
    return prpr_nlp.load_scenario(prpr_nlp.configs_dir() / "spiral.yaml", trajectory={"poses": poses},
                                  cases=[{"method": "global"}], **sections)


sc = scenario(101)
tr = sc.build_trajectory()          # tr.P (N, 2) m, tr.phi (N,) rad, tr.t (N,) s, tr.dt (N-1,) s
F = sc.build_wrench(tr)             # (N, 3): [f_x N, f_y N, m_z N m], the wrench the platform must apply
man = sc.manipulator
model = prpr_nlp.Model(man.geometry, "3-PRPR")   # the package's one model of the kinematics and statics
lo, hi = man.stroke_m                # every prismatic joint stays within [0.01, 0.29] m  (Eq. 8)
vmax = man.max_speed_m_s             # and moves at most 0.15 m/s                          (Eq. 9)
margin = sc.solver["guard_margin"]   # 0.002 m: see "units" in section 1
N = tr.n_poses
print(f"{N} poses over {tr.t[-1]:.1f} s, steps of {tr.dt.min():.2f} to {tr.dt.max():.2f} s; "
      f"stroke [{lo}, {hi}] m, speed limit {vmax} m/s, guard margin {margin} m")

# %% [markdown]
# ## 1. The statics of one pose
#
# **The balance (Eq. 1).** Leg *i* is a distal prismatic actuator between two revolute joints, `A_i` on the
# base slider and `B_i` on the platform. A link with a revolute joint at each end and no load in between can
# only push or pull along itself: it applies the force `tau_i2 n_i2` to the platform at `B_i`, with
# `n_i2 = (B_i - A_i) / |B_i - A_i|` and `tau_i2` the actuator's force. The platform is in equilibrium with the
# wrench `F = [f_e; m_ez]` it applies, so the forces and the moments about `P` balance:
#
# $$\sum_i \tau_{i2}\, \mathbf n_{i2} = \mathbf f_e, \qquad
#   \sum_i \tau_{i2}\, \mathbf k \cdot (\mathbf{PB}_i \times \mathbf n_{i2}) = m_{ez}
#   \quad\Longleftrightarrow\quad J_2^T \boldsymbol\tau_2 = \mathbf F \quad \text{(Eqs. 1, 2)}$$
#
# (`k` here is the unit vector along z; in the code `k` is the pose index.) Three equations, three unknowns:
# `tau2 = J2^-T F` (Eq. 5), unique whenever `det(J2) != 0`.
#
# **The base actuators (Eq. 4).** The base slider of leg *i* can only move along its rail `n_i1`. At `A_i` it
# receives the leg's reaction, of size `tau_i2` along `n_i2`; the rail's guides take the component across the
# rail, the actuator the component along it: `tau_i1 = (n_i1 . n_i2) tau_i2`, i.e. `tau1 = A tau2` with
# `A = diag(n_i1 . n_i2)`.
#
# **Where the decision variables come from.** Given the platform pose `(P, phi)`, the base lengths
# `rho1 = (rho_11, rho_21, rho_31)` fix `A_i = O_i + rho_i1 n_i1`, hence the legs, the distal lengths
# `rho_i2 = |B_i - A_i|` and all six forces. Every `rho1` within the strokes is a valid configuration: three free
# numbers at every pose, the three degrees of kinematic redundancy. Choosing them well is the whole problem.
#
# `Model.expressions` returns these formulas as CasADi expressions of whatever symbols you pass. Below we pass
# numbers for one pose and check Eq. 1 and Eq. 4 against a computation by hand.

# %%
k0 = 0
rho1_0 = np.array([0.054, 0.202, 0.290])       # Table 1's printed start for "none fixed"
ex = model.expressions(ca.DM(tr.P[k0]), tr.phi[k0], ca.DM(rho1_0), ca.DM(F[k0]))
J2T, tau2, tau1 = (np.array(ex[n]) for n in ("J2T", "tau2", "tau1"))
print("J2^T =\n", J2T, "\ndet(J2) =", float(ex["det_J2"]), "m")
print("tau2 =", tau2.ravel(), "N;  tau1 =", tau1.ravel(), "N")

# The same by hand, from the geometry: O_i, n_i1, A_i, B_i, then the balance of forces and moments.
g = man.geometry
th = np.radians(g.leg_angles_deg)
O, n1 = model.O, model.n1                                   # 2x3: base vertices and rail directions
A_pts = O + rho1_0 * n1
PB = g.platform_radius_m * np.vstack([np.cos(th + tr.phi[k0]), np.sin(th + tr.phi[k0])])
d = tr.P[k0][:, None] + PB - A_pts                          # leg vectors B_i - A_i
n2 = d / np.linalg.norm(d, axis=0)
J2T_hand = np.vstack([n2, PB[0] * n2[1] - PB[1] * n2[0]])   # [n_i2; k.(PB_i x n_i2)]
assert np.allclose(J2T_hand, J2T, atol=1e-12)
assert np.allclose(J2T @ tau2, F[k0][:, None], atol=1e-9)                  # Eq. 2 holds
assert np.allclose(tau1.ravel(), np.sum(n1 * n2, axis=0) * tau2.ravel())  # Eq. 4 holds
print("Eq. 1, 2 and 4 check by hand")

# %% [markdown]
# **Units, and what `guard_margin = 0.002` means.** The first two rows of `J2^T` are unit vectors (no unit); the
# third row holds lever arms `k . (PB_i x n_i2)`, in metres (at most the platform radius, 0.029 m here). The
# determinant is linear in that row, so **`det(J2)` is in metres**, and `tau2 = adj(J2^T) F / det(J2)` gives
# newtons: a moment of 10 N m over a determinant of 0.002 m is a force of the order of 5,000 N. The guard
# `s det(J2) >= 0.002 m` therefore keeps the forces finite and the sign of `det(J2)` fixed, but does not by itself
# keep them small: the objective does that. A Type-2 singularity (`det(J2) = 0`, Section 3.2) is where the legs'
# lines meet in one point or are parallel: the platform can then not resist a moment (or a force across the
# legs), and the forces needed grow without bound.
#
# **A landscape of one pose.** Hold `rho_31` and draw the largest of the six forces over `(rho_11, rho_21)`. The
# black curve is `det(J2) = 0`, the dashed ones `|det(J2)| = 0.002 m`.

# %%
n_grid = 161
gr = np.linspace(lo, hi, n_grid)
R11, R21 = np.meshgrid(gr, gr, indexing="ij")
rho31 = 0.20
grid_rho1 = np.column_stack([R11.ravel(), R21.ravel(), np.full(R11.size, rho31)])
k_land = 94
ev = model.evaluate(np.repeat(tr.P[k_land][None], R11.size, 0), tr.phi[k_land], grid_rho1, F[k_land])
fmax = np.abs(np.hstack([ev["tau1"], ev["tau2"]])).max(axis=1).reshape(R11.shape)
det_grid = ev["det_J2"].reshape(R11.shape)
ok = (ev["rho2"].min(axis=1) >= lo).reshape(R11.shape) & (ev["rho2"].max(axis=1) <= hi).reshape(R11.shape)

fig, ax = plt.subplots(figsize=(6, 5))
cs = ax.pcolormesh(gr, gr, np.log10(np.where(ok, fmax, np.nan)).T, shading="auto", cmap="viridis", vmax=4)
fig.colorbar(cs, label="log10 max |tau| (N)")
ax.contour(gr, gr, det_grid.T, levels=[0], colors="k")
ax.contour(gr, gr, det_grid.T, levels=[-margin, margin], colors="w", linestyles="--")
i_min = np.unravel_index(np.nanargmin(np.where(ok, fmax, np.nan)), fmax.shape)
ax.plot(gr[i_min[0]], gr[i_min[1]], "r*", ms=12)
ax.set(xlabel="rho_11 (m)", ylabel="rho_21 (m)", title=f"pose {k_land}, rho_31 = {rho31} m (blank: a distal "
       "stroke broken)")
plt.show()
near = ok & (np.abs(det_grid) < 0.2 * margin)
print(f"best point of the slice: {fmax[i_min]:.0f} N at det(J2) = {det_grid[i_min]:.4f} m; "
      f"|det(J2)| ranges up to {np.abs(det_grid[ok]).max():.3f} m on it")
print(f"within 0.0004 m of det = 0 the largest force is at least {fmax[near].min():.0f} N")
assert near.any() and fmax[near].min() > 5 * fmax[i_min]   # near the singular curve the forces explode

# %% [markdown]
# The blank band is where leg 2's distal length would be below its stroke: its base point `A_2` passes close by
# `B_2`, `n_22` flips, and `det(J2)` changes sign across the band too (the dotted part of the curve). Elsewhere,
# both signs of `det(J2)` are good places to be: there is a low valley on each side of the black curve. A
# trajectory may use either, but a physical motion cannot pass from one to the other without crossing the curve,
# where the forces are unbounded. Keep this picture in mind for section 2.
#
# ## 2. The paper's PPMP as optimisation
#
# **Step 2, the pose problem (Eqs. 6, 8, 9).** At pose `k`, knowing pose `k-1`, choose the base lengths that
# minimise the sum of squared forces, within the strokes, and with every joint's speed over the step within the
# limit:
#
# $$\min_{\rho_1(k)} \ \tau(k)^T\tau(k) \quad \text{s.t.} \quad \rho_{min} \le \rho_{ij}(k) \le \rho_{max}, \quad
#   |\rho_{ij}(k) - \rho_{ij}(k-1)| \le v_{max}\, \Delta t_{k-1} \qquad (i = 1..3,\ j = 1, 2).$$
#
# The velocity limit of Eq. 9 becomes a finite difference times the step time: linear in the base lengths, a
# smooth function of them for the distal ones. Each pose problem is small (3 unknowns, 12 constraints) and
# smooth where `det(J2) != 0`. We write it once with CasADi's `Opti`: `opti.variable` for unknowns,
# `opti.parameter` for data that change from pose to pose, `opti.minimize` and `opti.subject_to`; then
# `opti.to_function` turns the problem into a function *(data, initial guess) -> solution*, solved by IPOPT.

# %%
IPOPT_QUIET = {"print_level": 0, "sb": "yes"}


def pose_problem():
    opti = ca.Opti()
    x = opti.variable(3)                                   # rho_11, rho_21, rho_31 at pose k
    x_prev, rho2_prev = opti.parameter(3), opti.parameter(3)
    P, phi, Fk, dt = opti.parameter(2), opti.parameter(), opti.parameter(3), opti.parameter()
    e = model.expressions(P, phi, x, Fk)                   # the one model, on symbols
    opti.minimize(ca.sumsqr(ca.vertcat(e["tau1"], e["tau2"])))                    # Eq. 6
    opti.subject_to(opti.bounded(lo, x, hi))                                      # Eq. 8, base
    opti.subject_to(opti.bounded(lo, e["rho2"], hi))                              # Eq. 8, distal
    opti.subject_to(opti.bounded(-vmax * dt, x - x_prev, vmax * dt))              # Eq. 9, base
    opti.subject_to(opti.bounded(-vmax * dt, e["rho2"] - rho2_prev, vmax * dt))   # Eq. 9, distal
    opti.solver("ipopt", {"print_time": False, "expand": True}, IPOPT_QUIET)
    return opti.to_function("pose_step", [x_prev, rho2_prev, P, phi, Fk, dt, x], [x])


pose_step = pose_problem()


def ppmp_pass(r0):
    """Step 2 of the PPMP: pose 0 as given, then each pose from the previous one (its initial guess too)."""
    R = np.zeros((N, 3))
    R[0] = r0
    rho2 = model.evaluate(tr.P[:1], tr.phi[:1], R[:1], F[:1])["rho2"][0]
    for k in range(1, N):
        R[k] = np.asarray(pose_step(R[k - 1], rho2, tr.P[k], tr.phi[k], F[k], tr.dt[k - 1], R[k - 1])).ravel()
        rho2 = model.evaluate(tr.P[k:k + 1], tr.phi[k:k + 1], R[k:k + 1], F[k:k + 1])["rho2"][0]
    return R


def summary(R):
    """Max force at the poses, sign changes of det(J2), max force between poses, energy: through the model."""
    steps = M.pose_table(model, tr, F, R)
    return {"max_N": M.max_force(steps), "crossings": M.singularity_crossings(steps["det_J2"]),
            "between_N": M.max_force_between_steps(model, tr, F, R, 16), "energy_J": M.energy(steps),
            "det": steps["det_J2"]}


t0 = time.perf_counter()
R_pass = ppmp_pass(rho1_0)
s_pass = summary(R_pass)
print(f"one pass from {rho1_0}: {s_pass['max_N']:.1f} N at the poses, {s_pass['crossings']} sign change(s) of "
      f"det(J2), {time.perf_counter() - t0:.1f} s")
# the package's step 2 from the same start (a projected Newton method, not IPOPT) finds the same pass
pkg_pass = prpr_nlp.solve(sc, method="ppmp", fixed=[], initial="given", initial_rho1_m=list(rho1_0))
differ = np.flatnonzero(np.abs(pkg_pass.rho1 - R_pass).max(axis=1) > 1e-3)
print(f"the package's ppmp from the same start: {pkg_pass.max_force_N:.1f} N, {pkg_pass.singularity_crossings} sign "
      f"change(s); the base lengths differ by more than 1 mm at pose(s) {differ.tolist()} only")
assert abs(pkg_pass.max_force_N - s_pass["max_N"]) < 1e-3 * s_pass["max_N"] and len(differ) <= 2

# %% [markdown]
# Where the two passes differ, they differ by a jump between the valleys of section 1: the same jump, one pose
# apart (see below).
#
# **Step 1, the outer search (Eq. 7).** The pass depends on its start `rho1(0)`. The paper chooses the start
# that minimises the largest force of the whole pass, `max_k |tau_k|`, by a multistart of a local solver (MATLAB's
# *MultiStart* with *fmincon*, 30 points). Seen as optimisation it is an *outer* problem whose objective is a
# whole inner pass: non-smooth (a max, and a pass that may switch branches) and expensive. A few seeded random
# starts show the idea (the package's `ppmp` method does 64 Latin-hypercube points and compass searches).

# %%
rng = np.random.default_rng(0)
outer = [rho1_0] + list(rng.uniform(lo, hi, size=(4, 3)))
rows = []
for r0 in outer:
    s = summary(ppmp_pass(r0))
    rows.append((r0, s["max_N"], s["crossings"]))
    print(f"start {np.round(r0, 3)}:  max force at the poses {s['max_N']:8.1f} N,  det(J2) sign changes "
          f"{s['crossings']}")
best = min(rows, key=lambda r: r[1])
print(f"Eq. 7 keeps the start {np.round(best[0], 3)} ({best[1]:.1f} N)")

# %% [markdown]
# **It jumps a singularity.** Eq. 7 and Eq. 6 look only at the poses. Between two poses the pass may move the
# base lengths from one valley of the landscape to the other, changing the sign of `det(J2)`. At both poses the
# forces are moderate; on the way between them (the platform, the wrench and the lengths moving linearly over
# the step) `det(J2)` passes through zero and the force is unbounded. `max_force_between_steps` samples the
# segment and bisects the sign change.

# %%
det = s_pass["det"]
jumps = np.flatnonzero(np.sign(det[1:]) != np.sign(det[:-1]))
kj = int(jumps[0])
print(f"det(J2) = {det[kj]:+.4f} m at pose {kj} and {det[kj + 1]:+.4f} m at pose {kj + 1}; "
      f"base lengths {R_pass[kj]} -> {R_pass[kj + 1]} m")
print(f"max force at the poses {s_pass['max_N']:.1f} N; between the poses {s_pass['between_N']:.3g} N")
assert np.sign(det[kj]) != np.sign(det[kj + 1])       # the sign of det(J2) changes between two poses
assert s_pass["between_N"] > 1e6                      # ... and between them the force is unbounded
assert s_pass["max_N"] < 400                          # ... although at the poses it looks fine

u = np.linspace(0, 1, 401)
tau_seg, det_seg = M.segment_forces(model, tr, F, R_pass, np.array([kj]), 399)
fig, (a1, a2) = plt.subplots(1, 2, figsize=(11, 3.5))
a1.plot(det, ".-")
a1.axhline(0, color="k", lw=0.5)
a1.set(xlabel="pose k", ylabel="det(J2) (m)", title="PPMP pass: det(J2) at the poses")
a2.semilogy(u, tau_seg[0])
a2.set(xlabel=f"fraction of the step from pose {kj} to {kj + 1}", ylabel="max |tau| (N)",
       title="the force on the way")
plt.show()

# %% [markdown]
# ## 3. The whole trajectory as one NLP, in CasADi `Opti`
#
# Instead of one small problem per pose, take the base lengths at **all** poses as the unknowns of one problem
# and minimise the largest force over the whole trajectory directly, with every constraint at once. Ingredients:
#
# * **Variables.** The free base lengths at every pose, `X` (3 x N, or fewer rows when some are held). A *held*
#   actuator (Section 4.2 of the paper: locked for the whole trajectory) is **one** variable `h_i` shared by every
#   pose: the optimiser chooses its length once. In the *lifted* form the distal forces `tau2` (3 x N) are
#   variables too, tied to the lengths by the statics `J2^T tau2 = F` as equality constraints; in the *condensed*
#   form they are the expression `J2^-T F` of the lengths.
# * **The epigraph.** `max_{k,j} |tau_j(k)|` is not differentiable (it has kinks wherever the largest force
#   changes hands, and `|.|` has one at zero), and IPOPT needs first and second derivatives. Add one variable `t`
#   and minimise it subject to `-t <= tau_j(k) <= t` for all six actuators at every pose: smooth constraints,
#   and at the optimum `t` is the largest force.
# * **Velocity limits as finite differences** between neighbouring poses, as in step 2 (Eq. 9, times `dt`).
# * **The sign of `det(J2)`.** `s det(J2(k)) >= margin` at every pose, with one sign `s` for the whole
#   trajectory: no sign change from one pose to the next (the jump of section 2 is infeasible).
# * **Leg swing.** `d_i(k) . d_i(k+1) >= 0` with `d_i = B_i - A_i`: a leg turns by at most 90 degrees per
#   step, which keeps it longer than `rho_min / sqrt(2)` on the whole segment between the poses, so that no leg
#   swings through its base point between two poses (see `formulation.md` for what this does and does not
#   guarantee).
#
# One pose of the model becomes a CasADi `Function`, and `.map(N)` applies it to all poses at once: the NLP is
# built from one symbolic pose, not from N copies.

# %%
def pose_function(lifted):
    """One pose: (rho1, P, phi, F, tau2) -> (rho2, tau (6), det(J2), d = B - A (6), statics residual (3))."""
    r1, P, phi, Fk, t2 = ca.SX.sym("rho1", 3), ca.SX.sym("P", 2), ca.SX.sym("phi"), ca.SX.sym("F", 3), \
        ca.SX.sym("tau2", 3)
    e = model.expressions(P, phi, r1, Fk)
    if lifted:   # tau2 is a variable; the statics J2^T tau2 = F (Eq. 2) are a constraint; tau1 = A tau2 (Eq. 4)
        tau, res = ca.vertcat(e["a_diag"] * t2, t2), e["J2T"] @ t2 - Fk
    else:        # tau2 = J2^-T F (Eq. 5) through the adjugate, tau1 = A tau2
        tau, res = ca.vertcat(e["tau1"], e["tau2"]), ca.DM.zeros(3)
    return ca.Function("pose", [r1, P, phi, Fk, t2], [e["rho2"], tau, e["det_J2"], ca.vec(e["B"] - e["A"]), res])


def trajectory_nlp(tr, F, fixed=(), sign=1.0, lifted=True, swing=True):
    N = tr.n_poses
    opti = ca.Opti()
    free = [i for i in range(3) if f"{i + 1}1" not in fixed]
    X = opti.variable(len(free), N)                           # free base lengths, one column per pose
    h = opti.variable(3 - len(free)) if len(free) < 3 else None  # held lengths: one number each, all poses
    rows, j = [], 0
    for i in range(3):
        if i in free:
            rows.append(X[free.index(i), :])
        else:
            rows.append(ca.repmat(h[j], 1, N))
            j += 1
    rho1 = ca.vertcat(*rows)                                  # 3 x N
    t = opti.variable()                                       # the epigraph variable
    tau2 = opti.variable(3, N) if lifted else ca.DM.zeros(3, N)
    rho2, tau, det, d, res = pose_function(lifted).map(N)(rho1, tr.P.T, tr.phi[None, :], F.T, tau2)
    opti.minimize(t)
    if lifted:
        opti.subject_to(ca.vec(res) == 0)                     # statics J2^T tau2 = F at every pose (Eq. 2)
    opti.subject_to(ca.vec(tau) <= t)                         # epigraph: -t <= tau_j(k) <= t
    opti.subject_to(ca.vec(-tau) <= t)
    opti.subject_to(opti.bounded(lo, ca.vec(X), hi))          # strokes (Eq. 8)
    if h is not None:
        opti.subject_to(opti.bounded(lo, h, hi))
    opti.subject_to(opti.bounded(lo, ca.vec(rho2), hi))
    reach = np.tile(vmax * tr.dt, (3, 1))                     # speed limits as finite differences (Eq. 9)
    if free:
        opti.subject_to(opti.bounded(-reach[free], X[:, 1:] - X[:, :-1], reach[free]))
    opti.subject_to(opti.bounded(-reach, rho2[:, 1:] - rho2[:, :-1], reach))
    opti.subject_to(sign * det >= margin)                     # one sign of det(J2) at every pose
    if swing:                                                 # leg swing: d_i(k) . d_i(k+1) >= 0
        for i in range(3):
            opti.subject_to(d[2 * i, 1:] * d[2 * i, :-1] + d[2 * i + 1, 1:] * d[2 * i + 1, :-1] >= 0)
    return dict(opti=opti, X=X, h=h, t=t, tau2=tau2, rho1=rho1, rho2=rho2, tau=tau, det=det, free=free,
                lifted=lifted, tr=tr, F=F)


def solve(nlp, start, max_iter=500, **ipopt):
    """Solve from base lengths `start` (N, 3); the other variables start where the model puts them."""
    opti, free = nlp["opti"], nlp["free"]
    ev = model.evaluate(nlp["tr"].P, nlp["tr"].phi, start, nlp["F"])
    opti.set_initial(nlp["X"], start[:, free].T)
    if nlp["h"] is not None:
        opti.set_initial(nlp["h"], start[0, [i for i in range(3) if i not in free]])
    if nlp["lifted"]:
        opti.set_initial(nlp["tau2"], ev["tau2"].T)
    opti.set_initial(nlp["t"], np.abs(np.hstack([ev["tau1"], ev["tau2"]])).max())
    opti.solver("ipopt", {"print_time": False, "expand": True}, {**IPOPT_QUIET, "max_iter": max_iter, **ipopt})
    t0 = time.perf_counter()
    try:
        sol = opti.solve()
    except RuntimeError:          # IPOPT did not converge: look at its last iterate anyway
        sol = opti.debug
    st = opti.stats()
    return dict(sol=sol, rho1=np.asarray(sol.value(nlp["rho1"])).T.reshape(-1, 3), t=float(sol.value(nlp["t"])),
                status=st["return_status"], iterations=st["iter_count"], seconds=time.perf_counter() - t0)

# %% [markdown]
# **A constant start.** Give IPOPT every base length at 0.15 m (mid-stroke) and its default options, with the
# package's budget of 500 iterations.

# %%
nlp = trajectory_nlp(tr, F, sign=+1.0)
print(f"lifted NLP at {N} poses: {nlp['opti'].nx} variables, {nlp['opti'].ng} constraints")
s_c0 = summary(np.full((N, 3), 0.15))
print(f"the start itself: {s_c0['max_N']:.0f} N, det(J2) from {s_c0['det'].min():+.3f} to {s_c0['det'].max():+.3f} m "
      f"({s_c0['crossings']} sign change): infeasible for either sign")
const = solve(nlp, np.full((N, 3), 0.15))
s_const = summary(const["rho1"])
print(f"constant start: IPOPT {const['status']} after {const['iterations']} iterations, {const['seconds']:.1f} s; "
      f"max force {s_const['max_N']:.4g} N at the poses, {s_const['crossings']} sign changes of det(J2)")

# %% [markdown]
# It fails, or ends far from any good answer: the problem is non-convex (section 1's landscape has two valleys
# at every pose, and the trajectory must choose one side of the singular curve for all of them), and a start
# that changes the sign of `det(J2)` along the trajectory, as this one does, is infeasible for either sign and must
# first be repaired: IPOPT spends its budget moving between the valleys.
#
# **The package's initialiser.** `prpr_nlp.methods.dp_initialiser.dp_paths` solves a dynamic programme on a grid
# of base lengths (cell 14 mm) for each sign of `det(J2)`: the min-max path over "knots" a few poses apart, within
# the base speed limits and the leg-swing rule (`formulation.md` says what it does and does not ensure). Start
# the same NLP, with the same IPOPT options, from its better path.

# %%
t0 = time.perf_counter()
dp = dp_paths(model, tr, F, [], man.stroke_m, vmax, sc.solver["dp_grid_m"], margin, 1, sc.solver["max_leg_swing_deg"])
dp_sign = min(dp, key=lambda s: dp[s][1])
print(f"dynamic programme: {time.perf_counter() - t0:.1f} s; min-max value on the grid "
      + ", ".join(f"{'+' if s > 0 else '-'}: {v:.1f} N" for s, (_, v) in dp.items()))
nlp = trajectory_nlp(tr, F, sign=dp_sign)
warm = solve(nlp, dp[dp_sign][0])
s_opt = summary(warm["rho1"])
R_opt, t_opt = warm["rho1"], s_opt["max_N"]
print(f"\n{'start':<22}{'IPOPT':<30}{'iterations':>11}{'max force (N)':>16}{'sign changes':>14}")
print(f"{'constant 0.15 m':<22}{const['status']:<30}{const['iterations']:>11}{s_const['max_N']:>16.4g}"
      f"{s_const['crossings']:>14}")
print(f"{'dynamic programme':<22}{warm['status']:<30}{warm['iterations']:>11}{s_opt['max_N']:>16.2f}"
      f"{s_opt['crossings']:>14}")
assert warm["status"] == "Solve_Succeeded" and s_opt["crossings"] == 0
assert const["status"] != "Solve_Succeeded" or s_const["max_N"] > 1.5 * t_opt   # the constant start is no good

# %% [markdown]
# **Check against the package.** `prpr_nlp.solve(..., method="global")` builds the same NLP
# (`prpr_nlp/methods/whole_trajectory.py`), starts it from the DP paths and from PPMP passes, and keeps the best
# verified solution. Its stage 2 (section 4) is switched off here to save time; stage 1 is what we compare.

# %%
solver_opts = {"second_stage": "none"}
if "segment_points" in sc.solver:      # bound the forces at the poses only, as the NLP above does
    solver_opts.update(segment_points=0, segment_refine=0)
sc_g = scenario(101, solver=solver_opts)
t0 = time.perf_counter()
res_g = prpr_nlp.solve(sc_g, method="global", fixed=[])
print(f"package global: {res_g.max_force_N:.2f} N ({res_g.status}, {time.perf_counter() - t0:.1f} s); "
      f"this notebook's Opti: {t_opt:.2f} N; difference {100 * (t_opt / res_g.max_force_N - 1):+.3f} %")
print(f"largest difference in base lengths: {np.abs(R_opt - res_g.rho1).max() * 1000:.1f} mm")
assert abs(t_opt - res_g.max_force_N) <= 0.005 * res_g.max_force_N

fig, ax = plt.subplots(1, 2, figsize=(11, 3.5))
ax[0].plot(tr.t, R_pass, "--", lw=1)
ax[0].set_prop_cycle(None)
ax[0].plot(tr.t, R_opt)
ax[0].set(xlabel="t (s)", ylabel="rho_i1 (m)", title="base lengths: PPMP pass (dashed), whole-trajectory NLP")
tau_opt = np.abs(np.hstack([model.evaluate(tr.P, tr.phi, R_opt, F)[k] for k in ("tau1", "tau2")]))
ax[1].plot(tr.t, tau_opt)
ax[1].axhline(t_opt, color="k", ls=":", label="t*")
ax[1].set(xlabel="t (s)", ylabel="|tau| (N)", title="the six forces at the optimum")
ax[1].legend()
plt.show()
active = np.flatnonzero(tau_opt.max(axis=1) >= (1 - 1e-3) * t_opt)
print(f"poses within 0.1 % of t*: {active.tolist()}")

# %% [markdown]
# Only a few poses reach `t*` (there the epigraph is active); everywhere else the forces are below it, and stage
# 1 does not care how the lengths move there. That is typical of a min-max problem, and it is why the optimum is
# not unique away from the worst poses: the package's solution and this one have the same `t*` but base lengths
# up to many millimetres apart. Section 4 uses that freedom.
#
# ## 4. Stage 2: the cheapest trajectory at the same largest force
#
# Minimising the largest force says nothing about the poses where the force is below `t*`: the base lengths
# there can move in many ways at the same optimum. A **lexicographic** (epsilon-constraint) second stage uses
# that freedom: keep the largest force within 0.5 % of `t*`, and minimise the energy of Table 1,
# `E = sum_k sum_j |tau_j(k) (rho_j(k+1) - rho_j(k))|`.
#
# The absolute value is smoothed, `|w| ~ sqrt(w^2 + eps^2) - eps` with `eps = 0.01 J` per term, so stage 2
# minimises a *surrogate* of the energy (the printed energies are always the exact sum). The exact alternative
# (variables `E_jk >= w_jk`, `E_jk >= -w_jk`, minimise `sum E_jk`) adds 6(N-1) variables and 12(N-1) constraints;
# in the package it made IPOPT about 50 times slower (exercise 7 measures it here). The start is a stage-1
# optimum with many constraints active; IPOPT's monotone barrier update and warm-start options keep it from
# leaving that point.

# %%
opti = nlp["opti"]
rho_all, tau_all = ca.vertcat(nlp["rho1"], nlp["rho2"]), nlp["tau"]
work = tau_all[:, :-1] * (rho_all[:, 1:] - rho_all[:, :-1])          # work of each actuator over each step (J)
eps = 0.01
smoothed = ca.sum1(ca.sum2(ca.sqrt(work ** 2 + eps ** 2) - eps))
cap = (1 + 0.005) * t_opt
opti.subject_to(nlp["t"] <= cap)
opti.minimize(smoothed)
warm_opts = {"mu_strategy": "monotone", "warm_start_init_point": "yes", "mu_init": 1e-5, "bound_push": 1e-6,
             "bound_frac": 1e-6, "slack_bound_push": 1e-6, "slack_bound_frac": 1e-6, "warm_start_bound_push": 1e-6,
             "warm_start_slack_bound_push": 1e-6, "warm_start_mult_bound_push": 1e-6}
stage2 = solve(nlp, R_opt, max_iter=1000, **warm_opts)
s2 = summary(stage2["rho1"])
smooth_of = ca.Function("smoothed", [opti.x], [smoothed])
print(f"stage 2: IPOPT {stage2['status']} after {stage2['iterations']} iterations, {stage2['seconds']:.1f} s")
print(f"{'':<10}{'max force (N)':>15}{'energy (J)':>12}{'smoothed (J)':>14}")
smooth1 = float(smooth_of(warm["sol"].value(opti.x)))
print(f"{'stage 1':<10}{s_opt['max_N']:>15.2f}{s_opt['energy_J']:>12.1f}{smooth1:>14.1f}")
print(f"{'stage 2':<10}{s2['max_N']:>15.2f}{s2['energy_J']:>12.1f}{float(stage2['sol'].value(smoothed)):>14.1f}")
assert s2["max_N"] <= cap * (1 + 1e-6) and s2["crossings"] == 0     # the same force (within the 0.5 % cap)
assert s2["energy_J"] < 0.8 * s_opt["energy_J"]                       # ... and much less energy

fig, ax = plt.subplots(figsize=(7, 3.5))
ax.plot(tr.t, np.abs(np.hstack([model.evaluate(tr.P, tr.phi, R_opt, F)[k] for k in ("tau1", "tau2")])).max(1),
        label=f"stage 1 ({s_opt['energy_J']:.0f} J)")
ax.plot(tr.t, np.abs(np.hstack([model.evaluate(tr.P, tr.phi, stage2["rho1"], F)[k] for k in ("tau1", "tau2")]))
        .max(1), label=f"stage 2 ({s2['energy_J']:.0f} J)")
ax.axhline(cap, color="k", ls=":", label="cap")
ax.set(xlabel="t (s)", ylabel="max |tau| at the pose (N)", title="same largest force, different trajectories")
ax.legend()
plt.show()

# %% [markdown]
# ## 5. Discretisation: the forces between the poses
#
# The epigraph bounds the forces **at the poses**. The real motion passes through every configuration between
# them; the package measures it on the straight segments between consecutive poses (pose, wrench and base
# lengths interpolated linearly, 16 samples per step, refined around the largest). At 101 poses a step lasts up
# to 2 s, and the speed limit allows a base length to move up to 0.3 m in it: a lot can happen between two
# poses.

# %%
print(f"101 poses: {s_opt['max_N']:.1f} N at the poses, {s_opt['between_N']:.1f} N between them")
assert s_opt["between_N"] > 1.2 * s_opt["max_N"]

sc201 = scenario(201)
tr201 = sc201.build_trajectory()
F201 = sc201.build_wrench(tr201)
dp201 = dp_paths(model, tr201, F201, [], man.stroke_m, vmax, sc.solver["dp_grid_m"], margin, 1,
                 sc.solver["max_leg_swing_deg"])
sg201 = min(dp201, key=lambda s: dp201[s][1])
sol201 = solve(trajectory_nlp(tr201, F201, sign=sg201), dp201[sg201][0])
st201 = M.pose_table(model, tr201, F201, sol201["rho1"])
at201, btw201 = M.max_force(st201), M.max_force_between_steps(model, tr201, F201, sol201["rho1"], 16)
print(f"201 poses: {at201:.1f} N at the poses, {btw201:.1f} N between them ({sol201['status']})")

# %% [markdown]
# Twice the poses did not help: the between-pose force of the 201-pose optimum is *larger*. The stage-1
# optimum is not unique away from the worst poses (section 4), and nothing in the problem looks between the
# poses, so what happens there is an accident of where IPOPT stopped. More poses shorten the steps (the
# package's 801-pose `global` run of the poses-only problem, `segment_refine: 0`, in
# `benchmarks/results/reference.md`, after its stage 2: 240.5 N at the poses, 264.1 N between them), but they
# bound nothing between the poses either. (The package's default adds points where a segment exceeds `t`:
# `docs/formulation.md`, "Forces between poses".) (The 401- and 801-pose problems are not
# solved here: the initialiser alone takes several seconds each on two shared cores, more than this notebook's
# budget allows.)
#
# **Interior points** put the gap into the problem: keep 101 poses, but add the statics and the epigraph at
# points inside each segment, at the linearly interpolated pose, wrench and lengths. In the lifted form each
# interior point brings its own `tau2` variables (3 per segment) and equations. Here one point, the midpoint of
# every segment, started from the stage-1 optimum.

# %%
def add_interior_points(nlp, fractions):
    opti, tr_, F_, N_ = nlp["opti"], nlp["tr"], nlp["F"], nlp["tr"].n_poses
    for u in fractions:
        lerp = lambda A: (1 - u) * A[:-1] + u * A[1:]
        r1 = (1 - u) * nlp["rho1"][:, :-1] + u * nlp["rho1"][:, 1:]
        t2 = opti.variable(3, N_ - 1)
        _, tau_u, det_u, _, res_u = pose_function(True).map(N_ - 1)(r1, lerp(tr_.P).T, lerp(tr_.phi)[None, :],
                                                                   lerp(F_).T, t2)
        opti.subject_to(ca.vec(res_u) == 0)
        opti.subject_to(ca.vec(tau_u) <= nlp["t"])
        opti.subject_to(ca.vec(-tau_u) <= nlp["t"])
        opti.subject_to(dp_sign * det_u >= margin)
        ev_u = model.evaluate(lerp(tr_.P), lerp(tr_.phi), lerp(R_opt), lerp(F_))
        opti.set_initial(t2, ev_u["tau2"].T)
    return nlp


nlp_mid = add_interior_points(trajectory_nlp(tr, F, sign=dp_sign), [0.5])
mid = solve(nlp_mid, R_opt)
s_mid = summary(mid["rho1"])
print(f"{'101 poses':<28}{'at the poses (N)':>18}{'between (N)':>13}")
print(f"{'  poses only':<28}{s_opt['max_N']:>18.1f}{s_opt['between_N']:>13.1f}")
print(f"{'  + the midpoint of each step':<28}{s_mid['max_N']:>18.1f}{s_mid['between_N']:>13.1f}   "
      f"(IPOPT {mid['status']}, {mid['iterations']} iterations)")
print(f"{'201 poses, poses only':<28}{at201:>18.1f}{btw201:>13.1f}")
assert mid["status"] == "Solve_Succeeded" and s_mid["crossings"] == 0
assert s_mid["between_N"] < s_opt["between_N"] - 50        # the midpoints remove most of the gap ...
assert s_mid["max_N"] <= s_opt["max_N"] * 1.01            # ... here at no cost at the poses

# %% [markdown]
# One interior point removes most of the excess; the remainder peaks at other fractions of a few long steps,
# and more interior points (or more poses) bound it further, at the price of a larger problem. The package's
# version of this is described in `formulation.md` ("Forces between poses, and how close to optimal").
#
# ## 6. Sizes and sparsity
#
# How big is the NLP, and why does IPOPT still solve it quickly? Count the variables and constraints of the
# condensed and lifted forms, and draw the sparsity pattern of the constraint Jacobian `dg/dx` (a dot where a
# constraint depends on a variable) at 11 poses, so that the pattern is readable.

# %%
def sizes(n, lifted):
    """The NLP of section 3 at n poses: the Opti, and the sparsity of dg/dx and of the Hessian of the Lagrangian."""
    s_n = scenario(n)
    tr_n = s_n.build_trajectory()
    o = trajectory_nlp(tr_n, s_n.build_wrench(tr_n), lifted=lifted)["opti"]
    fg = ca.Function("nlp", [o.x, o.p], [o.f, o.g]).expand()     # the problem as one expression graph (SX)
    x, lam = ca.SX.sym("x", o.nx), ca.SX.sym("lam", o.ng)
    f_, g_ = fg(x, ca.DM.zeros(o.np))
    return o, ca.jacobian(g_, x).sparsity(), ca.hessian(f_ + ca.dot(lam, g_), x)[0].sparsity()


print(f"{'poses':>6}{'form':>11}{'variables':>11}{'constraints':>13}{'nnz dg/dx':>11}{'nnz Hessian':>13}")
nnz = {}
for n in (11, 101, 201, 401):
    for lifted in (False, True):
        o, jac, hess = sizes(n, lifted)
        nnz[n, lifted] = (jac.nnz(), hess.nnz())
        print(f"{n:>6}{'lifted' if lifted else 'condensed':>11}{o.nx:>11}{o.ng:>13}{jac.nnz():>11}{hess.nnz():>13}")
for lifted in (False, True):   # everything grows in proportion to the number of poses
    assert all(3.9 < nnz[401, lifted][i] / nnz[101, lifted][i] < 4.1 for i in (0, 1))

fig, axs = plt.subplots(1, 3, figsize=(15, 5))
for a, lifted in zip(axs, (False, True)):
    o, jac, _ = sizes(11, lifted)
    r_, c_ = jac.get_triplet()
    a.plot(c_, r_, "s", ms=1.5)
    a.invert_yaxis()
    a.set(xlabel="variable", ylabel="constraint", title=f"{'lifted' if lifted else 'condensed'}, 11 poses:\n"
          f"{o.nx} variables, {o.ng} constraints")
# the lifted pattern again, variables and constraints reordered pose by pose: a band, and t's column
n_p = 11
var_pose = np.concatenate([np.repeat(np.arange(n_p), 3), [n_p], np.repeat(np.arange(n_p), 3)])  # X, t, tau2
r_, c_ = (np.asarray(v) for v in jac.get_triplet())
row_pose = np.full(o.ng, float(n_p))
np.minimum.at(row_pose, r_, np.where(var_pose[c_] < n_p, var_pose[c_], n_p).astype(float))
col_order, row_order = np.argsort(var_pose, kind="stable"), np.argsort(row_pose, kind="stable")
axs[2].plot(np.argsort(col_order)[c_], np.argsort(row_order)[r_], "s", ms=1.5)
axs[2].invert_yaxis()
axs[2].set(xlabel="variable (pose by pose)", ylabel="constraint (pose by pose)",
           title="lifted, 11 poses:\nreordered pose by pose")
plt.show()

# %% [markdown]
# (Opti passes the bounds on variables to IPOPT as constraint rows; the package's `nlpsol` passes them as
# bounds, so it counts 2,820 constraints for these 3,122 at 101 poses.) Read the pattern row by row. A statics
# row, a stroke, the epigraph or the sign of `det(J2)` touches one pose's
# variables (and `t`, the single dense column of the epigraph rows); a velocity or leg-swing row touches two
# neighbouring poses. Nothing couples distant poses except `t` and the held lengths. Ordered pose by pose, the
# Jacobian and the Hessian of the Lagrangian are therefore banded with a few dense border columns, and the
# sparse factorisation IPOPT does at every iteration (MUMPS) costs time and memory in proportion to N: the cost
# per iteration grows linearly with the number of poses (measured in `benchmarks/results/reference.md`: N^0.95
# per iteration from 101 to 3,201 poses), and only the number of iterations can make the total grow faster.
# The lifted form has 3N more variables and 3N more equations, and (a coincidence of counting) the same 57
# Jacobian nonzeros per pose as the condensed one: its statics are bilinear in `tau2` and the unit vectors
# `n_i2`, which are still `d_i / sqrt(d_i . d_i)`, so no form is polynomial. The condensed form is smaller, but
# its forces are rational functions of the lengths (`adj(J2^T) F / det(J2)`): larger expressions to
# differentiate, and steep near `det(J2) = 0`.

# %% [markdown]
# ## 7. Exercises
#
# Each exercise changes one line above; rerun from the cell it names.
#
# 1. **Turn the swing limit off.** Build the NLP of section 3 with `trajectory_nlp(tr, F, sign=dp_sign,
#    swing=False)` and solve from the DP path. *Observe:* the optimum at the poses may be a little lower, but look
#    at `summary(...)["between_N"]` and at `det` on the segments (`M.segment_forces`): without the rule a short leg
#    may swing through its base point within one step, and `det(J2)` dips through zero between two poses although
#    it has one sign at all of them (on the 801-pose spiral this was seen at 151,000 N between poses).
# 2. **Change the number of poses.** Load the scenario with `scenario(51)` or `scenario(201)` and rerun
#    sections 3 to 5. *Observe:* the optimum at the poses barely moves (237.9 N at 101 and at 201 poses); the
#    force between poses does not shrink reliably (427 N at 101 poses, 774 N at 201: nothing bounds it); the
#    problem size grows linearly, the solve time a little faster (the number of iterations grows too).
# 3. **Switch to the condensed form.** `trajectory_nlp(tr, F, sign=dp_sign, lifted=False)`. *Observe:* the same
#    optimum from the DP start (within 0.1 N), fewer variables, and iterations that cost more;
#    from the constant start compare both forms with the *same* options and budget before concluding anything.
# 4. **Hold one actuator.** `trajectory_nlp(tr, F, fixed=("11",), sign=...)`, with a DP path for the same
#    combination: `dp_paths(model, tr, F, ["11"], ...)`. *Observe:* `h` is one variable for the whole trajectory;
#    the optimum rises (fewer degrees of redundancy); compare with `prpr_nlp.solve(sc_g, method="global",
#    fixed=["11"])`.
# 5. **Change the wrench.** `sc_rev = scenario(101, wrench={"force_sign": -1})` reverses the
#    force and keeps the moment (Section 5.2). Rebuild `tr`, `F` and the DP path. *Observe:* a different optimum
#    and worst pose; then multiply the whole wrench by -1 instead and check that nothing changes (the statics
#    are linear in `F`, so every `|tau|` is the same).
# 6. **Tighten the guard.** Set `margin = 0.02` and rebuild. *Observe:* with `det(J2)` in metres, 0.02 m is a large
#    fraction of the values in section 1's landscape; the feasible set shrinks and the optimum rises, or the
#    problem becomes infeasible for one sign.
# 7. **Make stage 2 exact.** Replace the smoothed energy of section 4 by slack variables:
#    `E = opti.variable(6, N - 1)`, `opti.subject_to(ca.vec(E - work) >= 0)`, `opti.subject_to(ca.vec(E + work)
#    >= 0)`, `opti.minimize(ca.sum1(ca.sum2(E)))` (on a fresh NLP, solved to its stage-1 optimum first).
#    *Observe:* 6(N-1) more variables and 12(N-1) more constraints; the exact energy a little lower than the
#    smoothed stage 2's (measured once at 101 poses: 160.2 J against 160.8 J), and a slower solve (457
#    iterations in 18 s against 572 in 8 s, same start and options).

# %%
print(f"notebook run time so far: {time.perf_counter() - T_START:.0f} s")
