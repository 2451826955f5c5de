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
