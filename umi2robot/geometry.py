"""Poses as 7-vectors `xyz + quaternion (x, y, z, w)` and 4x4 matrices, and TUM trajectory files.

`T_a_b` is the pose of frame b in frame a; `T_a_c = T_a_b @ T_b_c`.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation


def pose7_to_matrix(pose: np.ndarray) -> np.ndarray:
    """(..., 7) xyz + qxyzw → (..., 4, 4)."""
    pose = np.asarray(pose, dtype=float)
    out = np.zeros((*pose.shape[:-1], 4, 4))
    out[..., :3, :3] = Rotation.from_quat(pose[..., 3:].reshape(-1, 4)).as_matrix().reshape(*pose.shape[:-1], 3, 3)
    out[..., :3, 3] = pose[..., :3]
    out[..., 3, 3] = 1.0
    return out


def matrix_to_pose7(T: np.ndarray) -> np.ndarray:
    """(..., 4, 4) → (..., 7) with qw ≥ 0 (one sign per rotation)."""
    T = np.asarray(T, dtype=float)
    quat = Rotation.from_matrix(T[..., :3, :3].reshape(-1, 3, 3)).as_quat().reshape(*T.shape[:-2], 4)
    quat = np.where(quat[..., 3:4] < 0, -quat, quat)
    return np.concatenate([T[..., :3, 3], quat], axis=-1)


def continuous_pose7(T: np.ndarray) -> np.ndarray:
    """(N, 4, 4) → (N, 7) for a time series: each quaternion in the hemisphere of the one before, the
    first with qw ≥ 0. matrix_to_pose7's qw ≥ 0 jumps by |Δq| ≈ 2 where qw crosses 0, which a learned
    policy would see as a discontinuity; q and -q are the same rotation."""
    pose = matrix_to_pose7(T)
    q = pose[:, 3:]
    flips = np.concatenate([[False], np.einsum("ij,ij->i", q[1:], q[:-1]) < 0])
    pose[:, 3:] *= np.where(np.logical_xor.accumulate(flips), -1.0, 1.0)[:, None]
    return pose


def invert(T: np.ndarray) -> np.ndarray:
    """Inverse of rigid transforms (..., 4, 4)."""
    out = np.zeros_like(T)
    R_t = np.swapaxes(T[..., :3, :3], -1, -2)
    out[..., :3, :3] = R_t
    out[..., :3, 3] = -(R_t @ T[..., :3, 3:4])[..., 0]
    out[..., 3, 3] = 1.0
    return out


def rotation_angle(R: np.ndarray) -> np.ndarray:
    """Angle (rad) of rotation matrices (..., 3, 3)."""
    cos = (np.trace(R, axis1=-2, axis2=-1) - 1.0) / 2.0
    return np.arccos(np.clip(cos, -1.0, 1.0))


def write_tum(path: str | Path, t: np.ndarray, poses: np.ndarray) -> None:
    """TUM file: one `t tx ty tz qx qy qz qw` line per pose (poses as (N, 7) or (N, 4, 4))."""
    poses = np.asarray(poses)
    if poses.ndim == 3:
        poses = matrix_to_pose7(poses)
    rows = np.column_stack([np.asarray(t, dtype=float), poses])
    np.savetxt(path, rows, fmt="%.9f", header="t tx ty tz qx qy qz qw")


QUATERNION_NORM_TOLERANCE = 1e-3  # a TUM quaternion further from unit norm is an error, not rounding


def read_tum(path: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """→ (t (N,), poses (N, 7)), quaternions unit. Raises ValueError naming the file, and the line,
    for what is not a trajectory: a row that is not 8 numbers, NaN or inf, a quaternion whose norm
    is off 1 by more than 1e-3 (zero included), time that does not increase."""
    try:
        text = Path(path).read_text()
    except (OSError, UnicodeDecodeError) as e:
        raise ValueError(f"{path}: not a readable TUM trajectory ({e})") from None
    rows, lines = [], []
    for number, line in enumerate(text.splitlines(), 1):
        line = line.split("#", 1)[0].strip()
        if not line:
            continue
        fields = line.replace(",", " ").split()
        if len(fields) != 8:
            raise ValueError(f"{path} line {number}: a TUM row has 8 numbers (t tx ty tz qx qy qz qw), found {len(fields)}")
        try:
            rows.append([float(x) for x in fields])
        except ValueError:
            raise ValueError(f"{path} line {number}: not a number in {line[:80]!r}") from None
        lines.append(number)
    if not rows:  # a valid trajectory with no poses (e.g. a gripper lost throughout)
        return np.zeros(0), np.zeros((0, 7))
    rows = np.array(rows)
    bad = ~np.isfinite(rows).all(axis=1)
    if bad.any():
        raise ValueError(f"{path} line {lines[int(np.argmax(bad))]}: NaN or inf in a pose (leave a lost frame out instead)")
    norm = np.linalg.norm(rows[:, 4:], axis=1)
    off = np.abs(norm - 1) > QUATERNION_NORM_TOLERANCE
    if off.any():
        k = int(np.argmax(off))
        raise ValueError(f"{path} line {lines[k]}: quaternion norm {norm[k]:.4g}, not a rotation (unit within "
                         f"{QUATERNION_NORM_TOLERANCE:g})")
    back = np.diff(rows[:, 0]) <= 0
    if back.any():
        raise ValueError(f"{path} line {lines[int(np.argmax(back)) + 1]}: time {rows[int(np.argmax(back)) + 1, 0]!r} "
                         "does not increase")
    rows[:, 4:] /= norm[:, None]  # rounding only, at most 1e-3
    return rows[:, 0], rows[:, 1:]


def umeyama(src: np.ndarray, dst: np.ndarray, with_scale: bool = True) -> tuple[float, np.ndarray, np.ndarray]:
    """Least-squares similarity dst ≈ s R src + t (Umeyama 1991) for (N, 3) point sets → (s, R, t)."""
    src, dst = np.asarray(src, float), np.asarray(dst, float)
    mu_s, mu_d = src.mean(axis=0), dst.mean(axis=0)
    xs, xd = src - mu_s, dst - mu_d
    cov = xd.T @ xs / len(src)
    U, D, Vt = np.linalg.svd(cov)
    S = np.eye(3)
    if np.linalg.det(U) * np.linalg.det(Vt) < 0:
        S[2, 2] = -1
    R = U @ S @ Vt
    var = (xs**2).sum() / len(src)
    s = float(np.trace(np.diag(D) @ S) / var) if with_scale else 1.0
    return s, R, mu_d - s * R @ mu_s


def apply_similarity(s: float, R: np.ndarray, t: np.ndarray, poses: np.ndarray) -> np.ndarray:
    """Map rigid poses (N, 4, 4) through x → s R x + t: rotations rotate, positions scale."""
    out = poses.copy()
    out[:, :3, :3] = R @ poses[:, :3, :3]
    out[:, :3, 3] = s * poses[:, :3, 3] @ R.T + t
    return out


def skew(v: np.ndarray) -> np.ndarray:
    """The cross-product matrix: skew(a) @ b == np.cross(a, b)."""
    x, y, z = v
    return np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])
