"""Metric scale, gravity and accelerometer bias from the IMU: linear visual-inertial alignment.

For three camera times t1 < t2 < t3 a step Δ apart, the map positions p (unknown scale s) and the
preintegrated accelerometer (alpha, beta, rotated by the visual rotations) satisfy, with the
velocity eliminated,

    s [(p3 - p2) - (p2 - p1)] - g Δ² + J b = R1 beta12 Δ + R2 alpha23 - R1 alpha12

which is linear in (s, g, b); many triplets give a least-squares solution, then |g| is fixed to
9.81 m/s² and the rest re-solved. The camera rotations come from SLAM; the IMU shares the
camera's clock.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation, Slerp

GRAVITY = 9.81


@dataclass
class InertialAlignment:
    scale: float  # metres per map unit
    gravity_map: np.ndarray  # gravity in the map frame (m/s^2)
    accel_bias: np.ndarray  # m/s^2, IMU frame
    scale_uncertainty: float  # relative (1 sigma)
    triplets: int


def _preintegrate(t: np.ndarray, R_ref_imu: Rotation, f: np.ndarray):
    """alpha, beta of specific force f (in the IMU frame) over samples t, expressed in the frame of
    the first sample (trapezoid)."""
    R0 = R_ref_imu[0].inv()
    a = (R0 * R_ref_imu).apply(f)
    dt = np.diff(t)
    v = np.concatenate([[np.zeros(3)], np.cumsum(0.5 * (a[1:] + a[:-1]) * dt[:, None], axis=0)])
    p = np.concatenate([[np.zeros(3)], np.cumsum(0.5 * (v[1:] + v[:-1]) * dt[:, None], axis=0)])
    return p[-1], v[-1]


def align_imu(t_cam: np.ndarray, T_map_cam: np.ndarray, imu: np.ndarray, T_cam_imu: np.ndarray,
              step: float = 0.5, stride: float = 0.1) -> InertialAlignment | None:
    """imu: (M, 7) t, acc xyz, gyro xyz on the camera's clock. None without enough posed motion."""
    ok = np.isfinite(T_map_cam).all(axis=(1, 2))
    if ok.sum() < 10 or imu is None or len(imu) < 10:
        return None
    tc, T = t_cam[ok], T_map_cam[ok]
    R_map_cam = Slerp(tc, Rotation.from_matrix(T[:, :3, :3]))
    R_cam_imu = Rotation.from_matrix(T_cam_imu[:3, :3])
    positions = T[:, :3, 3]
    rows, rhs = [], []
    t_imu, f = imu[:, 0], imu[:, 1:4]
    starts = np.arange(tc[0], tc[-1] - 2 * step, stride)
    for t1 in starts:
        t2, t3 = t1 + step, t1 + 2 * step
        # only where the camera was posed continuously (no long gaps)
        inside = (tc >= t1 - 0.05) & (tc <= t3 + 0.05)
        if inside.sum() < 2 * step * 25:
            continue
        p1, p2, p3 = (np.array([np.interp(tq, tc, positions[:, i]) for i in range(3)]) for tq in (t1, t2, t3))
        terms = []
        for a, b in ((t1, t2), (t2, t3)):
            sel = (t_imu >= a) & (t_imu <= b)
            ts = np.concatenate([[a], t_imu[sel], [b]])
            ends = np.array([[np.interp(te, t_imu, f[:, i]) for i in range(3)] for te in (a, b)])
            fs = np.vstack([ends[:1], f[sel], ends[1:]])
            R_imu = R_map_cam(np.clip(ts, tc[0], tc[-1])) * R_cam_imu
            alpha, beta = _preintegrate(ts, R_imu, fs)
            jac = [_preintegrate(ts, R_imu, np.tile(e, (len(ts), 1))) for e in np.eye(3)]
            R_start = (R_map_cam([np.clip(a, tc[0], tc[-1])]) * R_cam_imu)[0].as_matrix()
            terms.append((R_start, alpha, beta, np.array([j[0] for j in jac]).T, np.array([j[1] for j in jac]).T))
        (R1, a12, b12, Ja12, Jb12), (R2, a23, _, Ja23, _) = terms
        # measured f = true + bias: the true-force integrals are alpha - J b
        lhs_s = (p3 - p2) - (p2 - p1)
        J_bias = R1 @ Jb12 * step + R2 @ Ja23 - R1 @ Ja12
        rows.append(np.column_stack([lhs_s, -np.eye(3) * step**2, J_bias]))
        rhs.append(R1 @ b12 * step + R2 @ a23 - R1 @ a12)
    if len(rows) < 10:
        return None
    A, y = np.vstack(rows), np.concatenate(rhs)
    x, *_ = np.linalg.lstsq(A, y, rcond=None)
    g = x[1:4] / np.linalg.norm(x[1:4]) * GRAVITY  # fix |g|, re-solve scale and bias
    A2 = A[:, [0, 4, 5, 6]]
    y2 = y - A[:, 1:4] @ g
    x2, *_ = np.linalg.lstsq(A2, y2, rcond=None)
    sigma2 = float(np.sum((A2 @ x2 - y2) ** 2) / max(1, len(y2) - 4))
    cov = sigma2 * np.linalg.inv(A2.T @ A2)
    return InertialAlignment(float(x2[0]), g, x2[1:4], float(np.sqrt(cov[0, 0]) / abs(x2[0])), len(rows))
