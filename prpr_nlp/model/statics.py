"""Kinematics and statics of the 3-PRPR and the 3-RPR, written once in CasADi.

Every solver, the evaluation, the plots and the exports use :class:`Model`;
there is no second copy of the physics anywhere in the package.

Notation follows the paper (Section 3.1) and ``conventions.md``:

* ``O_i``: base vertices on a circle of radius ``base_side / sqrt(3)`` at the leg
  angles ``theta_i`` (90, 210, 330 deg for the seed case).
* ``n_i1 = (O_{i+1} - O_i) / |O_{i+1} - O_i|``: direction of base prismatic joint i.
* ``A_i = O_i + rho_i1 n_i1``: base revolute joint (``A_i = O_i`` for the 3-RPR).
* ``B_i = P + r_p [cos(theta_i + phi), sin(theta_i + phi)]``: platform joints.
* ``rho_i2 = |B_i - A_i|``, ``n_i2 = (B_i - A_i) / rho_i2``: distal prismatic joint.
* ``J2^T``: columns ``[n_i2; k . (PB_i x n_i2)]`` (Eq. 1), ``J2^T tau2 = F`` (Eq. 2).
* ``tau2 = J2^-T F`` (Eq. 5) and ``tau1 = A tau2`` with ``A = diag(n_i1 . n_i2)`` (Eq. 4).
"""

from __future__ import annotations

import functools
import math

import casadi as ca
import numpy as np

from .geometry import MANIPULATORS, PRPR, RPR, Geometry

__all__ = ["Model", "statics_expressions", "Geometry", "PRPR", "RPR", "MANIPULATORS"]

def _cross2(a, b):
    """z-component of the planar cross product ``k . (a x b)``."""
    return a[0] * b[1] - a[1] * b[0]


def statics_expressions(geometry: Geometry, redundant: bool, P, phi, rho1, F):
    """Symbolic kinematics and statics of one pose.

    ``P`` (2), ``phi`` (1), ``rho1`` (3) and ``F`` (3) may be SX or MX. Returns a
    dict of expressions; ``tau2`` is the condensed form of Eq. (5). The lifted
    formulation of the whole-trajectory NLP uses ``J2T`` instead and imposes
    ``J2T tau2 = F`` as a constraint.
    """
    R, r = geometry.base_radius_m, geometry.platform_radius_m
    theta = [math.radians(a) for a in geometry.leg_angles_deg]
    O = [np.array([R * math.cos(t), R * math.sin(t)]) for t in theta]
    n1 = []
    for i in range(3):
        d = O[(i + 1) % 3] - O[i]
        n1.append(d / np.linalg.norm(d))
    A, B, PB, rho2, n2 = [], [], [], [], []
    for i in range(3):
        Ai = O[i] + rho1[i] * n1[i] if redundant else ca.DM(O[i])
        PBi = ca.vertcat(r * ca.cos(theta[i] + phi), r * ca.sin(theta[i] + phi))
        Bi = P + PBi
        d = Bi - Ai
        rho_i2 = ca.sqrt(d[0] ** 2 + d[1] ** 2)
        A.append(Ai)
        B.append(Bi)
        PB.append(PBi)
        rho2.append(rho_i2)
        n2.append(d / rho_i2)
    # Eq. (1): column i of J2^T is [n_i2; k.(PB_i x n_i2)].
    J2T = ca.horzcat(*[ca.vertcat(n2[i], _cross2(PB[i], n2[i])) for i in range(3)])
    det_J2 = ca.det(J2T)
    # Eq. (5) through the adjugate: tau2 = adj(J2^T) F / det(J2^T). Written this
    # way so that the expression is a rational function, smooth away from det = 0.
    tau2 = ca.mtimes(_adjugate3(J2T), F) / det_J2
    a_diag = ca.vertcat(*[ca.dot(ca.DM(n1[i]), n2[i]) if redundant else 0 for i in range(3)])
    tau1 = a_diag * tau2  # Eq. (4)
    return {
        "rho2": ca.vertcat(*rho2),
        "n2": ca.horzcat(*n2),
        "A": ca.horzcat(*A),
        "B": ca.horzcat(*B),
        "J2T": J2T,
        "det_J2": det_J2,
        "a_diag": a_diag,
        "tau1": tau1,
        "tau2": tau2,
        "O": np.column_stack(O),
        "n1": np.column_stack(n1),
    }


def _adjugate3(M):
    """Adjugate of a 3x3 matrix, so that ``M adj(M) = det(M) I``."""
    c = lambda i, j: (M[(i + 1) % 3, (j + 1) % 3] * M[(i + 2) % 3, (j + 2) % 3]
                      - M[(i + 1) % 3, (j + 2) % 3] * M[(i + 2) % 3, (j + 1) % 3])
    # adj(M)[j, i] = cofactor(i, j)
    return ca.vertcat(*[ca.horzcat(*[c(j, i) for j in range(3)]) for i in range(3)])


class Model:
    """The one model of a manipulator kind and geometry.

    ``pose`` is the CasADi function of one pose; ``pose_map(n)`` is the same
    function mapped over ``n`` poses (columns), which is how whole trajectories
    are evaluated numerically.
    """

    INPUTS = ("P", "phi", "rho1", "F")
    OUTPUTS = ("rho2", "tau1", "tau2", "det_J2", "a_diag", "A", "B", "J2T")

    def __init__(self, geometry: Geometry, manipulator: str = PRPR):
        if manipulator not in MANIPULATORS:
            raise ValueError(f"unknown manipulator {manipulator!r}")
        self.geometry = geometry
        self.manipulator = manipulator
        self.redundant = manipulator == PRPR
        P, phi, rho1, F = ca.SX.sym("P", 2), ca.SX.sym("phi"), ca.SX.sym("rho1", 3), ca.SX.sym("F", 3)
        ex = statics_expressions(geometry, self.redundant, P, phi, rho1, F)
        self.O = ex["O"]  # 2x3 base vertices, numbers
        self.n1 = ex["n1"]  # 2x3 base joint directions, numbers
        self._outs = {k: ca.vec(ex[k]) if k in ("A", "B", "J2T") else ex[k] for k in self.OUTPUTS}
        self._syms = [P, phi, rho1, F]
        self._poses: dict[tuple, ca.Function] = {}
        self._maps: dict[tuple, ca.Function] = {}
        self.pose = self._pose_of(self.OUTPUTS)

    def _pose_of(self, outputs: tuple) -> ca.Function:
        """The pose function with the outputs ``outputs`` only: the same expressions, the algorithm
        pruned to what they need (the bounds' tables need the columns, not the forces)."""
        if outputs not in self._poses:
            name = "pose" if outputs == self.OUTPUTS else "pose_" + "_".join(outputs)
            self._poses[outputs] = ca.Function(name, self._syms, [self._outs[k] for k in outputs],
                                               list(self.INPUTS), list(outputs))
        return self._poses[outputs]

    @classmethod
    @functools.cache
    def of(cls, geometry: Geometry, manipulator: str = PRPR) -> "Model":
        """The one model of this geometry and kind in this process: its CasADi functions, and the
        solvers the methods build on them (cached by model), are made once and reused."""
        return cls(geometry, manipulator)

    def expressions(self, P, phi, rho1, F):
        """Symbolic expressions of one pose, for building optimisation problems."""
        return statics_expressions(self.geometry, self.redundant, P, phi, rho1, F)

    def pose_map(self, n: int, outputs: tuple | None = None) -> ca.Function:
        """:attr:`pose` (or its outputs ``outputs`` alone) mapped over ``n`` poses, made once."""
        key = (n, self.OUTPUTS if outputs is None else tuple(outputs))
        if key not in self._maps:
            self._maps[key] = self._pose_of(key[1]).map(n)
        return self._maps[key]

    def evaluate(self, P, phi, rho1, F, outputs=None) -> dict[str, np.ndarray]:
        """Evaluate the model over ``N`` poses given as row arrays.

        ``P`` (N, 2), ``phi`` (N,), ``rho1`` (N, 3), ``F`` (N, 3). Returns arrays with
        one row per pose: ``rho2``, ``tau1``, ``tau2`` (N, 3), ``a_diag`` (N, 3),
        ``det_J2`` (N,), ``A``, ``B`` (N, 2, 3) and ``J2T`` (N, 3, 3); ``outputs`` (names of
        :attr:`OUTPUTS`) only those, computed alone.
        """
        if isinstance(outputs, str):
            raise ValueError(f"outputs: a sequence of names, got the string {outputs!r}")
        outputs = self.OUTPUTS if outputs is None else tuple(outputs)
        if not set(outputs) <= set(self.OUTPUTS):
            raise ValueError(f"outputs: unknown {sorted(set(outputs) - set(self.OUTPUTS))}")
        if not outputs or len(set(outputs)) < len(outputs):
            raise ValueError(f"outputs: one or more names, each once, got {list(outputs)}")
        P = np.ascontiguousarray(np.atleast_2d(np.asarray(P, float)))
        N = P.shape[0]
        ins = [P] + [np.ascontiguousarray(np.broadcast_to(np.asarray(x, float), shape))
                     for x, shape in ((phi, (N,)), (rho1, (N, 3)), (F, (N, 3)))]
        f = self.pose_map(N, outputs)
        # The map's inputs and outputs are (m, N), dense: their nonzeros in column-major order are
        # an (N, m) array's in row-major order, so the function reads and writes numpy's memory
        # directly (a DM's conversion to numpy, through a list of floats, took 60 % of the time).
        res = [np.empty((N, f.size1_out(i))) for i in range(f.n_out())]
        if N:
            buf, call = f.buffer()
            for i, a in enumerate(ins):
                buf.set_arg(i, memoryview(a))
            for i, a in enumerate(res):
                buf.set_res(i, memoryview(a))
            call()
            if buf.ret() != 0:
                raise ArithmeticError(f"the model's evaluation failed (CasADi return code {buf.ret()})")
        out = {}
        for name, a in zip(outputs, res):
            if name in ("A", "B"):
                a = a.reshape(N, 3, 2).transpose(0, 2, 1)
            elif name == "J2T":
                a = a.reshape(N, 3, 3).transpose(0, 2, 1)
            elif name == "det_J2":
                a = a[:, 0]
            out[name] = a
        return out

    def reach_bounds(self, P, phi, stroke) -> tuple[np.ndarray, np.ndarray]:
        """Smallest and largest reachable ``rho_i2`` of each leg at each pose.

        For the 3-PRPR, ``rho_i2^2`` is a convex quadratic in ``rho_i1`` (Section 3),
        so over the base stroke it is smallest at the clipped projection of
        ``B_i - O_i`` on ``n_i1`` and largest at one end of the stroke. All three
        candidates are evaluated through :attr:`pose`.
        """
        P = np.atleast_2d(np.asarray(P, float))
        N = P.shape[0]
        lo, hi = stroke
        if not self.redundant:
            rho2 = self.evaluate(P, phi, np.zeros((N, 3)), np.zeros((N, 3)))["rho2"]
            return rho2, rho2
        B = self.evaluate(P, phi, np.zeros((N, 3)), np.zeros((N, 3)))["B"]  # (N, 2, 3)
        proj = np.einsum("nki,ki->ni", B - self.O[None], self.n1)
        cand = [np.full((N, 3), lo), np.full((N, 3), hi), np.clip(proj, lo, hi)]
        r = [self.evaluate(P, phi, c, np.zeros((N, 3)))["rho2"] for c in cand]
        return r[2], np.maximum(r[0], r[1])
