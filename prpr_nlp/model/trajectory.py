"""End-effector trajectories with their timing, and the wrenches along them.

A :class:`Trajectory` is a sampled path: positions ``P_k``, orientation
``phi_k``, unit tangents and times ``t_k`` at a constant speed along the exact
arc length (conventions.md: ``dt_k = (s_{k+1} - s_k) / v``).
"""

from __future__ import annotations

from dataclasses import dataclass
import hashlib
import math
from pathlib import Path
import stat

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


def along_segments(X, k, u) -> np.ndarray:
    """``X`` (one row per pose) at fraction ``u[j]`` of segment ``k[j]`` (pose k to k+1),
    on the straight line: the one interpolation shared by the forces between poses, the
    NLP's segment points and the subdivided trajectory of the segment-aware DP."""
    X, k, u = np.asarray(X, float), np.asarray(k, int), np.asarray(u, float)
    w = u.reshape(-1, *([1] * (X.ndim - 1)))
    return X[k] * (1 - w) + X[k + 1] * w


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


class WaypointError(ValueError):
    """A waypoint CSV that cannot be used; the message names the line, never quotes the file."""


#: Largest waypoint CSV read (bytes): about a million waypoints.
MAX_WAYPOINT_BYTES = 64 * 1024 * 1024


def file_digest(path) -> str:
    """``"sha256:<hex>"`` of a file's content (what a resume compares)."""
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return f"sha256:{h.hexdigest()}"


def read_waypoints_csv(path) -> np.ndarray:
    """Read ``x_m,y_m`` rows into an (N, 2) array.

    The first line may be the header ``x_m,y_m`` (checked by name: no other header is
    read); lines that are blank or start with ``#`` are skipped. Every row has the two
    columns, finite, and differs from the row before it. Errors name the line and never
    quote the file (which may not be a waypoint CSV at all).
    """
    p = Path(path)
    st = p.stat()
    if not stat.S_ISREG(st.st_mode):
        raise WaypointError("is not a regular file")
    if st.st_size > MAX_WAYPOINT_BYTES:
        raise WaypointError(f"file of {st.st_size} bytes exceeds the limit of {MAX_WAYPOINT_BYTES} bytes")
    with open(p, "rb") as fh:
        data = fh.read(MAX_WAYPOINT_BYTES + 1)
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = data[: exc.start].count(b"\n") + 1
        raise WaypointError(f"line {line}: not UTF-8 text") from None
    rows, lines = [], []
    first = True
    for lineno, line in enumerate(text.splitlines(), 1):
        line = line.strip()
        if not line or line.startswith("#"):
            continue
        parts = [q.strip() for q in line.split(",")]
        if first:
            first = False
            if not _numeric(parts[0]):
                if [q.lower() for q in parts] != ["x_m", "y_m"]:
                    raise WaypointError(f"line {lineno}: the header must be x_m,y_m (two columns, x first)")
                continue
        if len(parts) != 2:
            raise WaypointError(f"line {lineno}: expected 2 columns (x_m,y_m), got {len(parts)}")
        try:
            x, y = float(parts[0]), float(parts[1])
        except ValueError:
            raise WaypointError(f"line {lineno}: x_m and y_m must be numbers") from None
        if not (math.isfinite(x) and math.isfinite(y)):
            raise WaypointError(f"line {lineno}: x_m and y_m must be finite")
        if rows and rows[-1] == [x, y]:
            raise WaypointError(f"line {lineno}: repeats the waypoint of line {lines[-1]} (successive waypoints "
                                "must differ)")
        rows.append([x, y])
        lines.append(lineno)
    if len(rows) < 2:
        raise WaypointError(f"needs at least 2 waypoints, got {len(rows)}")
    return np.asarray(rows, float).reshape(-1, 2)


def _numeric(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True
