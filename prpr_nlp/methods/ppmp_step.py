"""Step 2 of the PPMP (Section 4): one pose's problem, and the whole pass as one CasADi function.

At pose ``k`` the free base lengths minimise ``tau^T tau`` (Eq. 6, all six actuators)
subject to the strokes (Eq. 8) and the velocity limits relative to pose ``k-1``
(Eq. 9, finite differences). Two facts of the model make this cheap:

* ``rho_i2`` depends on ``rho_i1`` alone, and ``rho_i2^2`` is a quadratic in it
  (``A_i`` moves on a line). So the distal stroke and speed limits of leg ``i``
  are an interval condition on ``rho_i1``: its allowed set is a box with possibly
  a hole. The feasible set of the pose problem is therefore a product of
  intervals, and we keep the component nearest the previous pose's solution,
  where a warm-started local solver would stay.
* A box-constrained problem in at most three variables is solved to high accuracy
  by a few projected-Newton iterations (Bertsekas 1982) with a backtracking line
  search. The iterations are unrolled into a CasADi function and the pass over
  all poses is that function's ``mapaccum``: one call, no Python loop, no
  symbolic rebuild per pose.

The quadratic's coefficients come from the model by automatic differentiation,
not from a second copy of the geometry. :mod:`prpr_nlp.ppmp_ipopt` solves the
same pose problem with IPOPT as a reference.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from ..model import Model
from ..model.combinations import free_indices
from ..model.native import compiled
from .settings import StepSettings

#: Backtracking steps of the line search: alpha = 1, 1/2, ..., 2**-(LINE_SEARCH-1).
LINE_SEARCH = 20
#: A pose has converged when the Newton-scaled projected gradient is below this (m).
CONVERGED_M = 1e-8
#: ... or when the relative Newton decrement |g.d| / (1 + f) is below this.
DECREMENT_TOL = 1e-13


def pose_objective(model: Model, fixed, settings: StepSettings):
    """SX function ``(x_free, rho1_all, P, phi, F, sgn) -> (f, g, H, det)``.

    ``f = tau^T tau`` plus, when ``sgn != 0``, the singularity guard's penalty
    ``w max(0, margin - sgn det(J2))^2``; ``g`` and ``H`` are its gradient and
    Hessian in the free base lengths.
    """
    free = free_indices(fixed)
    x = ca.SX.sym("x", len(free))
    rho1_in, P, phi, F, sgn = ca.SX.sym("rho1", 3), ca.SX.sym("P", 2), ca.SX.sym("phi"), ca.SX.sym("F", 3), \
        ca.SX.sym("sgn")
    rho1 = ca.vertcat(*[x[free.index(i)] if i in free else rho1_in[i] for i in range(3)])
    ex = model.expressions(P, phi, rho1, F)
    f = ca.sumsqr(ex["tau1"]) + ca.sumsqr(ex["tau2"])
    viol = ca.fmax(0, settings.guard_margin - sgn * ex["det_J2"])
    f = f + ca.if_else(sgn != 0, settings.guard_weight * viol ** 2, 0)
    H, g = ca.hessian(f, x)
    return ca.Function("pose_objective", [x, rho1_in, P, phi, F, sgn], [f, g, H, ex["det_J2"]])


def distal_quadratic(model: Model):
    """SX function ``(P, phi) -> (a, p, c)`` with ``rho_i2^2 = a_i r^2 - 2 p_i r + c_i`` in ``r = rho_i1``,
    obtained from the model by differentiation at ``rho1 = 0``."""
    P, phi, rho1 = ca.SX.sym("P", 2), ca.SX.sym("phi"), ca.SX.sym("rho1", 3)
    q = model.expressions(P, phi, rho1, ca.DM.zeros(3))["rho2"] ** 2
    dq = ca.diag(ca.jacobian(q, rho1))
    d2q = ca.vertcat(*[ca.jacobian(dq[i], rho1[i]) for i in range(3)])
    subs = lambda e: ca.substitute(e, rho1, ca.DM.zeros(3))
    return ca.Function("distal_quadratic", [P, phi], [0.5 * subs(d2q), -0.5 * subs(dq), subs(q)])


def _allowed_component(a, p, c, box_lo, box_hi, lo2, hi2, x0):
    """Interval of ``r`` in ``[box_lo, box_hi]`` with ``lo2 <= sqrt(a r^2 - 2 p r + c) <= hi2``,
    the component nearest ``x0``. Returns ``(lo, hi, nonempty)``."""
    dU = p ** 2 - a * (c - hi2 ** 2)
    sU = ca.sqrt(ca.fmax(dU, 0))
    uL, uH = (p - sU) / a, (p + sU) / a
    dL = p ** 2 - a * (c - lo2 ** 2)
    sL = ca.sqrt(ca.fmax(dL, 0))
    hole = dL > 0
    hL, hH = ca.if_else(hole, (p - sL) / a, -ca.inf), ca.if_else(hole, (p + sL) / a, -ca.inf)
    left_lo, left_hi = ca.fmax(box_lo, uL), ca.fmin(ca.fmin(box_hi, uH), ca.if_else(hole, hL, ca.inf))
    right_lo, right_hi = ca.fmax(ca.fmax(box_lo, uL), ca.if_else(hole, hH, -ca.inf)), ca.fmin(box_hi, uH)
    left_ok = ca.logic_and(left_lo <= left_hi, dU >= 0)
    right_ok = ca.logic_and(ca.logic_and(right_lo <= right_hi, dU >= 0), hole)
    dist = lambda lo, hi: ca.fmax(ca.fmax(lo - x0, x0 - hi), 0)
    take_left = ca.logic_and(left_ok, ca.logic_or(ca.logic_not(right_ok), dist(left_lo, left_hi) <= dist(
        right_lo, right_hi)))
    lo = ca.if_else(take_left, left_lo, right_lo)
    hi = ca.if_else(take_left, left_hi, right_hi)
    return lo, hi, ca.logic_or(left_ok, right_ok)


def _min_eigenvalue(A, n: int):
    """Smallest eigenvalue of a symmetric n x n SX matrix, n <= 3, in closed form."""
    if n == 1:
        return A[0, 0]
    if n == 2:
        return 0.5 * (A[0, 0] + A[1, 1]) - ca.sqrt(0.25 * (A[0, 0] - A[1, 1]) ** 2 + A[0, 1] ** 2)
    # Smith (1961): trigonometric solution of the characteristic cubic.
    p1 = A[0, 1] ** 2 + A[0, 2] ** 2 + A[1, 2] ** 2
    q = ca.trace(A) / 3
    p2 = (A[0, 0] - q) ** 2 + (A[1, 1] - q) ** 2 + (A[2, 2] - q) ** 2 + 2 * p1
    p = ca.sqrt(p2 / 6)
    B = (A - q * ca.DM.eye(3)) / ca.fmax(p, 1e-300)
    r = ca.fmin(ca.fmax(ca.det(B) / 2, -1), 1)
    return ca.if_else(p > 0, q + 2 * p * ca.cos(ca.acos(r) / 3 + 2 * ca.pi / 3), q)


def _newton_iteration(obj: ca.Function, n: int):
    """Function of one projected-Newton iteration on the box ``[l, u]``.

    The line search tries the full (capped) step first and evaluates the 19 shorter ones
    only when it fails: a CasADi conditional between two SX functions, because an SX
    function evaluates every branch. Nearly every iteration takes the full step, and the
    eager search was 45 % of a pass (seed spiral, 801 poses). The step chosen is the same:
    the longest of ``alpha = 1, 1/2, ...`` that meets Armijo's condition.
    """
    x, l, u, radius = ca.SX.sym("x", n), ca.SX.sym("l", n), ca.SX.sym("u", n), ca.SX.sym("radius")
    rho1, P, phi, F, sgn = ca.SX.sym("rho1", 3), ca.SX.sym("P", 2), ca.SX.sym("phi"), ca.SX.sym("F", 3), \
        ca.SX.sym("sgn")
    args = (rho1, P, phi, F, sgn)
    f0, g, H, _ = obj(x, *args)
    # Newton-scaled projected gradient at the start of the iteration, in metres
    hs = ca.fmax(ca.fabs(ca.diag(H)), 1.0)
    pg = ca.mmax(ca.fabs(x - ca.fmin(ca.fmax(x - g / hs, l), u)))
    # Bertsekas' epsilon-active set: a coordinate within eps of a bound, pushed toward
    # it, is held there; eps shrinks with the projected gradient near a solution.
    eps = ca.fmin(1e-3, pg)
    active = ca.logic_or(ca.logic_and(x <= l + eps, g > 0), ca.logic_and(x >= u - eps, g < 0))
    m = 1 - active
    # Newton on the free coordinates, a diagonally scaled gradient step on the held ones
    # (the projection then stops them at their bound).
    Hr = ca.diag(m) @ H @ ca.diag(m) + ca.diag(active * hs)
    # If the reduced Hessian is not positive definite, shift it by just more than its
    # most negative eigenvalue (closed form for n <= 3), so that the direction is one
    # of descent that still follows the curvature.
    lam = _min_eigenvalue(Hr, n)
    scale = ca.fmax(ca.mmax(ca.fabs(ca.diag(Hr))), 1.0)
    shift = ca.if_else(lam > 1e-10 * scale, 0, 1e-6 * scale - lam)
    d = -ca.solve(Hr + shift * ca.DM.eye(n), g)
    # Trust radius (infinity norm): the step is capped at `radius`, then halved along the
    # projected arc x(a) = clip(x + a d) until Armijo's condition holds. The cap keeps
    # the search local: when the previous pose's minimum vanishes (near a singularity)
    # a full Newton step can leap to a distant basin that a cautious local solver such
    # as IPOPT would not reach. Full capped steps double the radius.
    dn = ca.fmax(ca.mmax(ca.fabs(d)), 1e-300)
    d_cap = d * ca.fmin(1, radius / dn)

    def trial(j):
        xj = ca.fmin(ca.fmax(x + 2.0 ** -j * d_cap, l), u)
        ok = obj(xj, *args)[0] <= f0 + 1e-4 * ca.dot(g, xj - x)
        grown = ca.if_else(dn > radius, 2 * radius, radius) if j == 0 else 2.0 ** -j * ca.fmin(radius, dn)
        return xj, ok, ca.fmax(grown, 1e-12)

    x_full, ok_full, r_full = trial(0)
    # Converged: the projected gradient is tiny, or the Newton decrement is below what
    # round-off in f can resolve (a narrow valley near a singularity stalls the line
    # search there although the scaled gradient is not yet tiny).
    decrement = ca.fabs(ca.dot(g, d)) / (1 + ca.fabs(f0))
    converged = ca.logic_or(pg <= CONVERGED_M, decrement <= DECREMENT_TOL)
    ins = [x, radius, l, u, *args]
    head = ca.Function("newton_head", ins, [x_full, ok_full, r_full, d_cap, dn, f0, g, converged])
    # The shorter steps, alpha = 1/2 ... : the longest that passes wins (it is assigned
    # last); none passing leaves x and the radius. Both branches take the same inputs.
    d_cap, dn, f0, g = ca.SX.sym("d_cap", n), ca.SX.sym("dn"), ca.SX.sym("f0"), ca.SX.sym("g", n)
    xf, rf = ca.SX.sym("x_full", n), ca.SX.sym("r_full")
    x_new, r_new = x, radius
    for j in reversed(range(1, LINE_SEARCH)):
        xj, ok, rj = trial(j)
        x_new, r_new = ca.if_else(ok, xj, x_new), ca.if_else(ok, rj, r_new)
    branch_ins = [*ins, d_cap, dn, f0, g, xf, rf]
    back = ca.Function("backtrack", branch_ins, [x_new, r_new])
    accept = ca.Function("full_step", branch_ins, [xf, rf])
    line_search = ca.Function.conditional("line_search", [back, accept], back)
    ins = [ca.MX.sym("x", n), ca.MX.sym("radius"), ca.MX.sym("l", n), ca.MX.sym("u", n), ca.MX.sym("rho1", 3),
           ca.MX.sym("P", 2), ca.MX.sym("phi"), ca.MX.sym("F", 3), ca.MX.sym("sgn")]
    x_full, ok_full, r_full, d_cap, dn, f0, g, converged = head(*ins)
    x_new, r_new = line_search(ok_full, *ins, d_cap, dn, f0, g, x_full, r_full)
    moved = ca.mmax(ca.fabs(x_new - ins[0])) > 1e-14
    return ca.Function("newton_iteration", ins, [x_new, r_new, moved, converged])


def _skip_when_done(it: ca.Function, n: int) -> ca.Function:
    """Switch on ``done``: 0 runs one Newton iteration, 1 passes the state through."""
    x, done, conv, iters = ca.MX.sym("x", n), ca.MX.sym("done"), ca.MX.sym("conv"), ca.MX.sym("iters")
    radius = ca.MX.sym("radius")
    l, u = ca.MX.sym("l", n), ca.MX.sym("u", n)
    args = [ca.MX.sym("rho1", 3), ca.MX.sym("P", 2), ca.MX.sym("phi"), ca.MX.sym("F", 3), ca.MX.sym("sgn")]
    ins = [x, radius, done, conv, iters, l, u, *args]
    x_new, r_new, moved, converged = it(x, radius, l, u, *args)
    stop = ca.logic_or(converged, ca.logic_not(moved))
    run = ca.Function("iterate", ins, [x_new, r_new, stop, converged, iters + moved])
    skip = ca.Function("skip", ins, [x, radius, done, conv, iters])
    return ca.Function.conditional("newton_or_skip", [run, skip], run)


#: Unrolled iterations grouped in blocks of this many, a block skipped whole once the pose is done:
#: a pose converges in about 6 of its 40, and 34 skips a pose each cost a call.
ITERATION_BLOCK = 8


def _iterations(guarded: ca.Function, n: int, count: int) -> ca.Function:
    """``count`` guarded iterations, in blocks of :data:`ITERATION_BLOCK` that are skipped
    whole when ``done`` is set at their start. The same iterates as ``count`` guarded calls."""
    ins = [ca.MX.sym("x", n), ca.MX.sym("radius"), ca.MX.sym("done"), ca.MX.sym("conv"), ca.MX.sym("iters"),
           ca.MX.sym("l", n), ca.MX.sym("u", n), ca.MX.sym("rho1", 3), ca.MX.sym("P", 2), ca.MX.sym("phi"),
           ca.MX.sym("F", 3), ca.MX.sym("sgn")]
    blocks = {}
    for size in {min(ITERATION_BLOCK, count), count % ITERATION_BLOCK} - {0}:
        state, rest = ins[:5], ins[5:]
        for _ in range(size):
            state = guarded(state[2], *state, *rest)
        run = ca.Function(f"block{size}", ins, state)
        skip = ca.Function(f"skip{size}", ins, ins[:5])
        blocks[size] = ca.Function.conditional(f"block{size}_or_skip", [run, skip], run)
    state, rest, left = ins[:5], ins[5:], count
    while left:
        size = min(ITERATION_BLOCK, left)
        state = blocks[size](state[2], *state, *rest)
        left -= size
    return ca.Function("newton_iterations", ins, state)


#: Poses a :class:`Step2` runs in CasADi's virtual machine before it compiles its step (about 2.5 s of
#: passes; the seed's step 1, 70 passes of 801 poses at once, compiles at its first call; a test's
#: few passes of 41 poses, each of another geometry, never makes a library).
COMPILE_AFTER_POSES = 20_000


class Step2:
    """The pose problem of one DOKR combination, and the pass over a trajectory.

    Built once per combination (symbolic construction happens here); :meth:`run`
    only evaluates.
    """

    def __init__(self, model: Model, fixed, settings: StepSettings, compile_after: int | None = COMPILE_AFTER_POSES):
        """``compile_after``: the poses its passes cover before it compiles its step (None: never, as
        ``benchmarks/run.py step2`` times the virtual machine)."""
        self.model, self.fixed, self.settings = model, tuple(fixed), settings
        self.compile_after = compile_after
        self.free = free_indices(fixed)
        self.step = self._build_step()
        self._passes: dict[int, ca.Function] = {}
        self._poses_run, self._compile_tried = 0, False

    def compile(self) -> bool:
        """Compile :attr:`step` to C (:func:`~prpr_nlp.model.native.compiled`; the same numbers, a pass
        about ten times faster) if not tried yet; whether it is compiled."""
        if not self._compile_tried:
            self._compile_tried = True
            step = compiled(self.step)
            if step is not self.step:
                self.step = step
                self._passes.clear()
        return self.step.is_a("External")

    def _count(self, poses: int) -> None:
        """Compile once the passes of this solver have covered ``compile_after`` poses:
        a compilation (about a second, once per machine) pays for itself only on many passes."""
        self._poses_run += poses
        if self.compile_after is not None and self._poses_run >= self.compile_after:
            self.compile()

    def _build_step(self) -> ca.Function:
        s, model, free = self.settings, self.model, self.free
        lo, hi = s.stroke
        # Before and after the iterations, scalar expressions in SX functions: the MX virtual
        # machine evaluates one node at a time, and as MX they were 12 of a pass's 20 us a pose.
        state, P, phi, dt = ca.SX.sym("state", 6), ca.SX.sym("P", 2), ca.SX.sym("phi"), ca.SX.sym("dt")
        rho1p, rho2p = state[:3], state[3:]  # [rho1; rho2] of the previous pose
        reach = s.max_speed * dt
        a, p, c = distal_quadratic(model)(P, phi)
        lo2, hi2 = ca.fmax(lo, rho2p - reach), ca.fmin(hi, rho2p + reach)
        feasible = 1
        lbs, ubs = [], []
        for i in range(3):
            if i in free:
                l_i, u_i, ok = _allowed_component(a[i], p[i], c[i], ca.fmax(lo, rho1p[i] - reach),
                                                  ca.fmin(hi, rho1p[i] + reach), lo2[i], hi2[i], rho1p[i])
                lbs.append(l_i)
                ubs.append(u_i)
                feasible = ca.logic_and(feasible, ok)
            else:
                r2 = ca.sqrt(a[i] * rho1p[i] ** 2 - 2 * p[i] * rho1p[i] + c[i])
                feasible = ca.logic_and(feasible, ca.logic_and(r2 >= lo2[i] - 1e-12, r2 <= hi2[i] + 1e-12))
        l = u = x = ca.SX(0, 1)
        if free:
            l, u = ca.vertcat(*lbs), ca.vertcat(*ubs)
            u = ca.fmax(u, l)  # an empty interval is reported by `feasible`; keep the box well formed
            x = ca.fmin(ca.fmax(rho1p[free], l), u)
        bounds = ca.Function("ppmp_bounds", [state, P, phi, dt], [l, u, x, feasible])
        xs = ca.SX.sym("x", len(free))
        rho1 = ca.vertcat(*[xs[free.index(i)] if i in free else rho1p[i] for i in range(3)])
        rho2 = model.expressions(P, phi, rho1, ca.DM.zeros(3))["rho2"]
        after = ca.Function("ppmp_next", [xs, state, P, phi], [ca.vertcat(rho1, rho2)])

        state, P, phi, F, dt, sgn = ca.MX.sym("state", 6), ca.MX.sym("P", 2), ca.MX.sym("phi"), \
            ca.MX.sym("F", 3), ca.MX.sym("dt"), ca.MX.sym("sgn")
        l, u, x, feasible = bounds(state, P, phi, dt)
        iters, conv = ca.MX(0), ca.MX(1)  # a pose with no free base length has nothing to solve
        if free:
            it = _newton_iteration(pose_objective(model, self.fixed, s), len(free))
            # Unrolled iterations; once converged (or stalled at round-off) the rest are
            # skipped by a switch, so that a pose costs only the iterations it needs.
            guarded = _skip_when_done(it, len(free))
            x, radius, done, conv, iters = _iterations(guarded, len(free), s.newton_iterations)(
                x, s.trust_radius_m, 0, conv, iters, l, u, state[:3], P, phi, F, sgn)
        return ca.Function("ppmp_step", [state, P, phi, F, dt, sgn],
                           [after(x, state, P, phi), feasible, conv, iters],
                           ["state", "P", "phi", "F", "dt", "sgn"], ["next", "feasible", "converged", "iters"])

    def pass_function(self, n_poses: int) -> ca.Function:
        """The pass over ``n_poses`` poses: ``step.mapaccum`` over ``n_poses - 1`` steps."""
        if n_poses not in self._passes:
            self._passes[n_poses] = self.step.mapaccum("ppmp_pass", n_poses - 1)
        return self._passes[n_poses]

    def run_many(self, tr, F, starts, keep_sign: bool = False, threads: int = 1):
        """Passes from several starts in one call (``map`` of the pass, ``threads`` in parallel).

        Returns ``(rho1 (m, N, 3), feasible (m, N-1), converged (m, N-1))``.
        """
        starts = np.atleast_2d(np.asarray(starts, float))
        m, N = starts.shape[0], tr.n_poses
        self._count(m * N)
        ev0 = self.model.evaluate(np.repeat(tr.P[:1], m, 0), np.repeat(tr.phi[:1], m), starts,
                                  np.repeat(F[:1], m, 0))
        sgn = np.sign(ev0["det_J2"]) if keep_sign else np.zeros(m)
        key = (N, m, threads)
        if key not in self._passes:
            self._passes[key] = self.pass_function(N).map(m, "thread", threads) if threads > 1 else \
                self.pass_function(N).map(m)
        state0 = np.hstack([starts, ev0["rho2"]])
        rep = lambda a: np.tile(a, (1, m))
        out = self._passes[key](state0.T, rep(tr.P[1:].T), rep(tr.phi[None, 1:]), rep(F[1:].T),
                                rep(tr.dt[None, :]), np.repeat(sgn, N - 1)[None, :])
        states = np.asarray(out[0]).reshape(6, m, N - 1)
        rho1 = np.concatenate([starts.T[:, :, None], states[:3]], axis=2).transpose(1, 2, 0)
        feas = np.asarray(out[1]).reshape(m, N - 1) > 0.5
        conv = np.asarray(out[2]).reshape(m, N - 1) > 0.5
        return rho1, feas, conv

    def run(self, tr, F, rho1_0, keep_sign: bool = False):
        """Pass from ``rho1_0`` at pose 0 along ``tr``.

        Returns ``(rho1 (n, 3), feasible (N-1,), converged (N-1,), iters (N-1,), sgn)``
        where row ``k`` of the flags is pose ``k + 1``. With ``keep_sign`` the guard
        keeps the sign of ``det(J2)`` at pose 0 (``sgn``), else ``sgn = 0``.
        """
        rho1_0 = np.asarray(rho1_0, float)
        ev0 = self.model.evaluate(tr.P[:1], tr.phi[:1], rho1_0[None], F[:1])
        sgn = float(np.sign(ev0["det_J2"][0])) if keep_sign else 0.0
        N = tr.n_poses
        self._count(N)
        state0 = np.concatenate([rho1_0, ev0["rho2"][0]])
        out = self.pass_function(N)(state0, tr.P[1:N].T, tr.phi[None, 1:N], F[1:N].T, tr.dt[None, :N - 1],
                                    sgn)
        states = np.column_stack([state0, np.asarray(out[0])])
        flags = [np.asarray(o).ravel() for o in out[1:]]
        return states[:3].T, flags[0] > 0.5, flags[1] > 0.5, flags[2].astype(int), sgn
