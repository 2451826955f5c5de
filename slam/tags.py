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


def tag_crop(gray: np.ndarray, corners: np.ndarray, margin: float) -> tuple[np.ndarray, np.ndarray]:
    """The image around a tag's corners (4, 2) with `margin` px on each side, and its origin (x, y)."""
    h, w = gray.shape[:2]
    x0, y0 = np.maximum(np.floor(corners.min(axis=0) - margin), 0).astype(int)
    x1, y1 = np.minimum(np.ceil(corners.max(axis=0) + margin) + 1, [w, h]).astype(int)
    return gray[y0:y1, x0:x1], np.array([x0, y0], np.float64)


def find_tag_corners(gray: np.ndarray, detector: cv2.aruco.ArucoDetector,
                     coarse_size: int = 640) -> list[tuple[int, np.ndarray]]:
    """(id, (4, 2) corner pixels) of every tag. Large images are searched at `coarse_size` first
    (the search is most of the cost and scales with the pixels), then each tag is detected again
    in a full-resolution crop around it, so the corners are those of a full-image detection.
    At 960 px: ~6.5 ms instead of 12."""
    h, w = gray.shape[:2]

    def full_image():
        corners, ids, _ = detector.detectMarkers(gray)
        return [] if ids is None else [(int(i), c.reshape(4, 2).astype(np.float64)) for c, i in zip(corners, ids.ravel())]

    if max(h, w) <= coarse_size:
        return full_image()
    scale = coarse_size / max(h, w)
    small = cv2.resize(gray, None, fx=scale, fy=scale, interpolation=cv2.INTER_LINEAR)  # AREA: +1 ms, no better
    corners, ids, _ = detector.detectMarkers(small)
    if ids is None:
        return []
    out = []
    for c, tag_id in zip(corners, ids.ravel()):
        rough = (c.reshape(4, 2).astype(np.float64) + 0.5) / scale - 0.5
        edge = np.linalg.norm(rough - np.roll(rough, 1, axis=0), axis=1).max()
        crop, origin = tag_crop(gray, rough, 0.5 * edge + 8)
        fine, fine_ids, _ = detector.detectMarkers(crop)
        found = [] if fine_ids is None else [f.reshape(4, 2).astype(np.float64) + origin
                                             for f, i in zip(fine, fine_ids.ravel()) if i == tag_id]
        if not found:  # the crop can fail where the whole image does not (~1 % of tags): redo the frame
            return full_image()
        out.append((int(tag_id), min(found, key=lambda f: np.abs(f - rough).max())))
    return out


def detect_tags(gray: np.ndarray, camera: Fisheye, sizes: dict[int, float],
                detector: cv2.aruco.ArucoDetector) -> list[TagObservation]:
    """Tags whose id is in `sizes` (id → edge length in m), with their pose from the fisheye model."""
    out = []
    K, D = camera.K, camera.D
    for tag_id, c in find_tag_corners(gray, detector):
        size = sizes.get(tag_id)
        if size is None:
            continue
        pix = c.reshape(4, 1, 2)
        normalized = cv2.fisheye.undistortPoints(pix, K, D).reshape(4, 2)
        ok, rvec, tvec = cv2.solvePnP(tag_object_points(size), normalized, np.eye(3), None,
                                      flags=cv2.SOLVEPNP_IPPE_SQUARE)
        if not ok:
            continue
        T = np.eye(4)
        T[:3, :3] = cv2.Rodrigues(rvec)[0]
        T[:3, 3] = tvec.ravel()
        projected = camera.project((tag_object_points(size) @ T[:3, :3].T) + T[:3, 3])
        err = float(np.sqrt(np.mean(np.sum((projected - c) ** 2, axis=1))))
        out.append(TagObservation(tag_id, c, T, err))
    return out


REFINE_MARGIN = 12  # px around the corners that refine_tag_pose reads


def refine_tag_pose(gray: np.ndarray, obs: TagObservation, camera: Fisheye, size: float,
                    samples_per_edge: int = 12, search: int = 4, origin=(0.0, 0.0)) -> TagObservation:
    """Refine a tag's pose on its outer edges: sub-pixel edge points along the black square's
    border, then the pose whose projected edges pass through them (fisheye model throughout).
    `gray` may be a crop (`tag_crop` with REFINE_MARGIN) whose top-left pixel is at `origin`.

    Thresholded contours and corner refiners put the corners of a blurred convex square a
    fraction of a pixel inside it; edges have no such bias, and four of them fix the pose."""
    from scipy.optimize import least_squares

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
            pts = p0[None] + offsets[:, None] * n[None] - np.asarray(origin)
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
            measured.append(p0 + (offsets[k] + sub * 0.5) * n)  # full-image pixels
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
