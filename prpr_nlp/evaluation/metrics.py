"""The figures a result is judged by, computed through the one model.

Every figure reported (max force, energy, crossings, between-step force) is
computed here from the per-pose table that is written to the case's CSV
(:data:`CSV_COLUMNS`), and that table comes from :class:`~prpr_nlp.model.Model`.
"""

from __future__ import annotations

import numpy as np

from ..model import Model, Trajectory
from ..model.trajectory import along_segments

CSV_COLUMNS = (
    "k,t_s,x_m,y_m,phi_rad,fx_N,fy_N,mz_Nm,rho11_m,rho21_m,rho31_m,rho12_m,rho22_m,rho32_m,"
    "tau11_N,tau21_N,tau31_N,tau12_N,tau22_N,tau32_N,det_J2"
).split(",")


def pose_table(model: Model, tr: Trajectory, F: np.ndarray, rho1: np.ndarray) -> dict:
    """Per-pose table (CSV_COLUMNS) of the poses ``0..len(rho1)-1``, through the model."""
    n = rho1.shape[0]
    if n == 0:  # a method that solved no pose: an empty table, header only
        return {c: np.zeros(0) for c in CSV_COLUMNS}
    ev = model.evaluate(tr.P[:n], tr.phi[:n], rho1, F[:n])
    rho1 = rho1 if model.redundant else np.zeros_like(rho1)
    cols = [np.arange(n), tr.t[:n], tr.P[:n, 0], tr.P[:n, 1], tr.phi[:n], F[:n, 0], F[:n, 1], F[:n, 2],
            *rho1.T, *ev["rho2"].T, *ev["tau1"].T, *ev["tau2"].T, ev["det_J2"]]
    return dict(zip(CSV_COLUMNS, cols))


def actuator_arrays(steps: dict) -> tuple[np.ndarray, np.ndarray]:
    """(n, 6) lengths and forces of the six actuators, 11..31 then 12..32."""
    rho = np.column_stack([steps[f"rho{i}{j}_m"] for j in (1, 2) for i in (1, 2, 3)])
    tau = np.column_stack([steps[f"tau{i}{j}_N"] for j in (1, 2) for i in (1, 2, 3)])
    return rho, tau


def max_force(steps: dict) -> float:
    return float(np.max(np.abs(actuator_arrays(steps)[1])))


def energy(steps: dict) -> float:
    """Table 1's energy: ``sum_k sum_j |tau_j(k) (rho_j(k+1) - rho_j(k))|`` (conventions.md)."""
    rho, tau = actuator_arrays(steps)
    return float(np.sum(np.abs(tau[:-1] * np.diff(rho, axis=0))))


def singularity_crossings(det_J2: np.ndarray) -> int:
    """Sign changes of det(J2) between consecutive poses (a zero counts as a change)."""
    s = np.sign(det_J2)
    return int(np.count_nonzero(s[1:] * s[:-1] <= 0))


def segment_forces(model: Model, tr: Trajectory, F, rho1, steps: np.ndarray, samples: int):
    """|tau| max and det(J2) at ``samples`` interior points (endpoints included) of the
    straight segments from pose k to k+1, k in ``steps``: (len(steps), samples + 2) each."""
    u = np.arange(0, samples + 2) / (samples + 1)
    tau, det = forces_at(model, tr, F, rho1, np.repeat(steps, u.size), np.tile(u, len(steps)))
    return tau.reshape(len(steps), -1), det.reshape(len(steps), -1)


#: Bisection steps on a segment where det(J2) changes sign: the bracket shrinks to 2^-60 of a step.
ROOT_STEPS = 60
#: Golden-section steps refining the largest sample of each segment (the bracket shrinks by 0.618 each).
PEAK_STEPS = 40


def forces_at(model: Model, tr: Trajectory, F, rho1, steps: np.ndarray, u: np.ndarray):
    """|tau| max and det(J2) at fraction ``u[j]`` of segment ``steps[j]`` (one point each)."""
    lerp = lambda X: along_segments(X, steps, u)
    ev = model.evaluate(lerp(tr.P), lerp(tr.phi), lerp(rho1), lerp(F))
    return np.abs(np.hstack([ev["tau1"], ev["tau2"]])).max(axis=1), ev["det_J2"]


def _finite_max(x: np.ndarray) -> float:
    return float(np.max(x[np.isfinite(x)], initial=0.0))


def segment_peaks(model: Model, tr: Trajectory, F, rho1, samples: int):
    """Per segment (pose k to k+1) the largest |tau| found along it and where: ``(peak, u)``,
    each of length ``n - 1``. Sampled at ``samples`` interior points and the endpoints, the
    largest sample refined by a golden-section search between its neighbours. Non-finite
    values (det(J2) exactly 0 at a sample) count as 0 here; see :func:`max_force_between_steps`."""
    n = rho1.shape[0]
    seg = np.arange(n - 1)
    tau, det = segment_forces(model, tr, F, rho1, seg, samples)
    tau = np.where(np.isfinite(tau), tau, 0.0)
    du = 1.0 / (samples + 1)
    j = np.argmax(tau, axis=1)
    peak, where = tau[seg, j], j * du
    a, b = np.clip((j - 1) * du, 0, 1), np.clip((j + 1) * du, 0, 1)
    r = (np.sqrt(5) - 1) / 2
    for _ in range(PEAK_STEPS):
        c, d = b - r * (b - a), a + r * (b - a)
        fc, _ = forces_at(model, tr, F, rho1, seg, c)
        fd, _ = forces_at(model, tr, F, rho1, seg, d)
        fc, fd = np.where(np.isfinite(fc), fc, 0.0), np.where(np.isfinite(fd), fd, 0.0)
        for f, x in ((fc, c), (fd, d)):
            up = f > peak
            peak, where = np.where(up, f, peak), np.where(up, x, where)
        left = fc >= fd
        a, b = np.where(left, a, c), np.where(left, d, b)
    return peak, where, det


def max_force_between_steps(model: Model, tr: Trajectory, F: np.ndarray, rho1: np.ndarray,
                            samples: int) -> float:
    """Largest |tau| along the straight segments between consecutive poses.

    Pose, wrench and base lengths are interpolated linearly. Each segment is sampled
    at ``samples`` interior points and its endpoints; then the largest sample is
    refined by a golden-section search between its neighbours, so that a denser
    sampling finds no more unless the segment has a second, narrow peak
    (:func:`segment_peaks`). Where
    det(J2) changes sign between two samples (a singularity crossed between the
    poses, where the force is small at both) the sign change is bisected to 2^-60 of
    the step and the force is taken at its ends: the true supremum is unbounded, and
    the figure, huge, says so.
    """
    n = rho1.shape[0]
    if n < 2:
        return max_force(pose_table(model, tr, F, rho1))
    peak, _, det = segment_peaks(model, tr, F, rho1, samples)
    best = float(np.max(peak))
    du = 1.0 / (samples + 1)
    # a crossing: bisect the first sign change of det(J2) on each such segment
    flips = np.sign(det[:, 1:]) * np.sign(det[:, :-1]) <= 0
    cross = np.flatnonzero(np.any(flips, axis=1))
    if cross.size:
        first = np.argmax(flips[cross], axis=1)
        lo, hi = first * du, (first + 1) * du
        _, det_lo = forces_at(model, tr, F, rho1, cross, lo)
        for _ in range(ROOT_STEPS):
            mid = (lo + hi) / 2
            _, det_mid = forces_at(model, tr, F, rho1, cross, mid)
            same = np.sign(det_mid) == np.sign(det_lo)
            lo, hi = np.where(same, mid, lo), np.where(same, hi, mid)
        for u in (lo, hi):
            f, _ = forces_at(model, tr, F, rho1, cross, u)
            best = max(best, _finite_max(f))
    return best
