"""How well a frame's pose is known, from the evidence that posed it.

A PnP pose's covariance is the inverse of the Gauss-Newton information of its inlier reprojections,
scaled by their own residual variance (J^T J)^-1 sigma^2, taken in the map frame on a perturbation
that reads directly as a rotation about the camera centre and a move of the centre. It becomes a
TCP position uncertainty in the world frame through the similarity (scale, rotation) and the lever
arm to the tool point, plus the world frame's own scale uncertainty, which moves every point in
proportion to its distance from the world origin (the tag, or the first pose).

PnP takes the map points as exact, so the map's own error is added: each point's triangulation
covariance from the rays that made it, and a frame is taken to move with the points it sees (their
errors are correlated: a map bends, it does not jitter), so its map term is the mean, weighted as
PnP weighs them (1/depth^2), of those points' error across the frame's line of sight, as a shift
and as a turn over their median depth. Wrong
intrinsics bend the whole map alike and show in neither term: slam.events' calibration checks are
for those.
"""

from __future__ import annotations

import numpy as np

from umi2robot.fisheye import Fisheye
from umi2robot.geometry import skew


def jackknife_sigma(leave_one_out: list[float]) -> float:
    """Delete-one-block jackknife standard error from the estimates each made without one block."""
    x = np.asarray(leave_one_out, float)
    return float(np.sqrt((len(x) - 1) / len(x) * np.sum((x - x.mean()) ** 2))) if len(x) > 1 else float("inf")


def _project(camera: Fisheye, R_map_cam: np.ndarray, centre: np.ndarray, points: np.ndarray) -> np.ndarray:
    return camera.project((points - centre) @ R_map_cam)  # rows: R_map_cam^T (X - c)


def pnp_covariance(camera: Fisheye, T_map_cam: np.ndarray, points3d: np.ndarray, points2d: np.ndarray,
                   point_covariances: np.ndarray | None = None, min_sigma_px: float = 0.3) -> np.ndarray:
    """(6, 6) covariance of (rotation about the centre as a map-frame rotation vector, centre in map
    units) from a pose's inlier correspondences. The residual sigma is measured (at least
    `min_sigma_px`: KLT noise does not vanish because a fit is good). With the points' own (K, 3, 3)
    covariances, the map's error (map_term) is added to the centre's."""
    from scipy.spatial.transform import Rotation

    R, c = T_map_cam[:3, :3], T_map_cam[:3, 3]
    base = _project(camera, R, c, points3d)
    residual = (base - points2d).ravel()
    depth = float(np.median(np.linalg.norm(points3d - c, axis=1)))
    steps = np.r_[np.full(3, 1e-6), np.full(3, 1e-6 * depth)]
    J = np.empty((len(residual), 6))
    for k in range(6):
        d = np.zeros(6)
        d[k] = steps[k]
        R_k = Rotation.from_rotvec(d[:3]).as_matrix() @ R
        J[:, k] = ((_project(camera, R_k, c + d[3:], points3d) - base).ravel()) / steps[k]
    finite = np.isfinite(J).all(axis=1) & np.isfinite(residual)  # a point the lens model cannot take: left out
    J, residual = J[finite], residual[finite]
    if len(residual) < 12:
        return np.full((6, 6), np.nan)
    dof = max(len(residual) - 6, 1)
    sigma2 = max(float(residual @ residual) / dof, min_sigma_px ** 2)
    try:
        cov = sigma2 * np.linalg.pinv(J.T @ J)
    except np.linalg.LinAlgError:
        return np.full((6, 6), np.nan)
    if point_covariances is not None:
        # the points' error moves the frame with them: shifted by it, or turned by it over their depth
        # (a map bends as well as shifts; which one is not known, so both)
        moved = map_term(points3d, point_covariances, c)
        cov[3:, 3:] += np.eye(3) * moved ** 2 / 3
        cov[:3, :3] += np.eye(3) * (moved / depth) ** 2 / 3
    return cov


def tcp_position_sigma(cov_map: np.ndarray, T_world_cam: np.ndarray, p_cam_tcp: np.ndarray, scale: float,
                       R_world_map: np.ndarray, scale_uncertainty: float, world: np.ndarray | None = None) -> np.ndarray:
    """(N,) RMS 3-D TCP position error (m, 1 sigma) per frame; NaN where a frame has no covariance.
    cov_map: (N, 6, 6) from pnp_covariance; T_world_cam: the metric poses; scale, R_world_map: the
    world ← map similarity; scale_uncertainty: relative, 1 sigma, for a frame about the origin;
    world: (N,) the world frame's own per-frame sigma (world_frame_sigma), which replaces it."""
    sigma = np.full(len(T_world_cam), np.nan)
    for k in np.flatnonzero(np.isfinite(cov_map).all(axis=(1, 2)) & np.isfinite(T_world_cam).all(axis=(1, 2))):
        lever = T_world_cam[k, :3, :3] @ p_cam_tcp
        J = np.hstack([-skew(lever) @ R_world_map, scale * R_world_map])
        tcp = T_world_cam[k, :3, 3] + lever
        frame = world[k] if world is not None else scale_uncertainty * np.linalg.norm(tcp)
        sigma[k] = np.sqrt(np.trace(J @ cov_map[k] @ J.T) + frame ** 2)
    return sigma


def point_covariances(reconstruction, focal_px: float, sigma_px: float) -> dict[int, np.ndarray]:
    """point3D id → (3, 3) map-frame covariance of its triangulation: the information of each ray that
    observes it, (f / depth)^2 across the ray, over sigma_px^2."""
    centres = {i: image.projection_center() for i, image in reconstruction.images.items() if image.has_pose}
    out = {}
    for pid, point in reconstruction.points3D.items():
        info = np.zeros((3, 3))
        for element in point.track.elements:
            centre = centres.get(element.image_id)
            if centre is None:
                continue
            ray = point.xyz - centre
            depth2 = float(ray @ ray)
            info += (np.eye(3) - np.outer(ray, ray) / depth2) * (focal_px ** 2 / depth2)
        out[pid] = sigma_px ** 2 * np.linalg.pinv(info)
    return out


def map_term(points3d: np.ndarray, covariances: np.ndarray, centre: np.ndarray) -> float:
    """RMS error (map units) the map itself puts into a frame's position: its points' errors across
    its lines of sight, as PnP weighs them (1/depth^2), taken to move the frame together."""
    rays = points3d - centre
    depth2 = np.einsum("ni,ni->n", rays, rays)
    along = np.einsum("ni,nij,nj->n", rays, covariances, rays) / depth2
    across = np.trace(covariances, axis1=1, axis2=2) - along
    w = 1 / depth2
    return float(np.sqrt(np.sum(w * across) / np.sum(w)))


def well_posed(covariance: np.ndarray, factor: float = 4.0) -> np.ndarray:
    """(N,) frames whose centre is known within `factor` x the camera's median (map units, so usable
    before the map has a scale): what a fit over the whole trajectory, like the IMU's, should use."""
    spread = np.sqrt(np.trace(covariance[:, 3:, 3:], axis1=1, axis2=2))
    finite = np.isfinite(spread)
    if not finite.any():
        return finite
    return finite & (spread <= factor * np.median(spread[finite]))


def world_frame_sigma(T_map_cam: np.ndarray, p_cam_tcp: np.ndarray, similarity: tuple, leave_one_out: list) -> np.ndarray:
    """(N,) m, 1 sigma: how far each frame's TCP moves when the world frame is fitted without one
    stretch of the world tag's views (a jackknife over the whole similarity: scale, rotation and
    origin, so the error grows away from the tag as a wrong frame's does)."""
    def tcp(s, R, t):
        return s * T_map_cam[:, :3, 3] @ R.T + t + np.einsum("ij,njk,k->ni", R, T_map_cam[:, :3, :3], p_cam_tcp)

    moved = np.array([tcp(*fit) for fit in leave_one_out])  # (blocks, N, 3)
    n = len(moved)
    spread = moved - moved.mean(axis=0)
    return np.sqrt((n - 1) / n * np.sum(spread ** 2, axis=(0, 2)))
