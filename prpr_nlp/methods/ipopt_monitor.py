"""Stopping an IPOPT solve whose multipliers diverge, before its iterations become slow.

A solve that loses its constraint qualification does not fail at once. Seen (seed spiral,
11 and 31 held, stage 2 from the 9 mm grid's optimum, docs/whole_trajectory_evidence.md,
section 8): the largest multiplier grew from about 1e5 to 1e14 in 25 iterations, IPOPT
then relaxed a bound at every iteration ("Slack too small"), MUMPS needed more memory and
factorised again, and single iterations took minutes: the iteration budget did not bound
the solve's time. In the seed's healthy stage-2 solves they stay at most 5.7e5 (3.7e6 with the
9 mm grid).

:class:`DivergenceMonitor` is IPOPT's iteration callback (CasADi's ``iteration_callback``):
after every iteration it reads the largest ``|lam_x|`` and ``|lam_g|`` and asks IPOPT to stop
(``User_Requested_Stop``) once either exceeds :data:`MULTIPLIER_CAP`. It reads only, so the
iterates of a solve it does not stop are IPOPT's own; and it counts iterations, not seconds,
so a stop is repeatable. The caller reports the stop as the verdict ``Multipliers_Diverging``.

It watches stage 2 only (``active``): stage 2 starts at a verified feasible optimum, so its
multipliers have no reason to grow without bound. A stage-1 solve of an infeasible problem
does grow them, on its way to IPOPT's proof (``Infeasible_Problem_Detected``, the precise
status; tests/scenarios/speed_too_low.yaml), and its restoration phase is capped already.
"""

from __future__ import annotations

import casadi as ca

#: Largest multiplier a watched solve may reach (stage 2: J of energy per unit of the
#: constraint). Over five orders of magnitude above the healthy solves of the seed (at most
#: 3.7e6); the diverging one crossed it 20 iterations before its first slow iteration.
MULTIPLIER_CAP = 1e12


class DivergenceMonitor(ca.Callback):
    """IPOPT's iteration callback for an NLP with ``n_x`` variables, ``n_g`` constraints and
    ``n_p`` parameters. ``fired`` tells whether it stopped the last solve (reset it before)."""

    def __init__(self, n_x: int, n_g: int, n_p: int, cap: float | None = None):
        ca.Callback.__init__(self)
        self.n_x, self.n_g, self.n_p = n_x, n_g, n_p
        self.cap = MULTIPLIER_CAP if cap is None else cap
        self.fired = False
        self.active = True  # False: every iteration passes unread
        self.largest = 0.0  # the largest multiplier seen in the last solve
        self.construct("divergence_monitor", {})

    def get_n_in(self):
        return ca.nlpsol_n_out()

    def get_n_out(self):
        return 1

    def get_name_in(self, i):
        return ca.nlpsol_out(i)

    def get_name_out(self, i):
        return "stop"

    def get_sparsity_in(self, i):
        name = ca.nlpsol_out(i)
        size = {"f": 1, "x": self.n_x, "lam_x": self.n_x, "g": self.n_g, "lam_g": self.n_g, "lam_p": self.n_p}
        return ca.Sparsity.dense(size[name]) if size.get(name) else ca.Sparsity(0, 0)

    def reset(self, active: bool = True) -> None:
        """Before a solve: nothing fired yet; ``active`` whether this solve is watched."""
        self.fired, self.largest, self.active = False, 0.0, active

    def eval(self, arg):
        if not self.active:
            return [0]
        given = dict(zip(ca.nlpsol_out(), arg))
        # the largest |multiplier|, computed by CasADi (not copied into Python): a few microseconds
        largest = max((float(ca.mmax(ca.fabs(given[k]))) for k in ("lam_x", "lam_g") if given[k].numel()),
                      default=0.0)
        self.largest = max(self.largest, largest)
        if largest > self.cap:
            self.fired = True
            return [1]
        return [0]
