"""Metric scale, gravity and accelerometer bias from the IMU: linear visual-inertial alignment.

For three posed frames t1 < t2 < t3 (gaps d1, d2), the map positions p (unknown scale s) and the
preintegrated accelerometer (alpha, beta, rotated by the visual rotations) satisfy, with the
velocities eliminated,

    s [(p3 - p2)/d2 - (p2 - p1)/d1] - g (d1 + d2)/2 + J b = R1 beta12 - R1 alpha12/d1 + R2 alpha23/d2

which is linear in (s, g, b); many triplets give a least-squares solution, then |g| is fixed to
9.81 m/s² and the rest re-solved. The camera rotations come from SLAM; the IMU shares the
camera's clock.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation, Slerp

from slam.uncertainty import jackknife_sigma
from umi2robot.trajectory import runs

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
    the first sample (trapezoid), and their (3, 3) Jacobians for a constant bias added to f."""
    M = (R_ref_imu[0].inv() * R_ref_imu).as_matrix()  # (n, 3, 3): sample frame → first frame
    dt = np.diff(t)[:, None, None]
    # integrate [M f | M] together: column 0 is the force, columns 1..3 the unit biases
    a = np.concatenate([np.einsum("nij,nj->ni", M, f)[:, :, None], M], axis=2)
    v = np.concatenate([np.zeros((1, 3, 4)), np.cumsum(0.5 * (a[1:] + a[:-1]) * dt, axis=0)])
    p = np.cumsum(0.5 * (v[1:] + v[:-1]) * dt, axis=0)[-1] if len(t) > 1 else np.zeros((3, 4))
    return p[:, 0], v[-1, :, 0], p[:, 1:], v[-1, :, 1:]


def align_imu(t_cam: np.ndarray, T_map_cam: np.ndarray, imu: np.ndarray, T_cam_imu: np.ndarray,
              step: int = 15, stride: int = 3, blocks: int = 8) -> InertialAlignment | None:
    """imu: (M, 7) t, acc xyz, gyro xyz on the camera's clock; triplets of posed frames `step` apart.
    None without enough posed motion."""
    ok = np.isfinite(T_map_cam).all(axis=(1, 2))
    if ok.sum() < 3 * step or imu is None or len(imu) < 10:
        return None
    R_cam_imu = Rotation.from_matrix(T_cam_imu[:3, :3])
    lever = T_cam_imu[:3, 3]  # metres: the IMU sits off the camera centre
    posed = np.flatnonzero(ok)
    R_map_cam = Slerp(t_cam[posed], Rotation.from_matrix(T_map_cam[posed, :3, :3]))
    t_imu, f = imu[:, 0], imu[:, 1:4]
    rows, rhs = [], []
    for i in range(0, len(t_cam) - 2 * step, stride):
        k1, k2, k3 = i, i + step, i + 2 * step
        if not ok[k1:k3 + 1].all() or t_cam[k1] < t_imu[0] or t_cam[k3] > t_imu[-1]:
            continue
        (t1, t2, t3) = t_cam[[k1, k2, k3]]
        d1, d2 = t2 - t1, t3 - t2
        terms = []
        for a, b in ((t1, t2), (t2, t3)):
            sel = slice(np.searchsorted(t_imu, a, "right"), np.searchsorted(t_imu, b, "left"))  # a < t < b
            ts = np.concatenate([[a], t_imu[sel], [b]])
            ends = np.stack([np.interp([a, b], t_imu, f[:, j]) for j in range(3)], axis=1)
            R_imu = R_map_cam(ts) * R_cam_imu
            alpha, beta, J_alpha, J_beta = _preintegrate(ts, R_imu, np.vstack([ends[:1], f[sel], ends[1:]]))
            terms.append((R_imu[0].as_matrix(), alpha, beta, J_alpha, J_beta))
        (R1, a12, b12, Ja12, Jb12), (R2, a23, _, Ja23, _) = terms
        p1, p2, p3 = T_map_cam[[k1, k2, k3], :3, 3]
        Rc = T_map_cam[[k1, k2, k3], :3, :3]
        lever_term = (Rc[2] @ lever - Rc[1] @ lever) / d2 - (Rc[1] @ lever - Rc[0] @ lever) / d1
        # measured f = true + bias, so the true-force integrals are (alpha, beta) - J b
        J_bias = R1 @ Jb12 - R1 @ Ja12 / d1 + R2 @ Ja23 / d2
        rows.append(np.column_stack([(p3 - p2) / d2 - (p2 - p1) / d1, -np.eye(3) * (d1 + d2) / 2, J_bias]))
        rhs.append(R1 @ b12 - R1 @ a12 / d1 + R2 @ a23 / d2 - lever_term)
    if len(rows) < 10:
        return None
    A, y = np.vstack(rows), np.concatenate(rhs)
    scale, g, bias = _solve(A, y)
    # Overlapping triplets share their IMU samples and a bias that walks: the rows are correlated in
    # time, and a least-squares covariance over them as if independent was 8x too small (0.15 % where
    # the scale was 1.2 % off). A delete-a-block jackknife over `blocks` stretches of the recording.
    triplets = np.arange(len(rows))
    spread = jackknife_sigma([_solve(*_rows(A, y, np.setdiff1d(triplets, b)))[0] for b in np.array_split(triplets, blocks)])
    return InertialAlignment(scale, g, bias, spread / abs(scale), len(rows))


def _rows(A: np.ndarray, y: np.ndarray, triplets: np.ndarray):
    """The equations (3 rows each) of the given triplets."""
    index = (3 * triplets[:, None] + np.arange(3)).ravel()
    return A[index], y[index]


def _solve(A: np.ndarray, y: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
    """(scale, gravity, bias) by least squares, then |g| fixed to 9.81 and scale and bias re-solved."""
    x, *_ = np.linalg.lstsq(A, y, rcond=None)
    g = x[1:4] / np.linalg.norm(x[1:4]) * GRAVITY
    x2, *_ = np.linalg.lstsq(A[:, [0, 4, 5, 6]], y - A[:, 1:4] @ g, rcond=None)
    return float(x2[0]), g, x2[1:4]


def gyro_rotations(t: np.ndarray, rate: np.ndarray) -> Rotation:
    """The rotations (first sample's frame ← each sample's) from angular rates (N, 3) at times t,
    integrated by the trapezoid rule."""
    steps = Rotation.from_rotvec(0.5 * (rate[1:] + rate[:-1]) * np.diff(t)[:, None])
    out = [Rotation.identity()]
    for step in steps:
        out.append(out[-1] * step)
    return Rotation.concatenate(out)


def bridge_gaps(t: np.ndarray, T_world_cam: np.ndarray, imu: np.ndarray, T_cam_imu: np.ndarray,
                gravity_world: np.ndarray, accel_bias: np.ndarray, max_frames: int) -> tuple[np.ndarray, np.ndarray]:
    """Poses for the unposed frames of gaps up to `max_frames` long between two posed frames, from
    the IMU: the gyro's rotation and the accelerometer's motion from the pose before the gap, each
    corrected linearly in time so that it lands on the pose after it (which cancels the unknown
    starting velocity and most of the bias drift). Returns (poses with the gaps filled, bridged mask).
    imu: (M, 7) on the camera's clock; gravity_world and accel_bias from the visual-inertial fit."""
    out, bridged = T_world_cam.copy(), np.zeros(len(t), bool)
    posed = np.isfinite(T_world_cam).all(axis=(1, 2))
    R_ci, lever = T_cam_imu[:3, :3], T_cam_imu[:3, 3]
    t_imu = imu[:, 0]
    for a, b in runs(~posed):
        if b - a > max_frames or a == 0 or b == len(t) or t[a - 1] < t_imu[0] or t[b] > t_imu[-1]:
            continue
        t0, t1 = t[a - 1], t[b]
        inner = (t_imu > t0) & (t_imu < t1)
        ts = np.concatenate([[t0], t_imu[inner], [t1]])
        samples = np.column_stack([np.interp(ts, t_imu, imu[:, j]) for j in range(1, 7)])
        force, rate = samples[:, :3] - accel_bias, samples[:, 3:]
        # the gyro's rotation from the pose before, its end error spread evenly over the gap
        integrated = Rotation.from_matrix(T_world_cam[a - 1, :3, :3] @ R_ci) * gyro_rotations(ts, rate)
        miss = (integrated[-1].inv() * Rotation.from_matrix(T_world_cam[b, :3, :3] @ R_ci)).as_rotvec()
        s = (ts - t0) / (t1 - t0)
        R_wi = integrated * Rotation.from_rotvec(s[:, None] * miss)
        # the IMU's position: twice-integrated acceleration from rest, then the straight line that
        # makes it meet the posed IMU positions at both ends
        accel = R_wi.apply(force) + gravity_world
        dt = np.diff(ts)[:, None]
        velocity = np.vstack([np.zeros(3), np.cumsum(0.5 * (accel[1:] + accel[:-1]) * dt, axis=0)])
        drift = np.vstack([np.zeros(3), np.cumsum(0.5 * (velocity[1:] + velocity[:-1]) * dt, axis=0)])
        ends = [T_world_cam[k, :3, 3] + T_world_cam[k, :3, :3] @ lever for k in (a - 1, b)]
        p_imu = ends[0] + s[:, None] * (ends[1] - ends[0]) + drift - s[:, None] * drift[-1]
        for k in range(a, b):
            rot = Slerp(ts, R_wi)([t[k]])[0].as_matrix() @ R_ci.T
            out[k, :3, :3] = rot
            out[k, :3, 3] = np.array([np.interp(t[k], ts, p_imu[:, j]) for j in range(3)]) - rot @ lever
            out[k, 3] = [0, 0, 0, 1]
        bridged[a:b] = True
    return out, bridged


def attitude_residual(t: np.ndarray, R_world_cam: np.ndarray, imu: np.ndarray, R_cam_imu: np.ndarray,
                      iterations: int = 5) -> np.ndarray:
    """(N,) rad: how far each posed frame's rotation is from the gyro's. The visual rotations times
    the gyro's integrated rotation (inverse) should be one constant rotation, drifting linearly with
    the gyro's bias; a robust line through their rotation vectors leaves each frame's own rotation
    error. A view that posed a frame wrongly turns it by a degree where the gyro says nothing
    happened. NaN where a frame has no pose or lies outside the IMU's recording."""
    out = np.full(len(t), np.nan)
    posed = np.isfinite(R_world_cam).all(axis=(1, 2)) & (t > imu[0, 0]) & (t < imu[-1, 0])
    if posed.sum() < 10:
        return out
    gyro = Slerp(imu[:, 0], gyro_rotations(imu[:, 0], imu[:, 4:7]))(t[posed])
    constant = Rotation.from_matrix(R_world_cam[posed] @ R_cam_imu) * gyro.inv()
    v = (constant[0].inv() * constant).as_rotvec()
    X = np.column_stack([np.ones(posed.sum()), t[posed] - t[posed][0]])
    # reweighted from a start the wrong frames cannot bend (the median, no drift)
    residual = np.linalg.norm(v - np.median(v, axis=0), axis=1)
    weights = 1 / np.maximum(residual / (3 * 1.4826 * np.median(residual) + 1e-9), 1)
    for _ in range(iterations):
        coefficients = np.linalg.lstsq(X * weights[:, None], v * weights[:, None], rcond=None)[0]
        residual = np.linalg.norm(v - X @ coefficients, axis=1)
        weights = 1 / np.maximum(residual / (3 * 1.4826 * np.median(residual) + 1e-9), 1)
    out[posed] = residual
    return out
