"""Metric scale and the world frame from the table tag: its corners triangulated in the map.

Every frame that sees the world tag contributes one ray per corner; the four corners are
triangulated in the map frame (robustly, over all those views) and the similarity that takes them
onto the tag's known 160 mm square gives scale, rotation and origin at once.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from slam.tags import tag_object_points
from umi2robot.fisheye import Fisheye
from umi2robot.geometry import umeyama


@dataclass
class WorldAlignment:
    scale: float
    R: np.ndarray  # world ← map rotation
    t: np.ndarray
    views: int  # frames whose tag detection was used
    corner_residual: float  # m, RMS distance of the fitted corners to the tag square
    scale_uncertainty: float  # relative (1 sigma), from the corner residual


def triangulate_rays(origins: np.ndarray, directions: np.ndarray) -> np.ndarray:
    """Least-squares point closest to rays (N, 3) + unit directions (N, 3)."""
    A = np.zeros((3, 3))
    b = np.zeros(3)
    for o, d in zip(origins, directions):
        P = np.eye(3) - np.outer(d, d)
        A += P
        b += P @ o
    return np.linalg.solve(A, b)


def _robust_corner(origins, directions, iterations: int = 3, max_angle: float = np.deg2rad(0.5)):
    keep = np.ones(len(origins), bool)
    point = triangulate_rays(origins, directions)
    for _ in range(iterations):
        to_point = point - origins
        to_point /= np.linalg.norm(to_point, axis=1, keepdims=True)
        angle = np.arccos(np.clip(np.sum(to_point * directions, axis=1), -1, 1))
        keep = angle < max(max_angle, 3 * np.median(angle))
        if keep.sum() < 3:
            break
        point = triangulate_rays(origins[keep], directions[keep])
    return point, int(keep.sum())


def align_to_tag(T_map_cam: np.ndarray, detections: dict[int, np.ndarray], camera: Fisheye, tag_size: float,
                 min_views: int = 5) -> WorldAlignment | None:
    """detections: frame → (4, 2) corner pixels of the world tag. None when too few posed views."""
    frames = [f for f in detections if np.isfinite(T_map_cam[f]).all()]
    if len(frames) < min_views:
        return None
    corners_map = []
    used = len(frames)
    for c in range(4):
        rays_cam = camera.unproject(np.array([detections[f][c] for f in frames]))
        R = T_map_cam[frames, :3, :3]
        origins = T_map_cam[frames, :3, 3]
        directions = np.einsum("nij,nj->ni", R, rays_cam)
        point, inliers = _robust_corner(origins, directions)
        corners_map.append(point)
        used = min(used, inliers)
    corners_map = np.array(corners_map)
    target = tag_object_points(tag_size)
    s, R, t = umeyama(corners_map, target, with_scale=True)
    residual = float(np.sqrt(np.mean(np.sum((s * corners_map @ R.T + t - target) ** 2, axis=1))))
    return WorldAlignment(s, R, t, used, residual, residual / (tag_size / np.sqrt(2)))
