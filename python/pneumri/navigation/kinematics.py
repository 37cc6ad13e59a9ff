"""Cartesian kinematics of a robot of N prismatic axes, and the frames of navigation.

Frames:
- robot frame [m]: the robot point is `origin + sum_i q_i d_i` (q_i the position of
  axis i along its unit direction d_i); the needle tip is the robot point plus
  `tip_offset`;
- scanner frame (RAS, mm), the navigation software's: the calibration transform
  T (4x4, mm) maps a robot-frame point p [mm] to the scanner, T·[p, 1].

Inverse kinematics is least squares over the axis directions: q = D⁺ (p − origin − tip),
D = [d_1 … d_N]; the residual D q − (p − origin − tip) is the part of the target no axis
can reach (nonzero for a 1-axis robot and an off-axis target).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: tolerance on RᵀR − I and det R − 1 for a rotation sent as float32 [-]
#: (float32 rounding of an orthonormal matrix is ~1e-7; 1e-4 accepts any honest one)
ROTATION_TOLERANCE = 1e-4


@dataclass(frozen=True)
class CartesianRobot:
    """Axes as unit directions in the robot frame, with their allowed ranges."""

    #: robot point when every axis is at q = 0, robot frame [m]
    origin_m: np.ndarray
    #: needle tip relative to the robot point, robot frame [m]
    tip_offset_m: np.ndarray
    #: unit direction of each axis, rows, robot frame [-]
    directions: np.ndarray
    #: (low, high) position of each axis: its soft limits [m]
    limits_m: np.ndarray

    def __post_init__(self) -> None:
        d = np.asarray(self.directions, dtype=float)
        if d.ndim != 2 or d.shape[1] != 3 or d.shape[0] < 1:
            raise ValueError(f"directions: shape {d.shape}; allowed: N x 3 with N >= 1")
        norms = np.linalg.norm(d, axis=1)
        if not np.all(np.abs(norms - 1.0) < 1e-9):
            raise ValueError(f"directions: norms {norms.tolist()}; allowed: unit vectors")

    @property
    def axes(self) -> int:
        return len(self.directions)

    def tip(self, q_m) -> np.ndarray:
        """Needle tip in the robot frame for axis positions q [m]."""
        q = np.asarray(q_m, dtype=float)
        return self.origin_m + self.directions.T @ q + self.tip_offset_m

    def inverse(self, tip_m) -> tuple[np.ndarray, np.ndarray]:
        """Axis positions whose tip is nearest `tip_m` (least squares), and the residual
        target − reached tip [m]."""
        want = np.asarray(tip_m, dtype=float) - self.origin_m - self.tip_offset_m
        q, *_ = np.linalg.lstsq(self.directions.T, want, rcond=None)
        return q, want - self.directions.T @ q

    def reach(self, tip_m, tolerance_m: float) -> "Reach":
        """Whether the tip can be brought to `tip_m`: every axis inside its limits and the
        residual within `tolerance_m`."""
        q, residual = self.inverse(tip_m)
        r = float(np.linalg.norm(residual))
        lo, hi = self.limits_m[:, 0], self.limits_m[:, 1]
        outside = [i for i in range(self.axes) if not (lo[i] <= q[i] <= hi[i])]
        why = []
        if r > tolerance_m:
            why.append(f"{r * 1e3:.3f} mm of the target lies off the robot's axes (tolerance {tolerance_m * 1e3:.3f} mm)")
        for i in outside:
            why.append(f"axis {i} would go to {q[i] * 1e3:.3f} mm, outside its limits [{lo[i] * 1e3:.3f}, {hi[i] * 1e3:.3f}] mm")
        return Reach(q, r, not why, "; ".join(why))


@dataclass(frozen=True)
class Reach:
    #: axis positions [m]
    q_m: np.ndarray
    #: distance from the target to the nearest reachable tip [m]
    residual_m: float
    reachable: bool
    #: why not, when not
    why: str


def rigid_transform_error(t) -> str:
    """Why a 4x4 matrix is not a rigid transform ('' when it is): finite entries,
    last row 0 0 0 1, rotation orthonormal with determinant +1."""
    m = np.asarray(t, dtype=float)
    if m.shape != (4, 4):
        return f"shape {m.shape}, a transform is 4x4"
    if not np.all(np.isfinite(m)):
        return "non-finite entries"
    if not np.allclose(m[3], [0.0, 0.0, 0.0, 1.0], atol=ROTATION_TOLERANCE):
        return f"last row {m[3].tolist()}, must be 0 0 0 1"
    r = m[:3, :3]
    if np.max(np.abs(r.T @ r - np.eye(3))) > ROTATION_TOLERANCE:
        return "rotation part is not orthonormal"
    if abs(np.linalg.det(r) - 1.0) > ROTATION_TOLERANCE:
        return f"rotation determinant {np.linalg.det(r):.6f}, must be +1 (a reflection is not a rotation)"
    return ""


def scanner_to_robot_m(calibration_mm, point_ras_mm) -> np.ndarray:
    """A scanner (RAS) point [mm] in the robot frame [m], with the robot→scanner calibration."""
    m = np.asarray(calibration_mm, dtype=float)
    p = np.append(np.asarray(point_ras_mm, dtype=float), 1.0)
    return (np.linalg.solve(m, p)[:3]) * 1e-3


def robot_to_scanner_mm(calibration_mm, point_robot_m) -> np.ndarray:
    """A robot-frame point [m] in scanner (RAS) coordinates [mm]."""
    m = np.asarray(calibration_mm, dtype=float)
    return (m @ np.append(np.asarray(point_robot_m, dtype=float) * 1e3, 1.0))[:3]
