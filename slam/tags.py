"""ArUco tags on a fisheye image: detection and metric pose (OpenCV 5 API: `ArucoDetector`, IPPE_SQUARE)."""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from umi2robot.fisheye import Fisheye


@dataclass(frozen=True)
class TagObservation:
    id: int
    corners: np.ndarray  # (4, 2) pixels: top-left, top-right, bottom-right, bottom-left
    T_cam_tag: np.ndarray  # (4, 4) tag pose in the camera frame
    reprojection_error: float  # px, RMS over the 4 corners


def make_detector(dictionary: str = "DICT_4X4_50") -> cv2.aruco.ArucoDetector:
    params = cv2.aruco.DetectorParameters()
    params.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_SUBPIX
    return cv2.aruco.ArucoDetector(cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, dictionary)), params)


def tag_object_points(size: float) -> np.ndarray:
    """Tag corners in the tag frame (x right, y up, z out of the tag), in OpenCV's corner order."""
    h = size / 2
    return np.array([[-h, h, 0], [h, h, 0], [h, -h, 0], [-h, -h, 0]], np.float64)


def detect_tags(gray: np.ndarray, camera: Fisheye, sizes: dict[int, float],
                detector: cv2.aruco.ArucoDetector) -> list[TagObservation]:
    """Tags whose id is in `sizes` (id → edge length in m), with their pose from the fisheye model."""
    corners, ids, _ = detector.detectMarkers(gray)
    if ids is None:
        return []
    out = []
    K, D = camera.K, camera.D
    for c, tag_id in zip(corners, ids.ravel()):
        size = sizes.get(int(tag_id))
        if size is None:
            continue
        pix = c.reshape(4, 1, 2).astype(np.float64)
        normalized = cv2.fisheye.undistortPoints(pix, K, D).reshape(4, 2)
        ok, rvec, tvec = cv2.solvePnP(tag_object_points(size), normalized, np.eye(3), None,
                                      flags=cv2.SOLVEPNP_IPPE_SQUARE)
        if not ok:
            continue
        T = np.eye(4)
        T[:3, :3] = cv2.Rodrigues(rvec)[0]
        T[:3, 3] = tvec.ravel()
        projected = camera.project((tag_object_points(size) @ T[:3, :3].T) + T[:3, 3])
        err = float(np.sqrt(np.mean(np.sum((projected - pix.reshape(4, 2)) ** 2, axis=1))))
        out.append(TagObservation(int(tag_id), pix.reshape(4, 2), T, err))
    return out



def refine_tag_pose(gray: np.ndarray, obs: TagObservation, camera: Fisheye, size: float,
                    samples_per_edge: int = 12, search: int = 4) -> TagObservation:
    """Refine a tag's pose on its outer edges: sub-pixel edge points along the black square's
    border, then the pose whose projected edges pass through them (fisheye model throughout).

    Thresholded contours and corner refiners put the corners of a blurred convex square a
    fraction of a pixel inside it; edges have no such bias, and four of them fix the pose."""
    from scipy.optimize import least_squares

    h = size / 2
    corners = tag_object_points(size)
    s_vals = np.linspace(0.1, 0.9, samples_per_edge)
    model, normals, measured = [], [], []
    smooth = cv2.GaussianBlur(gray, (3, 3), 0).astype(np.float32)
    T0 = obs.T_cam_tag
    for e in range(4):
        a, b = corners[e], corners[(e + 1) % 4]
        for s_ in s_vals:
            X = a + s_ * (b - a)
            X_cam = T0[:3, :3] @ X + T0[:3, 3]
            # image normal: project a small step off the edge, towards the tag centre
            inward = -(X - 0) * np.array([1, 1, 0])
            inward = inward - np.dot(inward, (b - a)) / np.dot(b - a, b - a) * (b - a)
            inward /= np.linalg.norm(inward)
            p0 = camera.project(X_cam[None])[0]
            p1 = camera.project((T0[:3, :3] @ (X + 0.002 * inward) + T0[:3, 3])[None])[0]
            n = (p1 - p0) / max(np.linalg.norm(p1 - p0), 1e-9)
            offsets = np.arange(-search, search + 1, 0.5)
            pts = p0[None] + offsets[:, None] * n[None]
            if (pts < 1).any() or (pts[:, 0] > gray.shape[1] - 2).any() or (pts[:, 1] > gray.shape[0] - 2).any():
                continue
            profile = cv2.remap(smooth, pts[:, 0].astype(np.float32)[None], pts[:, 1].astype(np.float32)[None],
                                cv2.INTER_LINEAR).ravel()
            grad = -np.gradient(profile)  # white outside → black inside: intensity falls along n
            k = int(np.argmax(grad))
            if k == 0 or k == len(grad) - 1 or grad[k] < 8:
                continue
            denom = grad[k - 1] - 2 * grad[k] + grad[k + 1]
            sub = 0.5 * (grad[k - 1] - grad[k + 1]) / denom if denom != 0 else 0.0
            measured.append(p0 + (offsets[k] + sub * 0.5) * n)
            model.append(X)
            normals.append(n)
    if len(model) < 12:
        return obs
    model, normals, measured = map(np.array, (model, normals, measured))

    def residual(x):
        R = cv2.Rodrigues(x[:3])[0]
        proj = camera.project(model @ R.T + x[3:])
        return np.sum((proj - measured) * normals, axis=1)

    x0 = np.concatenate([cv2.Rodrigues(T0[:3, :3])[0].ravel(), T0[:3, 3]])
    fit = least_squares(residual, x0, loss="huber", f_scale=0.5)
    T = np.eye(4)
    T[:3, :3] = cv2.Rodrigues(fit.x[:3])[0]
    T[:3, 3] = fit.x[3:]
    new_corners = camera.project(corners @ T[:3, :3].T + T[:3, 3])
    err = float(np.sqrt(np.mean(fit.fun**2)))
    return TagObservation(obs.id, new_corners, T, err)
