"""The OPENCV_FISHEYE camera model (COLMAP's parameter order: fx fy cx cy k1 k2 k3 k4).

theta_d = theta (1 + k1 theta^2 + k2 theta^4 + k3 theta^6 + k4 theta^8), pixel = f * theta_d * (x, y)/r + c.
Written with angles rather than x/z so rays up to (not including) 90 degrees work everywhere;
the result matches `cv2.fisheye.projectPoints` (a test checks it).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Fisheye:
    width: int
    height: int
    params: tuple[float, ...]  # fx fy cx cy k1 k2 k3 k4

    @property
    def K(self) -> np.ndarray:
        fx, fy, cx, cy = self.params[:4]
        return np.array([[fx, 0, cx], [0, fy, cy], [0, 0, 1.0]])

    @property
    def D(self) -> np.ndarray:
        return np.array(self.params[4:8], dtype=float)

    def distort(self, theta: np.ndarray) -> np.ndarray:
        k1, k2, k3, k4 = self.params[4:8]
        t2 = theta * theta
        return theta * (1 + t2 * (k1 + t2 * (k2 + t2 * (k3 + t2 * k4))))

    def undistort(self, theta_d: np.ndarray, iterations: int = 20) -> np.ndarray:
        """Inverse of `distort` by Newton's method (monotonic over the lens' field of view)."""
        k1, k2, k3, k4 = self.params[4:8]
        theta = np.array(theta_d, dtype=float, copy=True)
        for _ in range(iterations):
            t2 = theta * theta
            f = theta * (1 + t2 * (k1 + t2 * (k2 + t2 * (k3 + t2 * k4)))) - theta_d
            df = 1 + t2 * (3 * k1 + t2 * (5 * k2 + t2 * (7 * k3 + t2 * 9 * k4)))
            theta -= f / df
        return theta

    def project(self, points: np.ndarray) -> np.ndarray:
        """(N, 3) points in the camera frame (z forward) → (N, 2) pixels. Points behind give NaN."""
        p = np.asarray(points, dtype=float)
        r = np.hypot(p[:, 0], p[:, 1])
        theta = np.arctan2(r, p[:, 2])
        scale = np.where(r > 1e-12, self.distort(theta) / np.maximum(r, 1e-12), 1.0 / np.maximum(p[:, 2], 1e-12))
        fx, fy, cx, cy = self.params[:4]
        uv = np.stack([fx * p[:, 0] * scale + cx, fy * p[:, 1] * scale + cy], axis=1)
        uv[p[:, 2] <= 0] = np.nan
        return uv

    def unproject(self, uv: np.ndarray) -> np.ndarray:
        """(N, 2) pixels → (N, 3) unit rays in the camera frame."""
        fx, fy, cx, cy = self.params[:4]
        x = (uv[:, 0] - cx) / fx
        y = (uv[:, 1] - cy) / fy
        theta_d = np.hypot(x, y)
        theta = self.undistort(theta_d)
        s = np.where(theta_d > 1e-12, np.sin(theta) / np.maximum(theta_d, 1e-12), 1.0)
        return np.stack([x * s, y * s, np.cos(theta)], axis=1)

