"""Metric scale and the world frame from the table tag: its corners triangulated in the map.

Every frame of either camera that sees the world tag contributes one ray per corner; the four
corners are triangulated in the map frame (robustly, over all those views) and the similarity that
takes them onto the tag's known 160 mm square gives scale, rotation and origin at once. Without a
tag, the IMU's scale and gravity give a gravity-aligned frame at the first pose.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from slam.tags import tag_object_points
from slam.uncertainty import jackknife_sigma
from umi2robot.fisheye import Fisheye
from umi2robot.geometry import umeyama


@dataclass
class WorldAlignment:
    scale: float
    R: np.ndarray  # world ← map rotation
    t: np.ndarray
    views: int  # frames whose tag detection was used
    corner_residual: float  # m, RMS distance of the fitted corners to the tag square
    scale_uncertainty: float  # relative (1 sigma): a jackknife over stretches of views (or the corner residual)
    leave_one_out: list = field(default_factory=list)  # the (s, R, t) fitted without each stretch of views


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


def align_to_tag(views: list[tuple[np.ndarray, dict[int, np.ndarray], Fisheye]], tag_size: float,
                 min_views: int = 5, blocks: int = 8) -> WorldAlignment | None:
    """views: per camera in one map, (T_map_cam (N, 4, 4), frame → (4, 2) world-tag corner pixels,
    its camera model). All cameras' rays meet in the same four corners. None when too few posed views."""
    origins, directions = [], [[] for _ in range(4)]  # per camera: ray origins, and per corner the directions
    for T_map_cam, detections, camera in views:
        frames = [f for f in detections if np.isfinite(T_map_cam[f]).all()]
        if not frames:
            continue
        origins.append(T_map_cam[frames, :3, 3])
        for c in range(4):
            rays_cam = camera.unproject(np.array([detections[f][c] for f in frames]))
            directions[c].append(np.einsum("nij,nj->ni", T_map_cam[frames, :3, :3], rays_cam))
    used = sum(len(o) for o in origins)
    if used < min_views:
        return None
    origins = np.concatenate(origins)
    directions = [np.concatenate(d) for d in directions]
    target = tag_object_points(tag_size)

    def fit(views: np.ndarray):
        corners, kept = zip(*(_robust_corner(origins[views], d[views]) for d in directions))
        s, R, t = umeyama(np.array(corners), target, with_scale=True)
        return s, R, t, np.array(corners), min(kept)

    s, R, t, corners_map, used = fit(np.arange(len(origins)))
    residual = float(np.sqrt(np.mean(np.sum((s * corners_map @ R.T + t - target) ** 2, axis=1))))
    # the views' errors are correlated in time (one stretch of the map, one viewpoint), so the
    # scale's uncertainty is a delete-a-block jackknife over `blocks` stretches of views, not the
    # corner residual alone (which four corners fitted to a square cannot show)
    # (with fewer than 2 views a block, or a block the rest cannot do without, the residual's alone)
    every = np.arange(len(origins))
    spread, rest = 0.0, []
    if len(every) >= 2 * blocks:
        with np.errstate(all="ignore"):
            rest = [_fit_without(fit, every, block) for block in np.array_split(every, blocks)]
        if all(r is not None for r in rest):
            spread = jackknife_sigma([r[0] for r in rest])
        else:
            rest = []
    return WorldAlignment(s, R, t, used, residual, max(residual / (tag_size / np.sqrt(2)), spread / s), rest)


def _fit_without(fit, every: np.ndarray, block: np.ndarray):
    """(s, R, t) from the views but one block; None when the rest cannot place a corner."""
    try:
        s, R, t, _, _ = fit(np.setdiff1d(every, block))
    except np.linalg.LinAlgError:
        return None
    return (s, R, t) if np.isfinite(s) and np.isfinite(R).all() and np.isfinite(t).all() else None


def gravity_frame(scale: float, gravity_map: np.ndarray, T_map_cam0: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
    """The world frame without a tag: z up (against gravity), origin at the first camera pose, x
    along that camera's optical axis projected on the horizontal. Returns (s, R, t): world ← map."""
    up = -gravity_map / np.linalg.norm(gravity_map)
    forward = T_map_cam0[:3, 2] - np.dot(T_map_cam0[:3, 2], up) * up
    if np.linalg.norm(forward) < 1e-6:  # looking straight down: use the image x axis
        forward = T_map_cam0[:3, 0] - np.dot(T_map_cam0[:3, 0], up) * up
    x = forward / np.linalg.norm(forward)
    R = np.stack([x, np.cross(up, x), up])  # rows: world axes in map coordinates
    return scale, R, -scale * R @ T_map_cam0[:3, 3]
