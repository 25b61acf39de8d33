"""Reference step 2: the pose problem solved by IPOPT, pose by pose, in a Python loop.

The same problem as :mod:`prpr_nlp.ppmp_step` written the direct way (the paper's
fmincon formulation): variables are the free base lengths, the distal lengths are
constraints with bounds from the stroke and the velocity limit. The ``nlpsol`` is
built once per combination with the pose as parameters; only the loop is in Python.
Slow (about 2 s per 801-pose pass) but independent of the projected-Newton solver,
so that the two can check each other (``solver.step2: ipopt``).
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from .. import interrupt
from ..model import Model
from ..model.combinations import free_indices
from .threads import prepare_ipopt


class Step2Ipopt:
    def __init__(self, model: Model, fixed, settings):
        self.model, self.fixed, self.settings = model, tuple(fixed), settings
        self.free = free_indices(fixed)
        n = len(self.free)
        x = ca.SX.sym("x", n)
        par = ca.SX.sym("p", 2 + 1 + 3 + 3)  # P, phi, F, rho1 of the held legs (and placeholders)
        P, phi, F, held = par[0:2], par[2], par[3:6], par[6:9]
        rho1 = ca.vertcat(*[x[self.free.index(i)] if i in self.free else held[i] for i in range(3)])
        ex = model.expressions(P, phi, rho1, F)
        f = ca.sumsqr(ex["tau1"]) + ca.sumsqr(ex["tau2"])  # Eq. (6)
        prepare_ipopt()
        self.solver = ca.nlpsol("ppmp_pose", "ipopt", {"x": x, "p": par, "f": f, "g": ex["rho2"]},
                                {"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes",
                                 "ipopt.tol": 1e-10, "ipopt.max_iter": 500}) if n else None

    def run(self, tr, F, rho1_0, keep_sign: bool = False):
        if keep_sign:
            raise NotImplementedError("the singularity guard is implemented in the projected-Newton step 2 only")
        s, model = self.settings, self.model
        lo, hi = s.stroke
        N = tr.n_poses
        rho1 = np.zeros((N, 3))
        rho1[0] = rho1_0
        rho2p = model.evaluate(tr.P[:1], tr.phi[:1], rho1[:1], F[:1])["rho2"][0]
        feasible, converged, iters = np.ones(N - 1, bool), np.ones(N - 1, bool), np.zeros(N - 1, int)
        for k in range(1, N):
            reach = s.max_speed * tr.dt[k - 1]
            prev = rho1[k - 1]
            rho1[k] = prev
            if self.solver is not None:
                fr = self.free
                par = np.concatenate([tr.P[k], [tr.phi[k]], F[k], prev])
                sol = self.solver(x0=prev[fr], p=par, lbx=np.maximum(lo, prev[fr] - reach),
                                  ubx=np.minimum(hi, prev[fr] + reach),
                                  lbg=np.maximum(lo, rho2p - reach), ubg=np.minimum(hi, rho2p + reach))
                interrupt.check()  # an interrupt inside IPOPT comes back as a verdict: see prpr_nlp.interrupt
                st = self.solver.stats()
                converged[k - 1] = st["success"]
                feasible[k - 1] = st["return_status"] not in ("Infeasible_Problem_Detected",)
                iters[k - 1] = st["iter_count"]
                rho1[k, fr] = np.asarray(sol["x"]).ravel()
            rho2 = model.evaluate(tr.P[k:k + 1], tr.phi[k:k + 1], rho1[k:k + 1], F[k:k + 1])["rho2"][0]
            if self.solver is None:
                feasible[k - 1] = np.all((rho2 >= np.maximum(lo, rho2p - reach) - 1e-12)
                                         & (rho2 <= np.minimum(hi, rho2p + reach) + 1e-12))
            rho2p = rho2
        return rho1, feasible, converged, iters, 0.0
