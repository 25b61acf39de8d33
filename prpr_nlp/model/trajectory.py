"""End-effector trajectories with their timing, and the wrenches along them.

A :class:`Trajectory` is a sampled path: positions ``P_k``, orientation
``phi_k``, unit tangents and times ``t_k`` at a constant speed along the exact
arc length (conventions.md: ``dt_k = (s_{k+1} - s_k) / v``).
"""

from __future__ import annotations

from dataclasses import dataclass
import math

import numpy as np


@dataclass(frozen=True, eq=False)
class Trajectory:
    P: np.ndarray  # (N, 2) m
    phi: np.ndarray  # (N,) rad
    tangent: np.ndarray  # (N, 2) unit direction of motion
    t: np.ndarray  # (N,) s

    @property
    def n_poses(self) -> int:
        return self.P.shape[0]

    @property
    def dt(self) -> np.ndarray:
        """(N-1,) time of each step, ``dt_k = t_{k+1} - t_k``."""
        return np.diff(self.t)

    def subset(self, poses) -> "Trajectory":
        """The poses with these indices, in order, with their own times."""
        idx = np.asarray(poses)
        return Trajectory(P=self.P[idx], phi=self.phi[idx], tangent=self.tangent[idx], t=self.t[idx])


def _timed(P, tangent, s, phi_rad, speed):
    N = P.shape[0]
    return Trajectory(P=P, phi=np.full(N, phi_rad), tangent=tangent, t=(s - s[0]) / speed)


def spiral(center_m, a_m, psi_deg, beta_start_deg, beta_end_deg, poses, speed_m_s, phi_deg):
    """Logarithmic spiral of Eq. (10): ``r = a e^{kappa beta}``, ``kappa = cot(psi)``.

    The tangent makes the angle ``psi`` with the radius, so the direction of
    motion is ``(cos(beta + psi), sin(beta + psi))`` and the exact arc length is
    ``s = (r - a) / cos(psi)``.
    """
    psi = math.radians(psi_deg)
    beta = np.linspace(math.radians(beta_start_deg), math.radians(beta_end_deg), poses)
    r = a_m * np.exp(beta / math.tan(psi))
    P = np.asarray(center_m, float) + r[:, None] * np.column_stack([np.cos(beta), np.sin(beta)])
    tangent = np.column_stack([np.cos(beta + psi), np.sin(beta + psi)])
    s = (r - a_m) / math.cos(psi)
    return _timed(P, tangent, s, math.radians(phi_deg), speed_m_s)


def circle(center_m, radius_m, start_deg, end_deg, poses, speed_m_s, phi_deg):
    """Circular arc, counterclockwise when ``end_deg > start_deg``."""
    ang = np.radians(np.linspace(start_deg, end_deg, poses))
    P = np.asarray(center_m, float) + radius_m * np.column_stack([np.cos(ang), np.sin(ang)])
    sgn = 1.0 if end_deg >= start_deg else -1.0
    tangent = sgn * np.column_stack([-np.sin(ang), np.cos(ang)])
    s = radius_m * np.abs(ang - ang[0])
    return _timed(P, tangent, s, math.radians(phi_deg), speed_m_s)


def line(start_m, end_m, poses, speed_m_s, phi_deg):
    """Straight segment from ``start_m`` to ``end_m``."""
    p0, p1 = np.asarray(start_m, float), np.asarray(end_m, float)
    u = np.linspace(0.0, 1.0, poses)
    P = p0 + u[:, None] * (p1 - p0)
    L = float(np.linalg.norm(p1 - p0))
    tangent = np.tile((p1 - p0) / L, (poses, 1))
    return _timed(P, tangent, u * L, math.radians(phi_deg), speed_m_s)


def waypoints(points_m, speed_m_s, phi_deg):
    """Polyline through waypoints (read from a CSV), timed along its chords.

    The tangent at a waypoint is the direction of the chord leaving it (the last
    one takes the chord arriving at it).
    """
    P = np.asarray(points_m, float)
    seg = np.diff(P, axis=0)
    L = np.linalg.norm(seg, axis=1)
    u = seg / L[:, None]
    tangent = np.vstack([u, u[-1:]])
    s = np.concatenate([[0.0], np.cumsum(L)])
    return _timed(P, tangent, s, math.radians(phi_deg), speed_m_s)


def read_waypoints_csv(path) -> np.ndarray:
    """Read ``x_m,y_m`` rows (a header line is allowed) into an (N, 2) array."""
    rows = []
    with open(path, newline="") as fh:
        for lineno, text in enumerate(fh, 1):
            text = text.strip()
            if not text or text.startswith("#"):
                continue
            parts = [p.strip() for p in text.split(",")]
            try:
                rows.append([float(parts[0]), float(parts[1])])
            except (ValueError, IndexError):
                if lineno == 1 and not rows:
                    continue  # header
                raise ValueError(f"line {lineno}: expected 'x_m,y_m', got {text!r}") from None
    return np.asarray(rows, float).reshape(-1, 2)
