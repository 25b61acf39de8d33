"""The whole-trajectory NLP (method ``global``): every pose in one IPOPT problem.

Built as a raw CasADi ``nlpsol`` problem (decision vector ``w``, constraints ``g`` with
bounds ``lbg <= g <= ubg``, parameters ``p``), not with ``Opti``; ``docs/formulation.md``
writes it out line by line and ``docs/tutorial.ipynb`` builds the same problem in ``Opti``.
Here ``k`` is the pose index, ``k = 0 .. N-1``; the unit vector along z of the paper's
Eq. (1) is written ``e_z``.

Decision vector ``w = [vec(X); h; t; vec(T2); vec(T2s)]``, for a combination with free base
joints ``Fr`` and held ``H``:

* ``X``  (|Fr| x N): the free base lengths ``rho_i1(k)`` at every pose;
* ``h``  (|H|):      the held base lengths, one per held actuator, shared by every pose;
* ``t``:             the epigraph variable of the max-force objective;
* ``T2`` (3 x N):    the distal forces ``tau_i2(k)``, lifted formulation only;
* ``T2s`` (3 x M):   the distal forces at the ``M`` segment points, lifted only.

Parameters ``p = [s, stage, t_cap]``.

Stage 1 minimises ``t`` subject to ``-t <= tau_i2(k) <= t`` (the three distal actuators, every
pose: ``|tau_i1| <= |tau_i2|``, Eq. 4, so the largest of the six forces is a distal one; with
``segment_points``, also at interior points of the straight segments between poses, whose
``tau2`` are variables ``T2s`` too when lifted), the strokes, the velocity limits as finite
differences between consecutive poses, ``s det(J2(k)) >= margin`` at every pose, the
leg-swing limit ``d_i(k).d_i(k+1) >= cos(max swing) rho_i2(k) rho_i2(k+1)`` and, when lifted,
``J2^T(k) tau2(k) = F(k)`` (and at the segment points). The sign ``s`` is a parameter, fixed
for a solve: the caller (:mod:`prpr_nlp.methods.global_method`) passes the sign of each
start; only the dynamic programme tries both. Stage 2 keeps ``t <= t_cap`` and minimises a
smoothed surrogate of the energy, ``sum sqrt(w^2 + eps^2) - eps`` with ``w`` the work of
each actuator over each step and ``eps = ENERGY_EPS_J`` (0.01 J per term; below the exact
energy by at most ``6 (N-1) eps``), or ``sum tau^T tau / N``.

The per-pose kinematics and statics come from :meth:`Model.expressions`, wrapped
in a CasADi function and ``map``-ped over the poses: one symbolic pose, N calls.
"""

from __future__ import annotations

import time

import casadi as ca
import numpy as np

from .. import interrupt
from ..model import Model
from ..model.combinations import free_indices, held_indices
from ..model.trajectory import along_segments
from .ipopt_monitor import DivergenceMonitor
from .threads import prepare_ipopt


def pose_function(model: Model, lifted: bool) -> ca.Function:
    """One pose: ``(rho1, P, phi, F[, tau2]) -> (rho2, tau, det, d[, residual])``, with
    ``d`` the leg vectors ``B_i - A_i`` (``rho_i2 n_i2``) stacked.

    ``tau`` stacks ``tau1`` (Eq. 4) and ``tau2``: from Eq. (5) when condensed, the
    variable itself when lifted, with the residual ``J2^T tau2 - F`` of Eq. (2).
    """
    rho1, P, phi, F = ca.SX.sym("rho1", 3), ca.SX.sym("P", 2), ca.SX.sym("phi"), ca.SX.sym("F", 3)
    ex = model.expressions(P, phi, rho1, F)
    if not lifted:
        return ca.Function("pose_condensed", [rho1, P, phi, F],
                           [ex["rho2"], ca.vertcat(ex["tau1"], ex["tau2"]), ex["det_J2"], ca.vec(ex["B"] - ex["A"])])
    tau2 = ca.SX.sym("tau2", 3)
    return ca.Function("pose_lifted", [rho1, P, phi, F, tau2],
                       [ex["rho2"], ca.vertcat(ex["a_diag"] * tau2, tau2), ex["det_J2"], ca.vec(ex["B"] - ex["A"]),
                        ca.mtimes(ex["J2T"], tau2) - F])


#: Smoothing of |work| in the energy objective (J per actuator and step).
ENERGY_EPS_J = 1e-2

#: Successive iterations IPOPT may spend in its restoration phase before it gives up (IPOPT:
#: 3,000,000). The one solve seen to take 15 times the median (sweep_platform, 0.06 m platform,
#: 21 held, from the DP path) entered the restoration phase at iteration 46 and stayed there,
#: 500 iterations in 87 s at three times the usual cost each; no solve on the seed enters it.
#: Capped at 150, that solve ended at iteration 207. Not lower: IPOPT proves an infeasible
#: problem in its restoration phase (tests/scenarios/speed_too_low.yaml: 108 successive
#: iterations, then Infeasible_Problem_Detected; at 50 it said Restoration_Stalled instead).
#: 200 since the epigraph bounds the distal forces only: that proof then took between 161 and
#: 175 successive iterations (Restoration_Stalled at 160, Infeasible_Problem_Detected at 175).
RESTORATION_ITER_CAP = 200

#: MUMPS's workspace, in percent above its own estimate (ICNTL(14); IPOPT's default, 1000).
#: 5000 was set first, to spare reallocations that were never measured. At 1,601 poses that
#: workspace passes the 1 GiB up to which glibc keeps memory for reuse
#: (:func:`~prpr_nlp.methods.threads.keep_factor_memory`), so every factorisation mapped it
#: anew and the kernel zeroed its pages: stage 2 with nothing held, 5.5 million page faults,
#: 8.5 s of system time, 58.0 s; with 1000, 0.03 s and 48.6 s, the same 451 iterations.
MUMPS_MEM_PERCENT = 1000

#: MUMPS's scaling of the KKT matrix (ICNTL(8); IPOPT's default, 77, lets MUMPS choose): none.
#: The seed's first refinement pass with nothing held ran 77 iterations in 20 to 26 s: its first
#: 39 in 2.7 s, then, once MUMPS asked for more memory (more delayed pivots), about 600 ms a
#: factorisation. The same pass, the same iterates and optimum, in 3.6 s unscaled, 3.8 s without
#: the permuting scaling (ICNTL(6) 0), 4.3 s with ICNTL(8) 8, 6.3 s at a pivot tolerance of 1e-8
#: (and 464 s with the AMF ordering). The other solves of the seed's eight and of the figure-eight
#: are as fast either way (docs/whole_trajectory_evidence.md, section 19).
MUMPS_SCALING = 0

#: No ``nlp_grad``: CasADi builds, at every ``nlpsol`` it creates, the gradient of the Lagrangian in ``x``
#: and ``p``, for the multipliers of the parameters (``lam_p``), which nothing here reads. Seed, 801
#: poses, nothing held: an ``nlpsol`` that shares another's derivatives took 1.0 s, now 0.26 s; the first
#: 2.3 s, now 1.9 s. IPOPT's iterates do not depend on it.
NO_NLP_GRAD = {"no_nlp_grad": True, "calc_lam_p": False}

IPOPT_DEFAULTS = {"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes", "ipopt.tol": 1e-8,
                  "ipopt.mu_strategy": "adaptive", "expand": True, "ipopt.max_resto_iter": RESTORATION_ITER_CAP,
                  "ipopt.mumps_mem_percent": MUMPS_MEM_PERCENT, "ipopt.mumps_scaling": MUMPS_SCALING,
                  **NO_NLP_GRAD}
#: Warm start: a small barrier parameter and bound push, so that IPOPT stays near the
#: given point instead of first walking to the analytic centre and losing the basin.
IPOPT_WARM = {"ipopt.warm_start_init_point": "yes", "ipopt.mu_init": 1e-5, "ipopt.warm_start_bound_push": 1e-6,
              "ipopt.warm_start_slack_bound_push": 1e-6, "ipopt.warm_start_mult_bound_push": 1e-6,
              "ipopt.bound_push": 1e-6, "ipopt.bound_frac": 1e-6, "ipopt.slack_bound_push": 1e-6,
              "ipopt.slack_bound_frac": 1e-6}

#: Stage 2 starts at a stage-1 optimum with many limits active; IPOPT's adaptive barrier
#: update then crawls (seen: no convergence in 1,000 iterations, 214 J), the monotone
#: (Fiacco-McCormick) one converges (242 iterations, 137 J; none fixed, seed spiral).
#: The segments' stage 1 uses it too: from the segment-aware DP path, the adaptive update
#: raised the barrier to 1e-2 and walked off the path's basin (311 N after 29 iterations
#: from 249 N), the monotone one converged in 47 (246 N; seed, none fixed, one point a segment).
#: Stage 1 on the poses uses it too: from the same DP paths it reaches 253.4 N with 21 held and
#: 282.6 N with 21 and 31 held, where the adaptive update stopped at 257.8 N and 291.0 N (a
#: local optimum next to the start); the other six combinations end where they did.
IPOPT_MONOTONE = {"ipopt.mu_strategy": "monotone"}

#: Stage 2's own options: no second-order corrections in the filter line search. Its walk from a
#: stage-1 optimum is hundreds of short steps, and the corrections lengthened it: over rounding-level
#: draws of the wrench, the quickstart's stage 2 (nothing held) took 405 to 521 iterations without
#: them and 673 to 943 with them (six draws each), the seed's with 11 and 21 held 76 to 130 against
#: 150 to 614 (three), at the same energies; nothing held and 31 held were a wash (240 to 367
#: against 280 to 333; 361 to 465 against 363 to 509). docs/whole_trajectory_evidence.md, section 13.
#: And MUMPS's approximate minimum degree ordering (ICNTL(7) 0; IPOPT's default 7 lets MUMPS choose):
#: stage 2 factorises its KKT matrix two or three times an iteration (its Hessian is indefinite), and
#: on the seed's eight an iteration cost 31 to 43 ms instead of 40 to 50 (section 20); stage 1 keeps
#: the default, as with AMD nothing held's refinement walked to a path 1.3 % above its poses.
STAGE2_IPOPT = (("ipopt.max_soc", 0), ("ipopt.mumps_pivot_order", 0))


def verdict(stats: dict) -> str:
    """IPOPT's return status of a :meth:`WholeTrajectoryNLP.solve`, or ``Restoration_Stalled``
    when it hit :data:`RESTORATION_ITER_CAP` (IPOPT reports that as
    ``Maximum_Iterations_Exceeded``): a budget of this package's, as the iteration budget is;
    an infeasible problem that IPOPT proves within the cap still says so. ``Multipliers_Diverging``
    when :class:`~prpr_nlp.methods.ipopt_monitor.DivergenceMonitor` stopped the solve."""
    if stats.get("multipliers_diverging"):  # stopped by the DivergenceMonitor (IPOPT: User_Requested_Stop)
        return "Multipliers_Diverging"
    return "Restoration_Stalled" if stats.get("restoration_stalled") else stats["return_status"]


def segment_grid(n_poses: int, points: int, extra=None):
    """Interior points of the segments between poses: ``(k, u)``, segment ``k`` (pose k to
    k+1) at fraction ``u``: ``points`` evenly spaced on every segment, ``u = j/(points+1)``,
    then the ``extra`` ``(k, u)`` pairs of a mesh refinement that are not there already
    (``u`` compared to 1e-9)."""
    u = np.arange(1, points + 1) / (points + 1)
    k = np.repeat(np.arange(n_poses - 1), u.size)
    u = np.tile(u, n_poses - 1)
    if extra is not None and len(extra[0]):
        k = np.concatenate([k, np.asarray(extra[0], int)])
        u = np.concatenate([u, np.asarray(extra[1], float)])
        # a point given twice (a refinement's even points on an even point, a segment refined
        # again) would add the same rows twice: degenerate constraints where they are active.
        # The first of each is kept, in order
        _, first = np.unique(np.column_stack([k, np.round(u * 1e9)]), axis=0, return_index=True)
        keep = np.sort(first)
        k, u = k[keep], u[keep]
    return k.astype(int), u.astype(float)


class _Constraints:
    """Named groups of constraints ``lb <= g <= ub``, stacked into the NLP's ``g``."""

    def __init__(self):
        self.groups = []

    def add(self, name, g, lb, ub):
        g = ca.vec(g)
        n = g.shape[0]
        self.groups.append((name, g, np.broadcast_to(np.asarray(lb, float).ravel(order="F"), (n,)) if np.size(lb) > 1
                            else np.full(n, float(lb)),
                            np.broadcast_to(np.asarray(ub, float).ravel(order="F"), (n,)) if np.size(ub) > 1
                            else np.full(n, float(ub))))

    def stacked(self):
        return (ca.vertcat(*[g for _, g, _, _ in self.groups]), np.concatenate([lb for *_, lb, _ in self.groups]),
                np.concatenate([ub for *_, ub in self.groups]))


class WholeTrajectoryNLP:
    """The NLP of one DOKR combination over one trajectory, built once, solved from many starts.

    The decision vector is ``w = [vec(X); h; t; vec(T2); vec(T2s)]`` (``T2`` and ``T2s`` when lifted); the
    parameters are ``[s, stage, t_cap]``.
    """

    def __init__(self, model: Model, fixed, tr, F, stroke, max_speed: float, margin: float,
                 formulation: str, second_stage: str, ipopt_options: dict | None = None,
                 max_leg_swing_deg: float = 90.0, segment_points: int = 0, extra_points=None,
                 coupled: bool = True):
        t0 = time.perf_counter()
        self.model, self.fixed, self.tr, self.F = model, tuple(fixed), tr, np.asarray(F)
        self.free, self.held = free_indices(fixed), held_indices(fixed)
        self.lifted = formulation == "lifted"
        self.second_stage = second_stage
        self.ipopt_options = dict(ipopt_options or {})
        N, nf, nh = tr.n_poses, len(self.free), len(self.held)
        lo, hi = self.stroke = stroke
        X, h, t = ca.MX.sym("X", nf, N), ca.MX.sym("h", nh), ca.MX.sym("t")
        sign, stage, t_cap = ca.MX.sym("s"), ca.MX.sym("stage"), ca.MX.sym("t_cap")
        rows = [X[self.free.index(i), :] if i in self.free else ca.repmat(h[self.held.index(i)], 1, N)
                for i in range(3)]
        rho1 = ca.vertcat(*rows)  # 3 x N: the held rows repeat the shared variables
        c = _Constraints()
        blocks = [ca.vec(X), h, t]
        lbw = [np.full(nf * N, lo), np.full(nh, lo), [0.0]]  # strokes of the base joints (Eq. 8) as bounds
        ubw = [np.full(nf * N, hi), np.full(nh, hi), [np.inf]]

        def statics(rho1_, P, phi, F_, name, where):
            """(rho2, tau, det, d) at the configurations given column by column; lifted, the
            distal forces are new variables (``name``) with ``J2^T tau2 = F`` there (Eq. 2)."""
            fn = pose_function(model, self.lifted).map(P.shape[1])
            if not self.lifted:
                return fn(rho1_, P, phi, F_)
            T = ca.MX.sym(name, 3, P.shape[1])
            *out, residual = fn(rho1_, P, phi, F_, T)
            c.add(f"{where}J2^T tau2 = F (Eq. 2)", residual, 0, 0)
            blocks.append(ca.vec(T))
            lbw.append(np.full(T.numel(), -np.inf))
            ubw.append(np.full(T.numel(), np.inf))
            return out

        rho2, tau, det, d = statics(rho1, ca.DM(tr.P.T), ca.DM(tr.phi[None, :]), ca.DM(self.F.T), "T2", "statics ")
        c.add("epigraph tau2 <= t", ca.vec(tau[3:, :]) - t, -np.inf, 0)
        c.add("epigraph -tau2 <= t", ca.vec(-tau[3:, :]) - t, -np.inf, 0)
        c.add("distal strokes (Eq. 8)", rho2, lo, hi)
        reach = max_speed * tr.dt
        if coupled and nf:
            c.add("base velocities (Eq. 9)", X[:, 1:] - X[:, :-1], -np.tile(reach, (nf, 1)), np.tile(reach, (nf, 1)))
        if coupled:  # uncoupled (each pose on its own, held lengths shared): the relaxation of the lower bound
            c.add("distal velocities (Eq. 9)", rho2[:, 1:] - rho2[:, :-1], -np.tile(reach, (3, 1)),
                  np.tile(reach, (3, 1)))
        c.add("singularity s det(J2) >= margin", sign * det - margin, 0, np.inf)
        # Between poses: the statics at interior points of the straight segments (pose,
        # wrench and base lengths interpolated, as results.max_force_between_steps does),
        # through the same pose function, lifted or condensed as at the poses.
        self.segment_k, self.segment_u = segment_grid(N, segment_points, extra_points)
        self.n_segment_points = int(self.segment_k.size)
        if self.n_segment_points:
            k, u = self.segment_k, self.segment_u
            M = k.size
            # rho1 (3 x N) @ Wt: the interpolated base lengths, 3 x M. DM.triplet puts each value
            # at its own (row, column); DM(Sparsity.triplet(...), values) takes the values in the
            # sparsity's column-major order instead, and put 1 - u and u at other points' entries
            # (right only where every u is 1/2: one point a segment, no refinement)
            Wt = ca.DM.triplet(np.concatenate([k, k + 1]).tolist(), np.tile(np.arange(M), 2).tolist(),
                               ca.DM(np.concatenate([1 - u, u])), N, M)
            lerp = lambda A: along_segments(A, k, u)
            # lifted, the points' distal forces are variables too, as at the poses: the condensed
            # adj(J2^T) F / det made IPOPT's steps huge next to a small det (seen: seed, 21 held,
            # from the segment-aware DP path, steps of 1e5, 114 iterations in 91 s)
            _, tau_s, _, _ = statics(ca.mtimes(rho1, Wt), ca.DM(lerp(tr.P).T), ca.DM(lerp(tr.phi[:, None]).T),
                                     ca.DM(lerp(self.F).T), "T2s", "segments ")
            c.add("segments tau2 <= t", ca.vec(tau_s[3:, :]) - t, -np.inf, 0)
            c.add("segments -tau2 <= t", ca.vec(-tau_s[3:, :]) - t, -np.inf, 0)
            # no s det(J2) >= margin here: the DP's paths keep the margin at the poses only, and a
            # start that broke it at an interior point was infeasible (seen, 21 held: stage 1 ended
            # above its start, stage 2 Infeasible_Problem_Detected). |tau| <= t keeps det(J2) off zero.
        # A leg may turn by less than the swing limit between poses: d_i(k).d_i(k+1) >=
        # cos(swing) rho_i2(k) rho_i2(k+1), written without the unit vectors (at the default
        # 90 degrees it is bilinear, d.d' >= 0). At or below 90 degrees, and with both ends within
        # the stroke, |B_i - A_i| >= rho_min / sqrt(2) all along the straight segment between
        # the poses. Without it the optimum swings a short leg through A_i = B_i in one step
        # and det(J2) dips through zero between two poses (seen: 151,000 N between poses). It does
        # not keep det(J2) from vanishing between poses otherwise (concurrent or parallel distal
        # lines): the candidate check (candidate_check.check) samples that.
        dots = ca.vertcat(*[d[2 * i, 1:] * d[2 * i, :-1] + d[2 * i + 1, 1:] * d[2 * i + 1, :-1]
                            for i in range(3)])
        cos_swing = float(np.cos(np.radians(max_leg_swing_deg)))
        swing = dots - cos_swing * rho2[:, 1:] * rho2[:, :-1] if abs(cos_swing) > 1e-12 else dots
        if coupled:
            c.add("leg swing d_i(k).d_i(k+1) >= cos(max swing) rho_i2(k) rho_i2(k+1)", swing, 0, np.inf)
        c.add("stage 2: t <= t_cap", t - t_cap, -np.inf, 0)
        rho = ca.vertcat(rho1, rho2)
        if second_stage == "energy":
            # sum |tau_j(k) (rho_j(k+1) - rho_j(k))|, the absolute value smoothed as
            # sqrt(w^2 + eps^2) - eps: slack variables E >= +-w would be exact but add
            # 6(N-1) variables and 12(N-1) constraints, and made IPOPT 50 times slower here.
            work = tau[:, :-1] * (rho[:, 1:] - rho[:, :-1])
            stage2 = ca.sum1(ca.sum2(ca.sqrt(work ** 2 + ENERGY_EPS_J ** 2) - ENERGY_EPS_J))
        elif second_stage == "tau2":
            stage2 = ca.sumsqr(tau) / N
        else:
            stage2 = 0
        g, self.lbg, self.ubg = c.stacked()
        self._cap_row = int(g.shape[0]) - 1  # "stage 2: t <= t_cap", the last row
        w = ca.vertcat(*blocks)
        self.lbw, self.ubw = np.concatenate(lbw), np.concatenate(ubw)
        # One NLP, two objectives switched by a parameter, so that it is built once.
        f = (1 - stage) * t + stage * stage2
        self.nlp = {"x": w, "p": ca.vertcat(sign, stage, t_cap), "f": f, "g": g}
        self._solvers = {}
        self._monitor = None  # the DivergenceMonitor of every solver of this NLP (created with the first)
        self._n = (nf, nh, N)
        self.n_w, self.n_g = int(w.shape[0]), int(g.shape[0])
        #: (name, rows) of each constraint group, in the order of ``g``: what the problem holds, for a reader
        self.constraint_groups = [(name, int(gg.shape[0])) for name, gg, _, _ in c.groups]
        self.build_s = time.perf_counter() - t0

    def solver(self, warm: bool, max_iter: int | None = None, monotone: bool = True,
               options: tuple = ()) -> ca.Function:
        """The IPOPT ``nlpsol``, created once per option set and reused for every start. Its
        options are IPOPT's only (``ipopt.*``, ``options`` as ``(name, value)`` pairs): none
        changes how the derivatives are generated, so the first solver's are shared (those it
        has: no Hessian under a limited-memory one)."""
        key = (warm, max_iter, monotone, options)
        if key not in self._solvers:
            t0 = time.perf_counter()
            opts = {**IPOPT_DEFAULTS, **(IPOPT_WARM if warm else {}), **(IPOPT_MONOTONE if monotone else {}),
                    **dict(options), **self.ipopt_options}
            if max_iter is not None:
                opts["ipopt.max_iter"] = max_iter
            prepare_ipopt()
            if self._monitor is None:
                self._monitor = DivergenceMonitor(self.n_w, self.n_g, int(self.nlp["p"].numel()))
            opts["iteration_callback"] = self._monitor
            if self._solvers:
                # the derivatives depend on the problem, not on IPOPT's options: generating them
                # again took 1.0 to 1.4 s of the 1.6 to 2.0 s of an nlpsol (seed, 801 poses)
                first = next(iter(self._solvers.values()))
                opts.update({name: first.get_function(f"nlp_{f}") for name, f in
                             (("hess_lag", "hess_l"), ("jac_g", "jac_g"), ("grad_f", "grad_f"))
                             if first.has_function(f"nlp_{f}")})
            self._solvers[key] = ca.nlpsol("global_warm" if warm else "global", "ipopt", self.nlp, opts)
            self.build_s += time.perf_counter() - t0
        return self._solvers[key]

    def start_vector(self, rho1) -> np.ndarray:
        """The decision vector at base lengths ``rho1`` (N, 3): ``X`` and ``h`` from ``rho1``,
        ``t`` the largest ``|tau|`` and, when lifted, ``T2`` (and ``T2s`` at the segment points)
        from the model."""
        nf, nh, N = self._n
        rho1 = np.asarray(rho1, float)
        ev = self.model.evaluate(self.tr.P, self.tr.phi, rho1, self.F)
        tau = np.hstack([ev["tau1"], ev["tau2"]])
        t = np.abs(tau).max()
        es = None
        if self.n_segment_points:  # t covers the interior points too: the start meets the epigraph
            k, u = self.segment_k, self.segment_u
            lerp = lambda A: along_segments(A, k, u)
            es = self.model.evaluate(lerp(self.tr.P), lerp(self.tr.phi), lerp(rho1), lerp(self.F))
            t = max(t, float(np.abs(np.hstack([es["tau1"], es["tau2"]])).max()))
        parts = [rho1[:, self.free].T.ravel(order="F"), rho1[0, self.held], [t]]
        if self.lifted:
            parts.append(ev["tau2"].ravel())
            if es is not None:
                parts.append(es["tau2"].ravel())
        x0 = np.concatenate(parts)
        assert x0.size == self.n_w, "start_vector and the decision vector's blocks disagree"
        return x0

    def rho1_of(self, w) -> np.ndarray:
        nf, nh, N = self._n
        w = np.asarray(w).ravel()
        rho1 = np.zeros((N, 3))
        if nf:
            rho1[:, self.free] = w[: nf * N].reshape(N, nf)
        if nh:
            rho1[:, self.held] = w[nf * N: nf * N + nh][None, :]
        return rho1

    def solve(self, rho1_start, sign: float, stage: int = 0, t_cap: float | None = None, warm: bool = False,
              max_iter: int | None = None, monotone: bool = True, options: tuple = ()):
        """Solve from a start; returns ``(rho1 (N, 3), t, stats)``. ``stats['success']``
        is IPOPT's verdict; the last iterate is returned even when IPOPT failed, so that
        the caller can check it and keep the best feasible one. ``monotone`` selects IPOPT's
        monotone barrier update (:data:`IPOPT_MONOTONE`, the default), else its adaptive one;
        ``options``, more IPOPT options as ``(name, value)`` pairs (stage 2's :data:`STAGE2_IPOPT`);
        ``t_cap``, stage 2's cap on ``t`` (None, stage 1's problem: no cap)."""
        solver = self.solver(warm, max_iter, monotone, options)
        nf, nh, N = self._n
        if stage == 1 and t_cap is None:
            raise ValueError("stage 2 needs its cap t_cap")
        t0 = time.perf_counter()
        x0 = self.start_vector(rho1_start)
        if stage == 1 and t_cap > x0[nf * N + nh]:
            # t midway to the cap: the start is strictly inside t <= t_cap and inside
            # -t <= tau <= t at the poses where stage 1's maximum is attained
            x0[nf * N + nh] = 0.5 * (x0[nf * N + nh] + t_cap)
        self._monitor.reset(active=stage == 1)  # stage 2 only: see prpr_nlp.methods.ipopt_monitor
        ubg = self.ubg
        if t_cap is None:
            # no cap: its row unbounded, not t <= 1e9 as before. That bound's slack, 1e9, stayed in the
            # KKT system, and in a restoration phase MUMPS's factors then grew 25-fold (1.1 to 27.6 million
            # doubles, three reallocations a factorisation): configs/spiral_opposite.yaml, nothing held,
            # a refinement pass of 183 iterations in 411 s, four of them 20 to 157 s each; unbounded, the
            # same pass from the same start, 192 iterations in 18 s (docs/whole_trajectory_evidence.md, section 18)
            ubg = ubg.copy()
            ubg[self._cap_row] = np.inf
        sol = solver(x0=x0, p=[sign, stage, 0.0 if t_cap is None else t_cap], lbx=self.lbw, ubx=self.ubw,
                     lbg=self.lbg, ubg=ubg)
        wall = time.perf_counter() - t0
        interrupt.check()  # an interrupt inside IPOPT comes back as a verdict: see prpr_nlp.interrupt
        st = solver.stats()
        w = np.asarray(sol["x"]).ravel()
        stats = {"success": bool(st.get("success", False)), "return_status": st.get("return_status", ""),
                 "iterations": int(st.get("iter_count", 0)), "solve_s": wall,
                 "multipliers_diverging": self._monitor.fired,
                 "largest_multiplier": self._monitor.largest if stage == 1 else None}
        # IPOPT reports the restoration cap as Maximum_Iterations_Exceeded: tell it from the budget
        budget = max_iter if max_iter is not None else self.ipopt_options.get("ipopt.max_iter", 3000)
        stats["restoration_stalled"] = (stats["return_status"] == "Maximum_Iterations_Exceeded"
                                        and stats["iterations"] < budget)
        # IPOPT relaxes bounds by 1e-8 (bound_relax_factor): put the base lengths back on their stroke
        return np.clip(self.rho1_of(w), *self.stroke), float(w[nf * N + nh]), stats
