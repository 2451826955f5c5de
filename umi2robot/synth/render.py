"""Fast fisheye rendering of textured planar quads.

Each quad is drawn into five perspective cube faces around the camera as one homography warp
(painter's order: layer, then far to near), then one precomputed remap turns the face atlas into
the fisheye image. The remap is built from the exact fisheye unprojection, so a 3D point lands
where the calibration projects it. Only the part of each face that the lens sees is allocated.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import cv2
import numpy as np

from umi2robot.fisheye import Fisheye

NEAR = 1e-3  # metres; quad parts closer to a face's image plane are clipped


@dataclass
class Quad:
    """A textured parallelogram. corners[0..3] ↔ texture top-left, top-right, bottom-right, bottom-left."""

    corners: np.ndarray  # (4, 3), world frame (or camera frame when camera_rigid)
    texture: np.ndarray  # (h, w, 3) uint8 RGB
    layer: int = 0  # drawn in increasing layer order, far to near within a layer
    camera_rigid: bool = False
    shown: tuple[float, float] | None = None  # drawn only during this time range (s); None: always
    cull_back: bool = False  # skip when seen from behind (box faces)


def _plane_bases(quads: list[Quad]) -> tuple[np.ndarray, np.ndarray]:
    """(Q, 4, 3) corners and (Q, 3, 3) [e_s, e_t, origin] columns mapping each texture's pixel
    coordinates (s, t, 1) to 3D points, pixel centres at integers (all quads at once: per quad,
    the arrays' overhead was a tenth of a frame)."""
    corners = np.array([q.corners for q in quads], dtype=float)
    sizes = np.array([q.texture.shape[:2] for q in quads], dtype=float)  # (h, w)
    c0, c1, c3 = corners[:, 0], corners[:, 1], corners[:, 3]
    e_s, e_t = (c1 - c0) / sizes[:, 1:2], (c3 - c0) / sizes[:, 0:1]
    return corners, np.stack([e_s, e_t, c0 + 0.5 * e_s + 0.5 * e_t], axis=2)


# Face axes (columns: face x, y, z) expressed in the camera frame.
_FACES = {
    "front": np.eye(3),
    "right": np.array([[0, 0, 1], [0, 1, 0], [-1, 0, 0]], float),
    "left": np.array([[0, 0, -1], [0, 1, 0], [1, 0, 0]], float),
    "down": np.array([[1, 0, 0], [0, 0, 1], [0, -1, 0]], float),
    "up": np.array([[1, 0, 0], [0, 0, -1], [0, 1, 0]], float),
}


@dataclass
class _Face:
    R_cam_face: np.ndarray
    K: np.ndarray  # intrinsics of the crop
    x0: int  # crop placement inside the atlas
    y0: int
    w: int
    h: int

    @functools.cached_property
    def planes(self) -> np.ndarray:
        """(5, 4) half-spaces n·X + d ≥ 0 (face frame) of the crop's frustum; the last is the near plane."""
        f, cx, cy = self.K[0, 0], self.K[0, 2], self.K[1, 2]
        m = 1.0
        return np.array([[f, 0, cx + m, 0], [-f, 0, self.w - 1 + m - cx, 0],
                         [0, f, cy + m, 0], [0, -f, self.h - 1 + m - cy, 0], [0, 0, 1, -NEAR]])


class FisheyeRenderer:
    def __init__(self, camera: Fisheye, theta_max: float, face_size: int | None = None, background: int = 90):
        self.camera = camera
        self.background = background  # grey level where no quad is drawn
        size = face_size or int(2 * camera.params[0] * 1.05)  # face resolution ≥ the fisheye centre resolution
        f, c = size / 2.0, (size - 1) / 2.0
        vv, uu = np.mgrid[0:camera.height, 0:camera.width].astype(np.float64)
        rays = camera.unproject(np.stack([uu.ravel(), vv.ravel()], axis=1))
        inside = np.arccos(np.clip(rays[:, 2], -1, 1)) <= theta_max
        scores = np.stack([rays @ R[:, 2] for R in _FACES.values()], axis=1)
        best = np.argmax(scores, axis=1)
        map_x = np.full(len(rays), -10.0, np.float32)
        map_y = np.full(len(rays), -10.0, np.float32)
        self.faces: list[_Face] = []
        y_cursor, atlas_w = 0, 0
        for k, R in enumerate(_FACES.values()):
            sel = inside & (best == k)
            if not sel.any():
                continue
            local = rays[sel] @ R  # face coordinates
            u = f * local[:, 0] / local[:, 2] + c
            v = f * local[:, 1] / local[:, 2] + c
            ux0, uy0 = max(0, int(np.floor(u.min())) - 2), max(0, int(np.floor(v.min())) - 2)
            ux1, uy1 = min(size, int(np.ceil(u.max())) + 3), min(size, int(np.ceil(v.max())) + 3)
            K = np.array([[f, 0, c - ux0], [0, f, c - uy0], [0, 0, 1.0]])
            face = _Face(R, K, 0, y_cursor, ux1 - ux0, uy1 - uy0)
            map_x[sel] = u - ux0 + face.x0
            map_y[sel] = v - uy0 + face.y0
            self.faces.append(face)
            y_cursor += face.h
            atlas_w = max(atlas_w, face.w)
        self.atlas = np.empty((y_cursor, atlas_w, 3), np.uint8)
        self._map1, self._map2 = cv2.convertMaps(map_x.reshape(camera.height, camera.width),
                                                 map_y.reshape(camera.height, camera.width), cv2.CV_16SC2)
        self.lens_mask = inside.reshape(camera.height, camera.width)

    def render(self, T_cam_world: np.ndarray, quads: list[Quad], t: float = 0.0) -> np.ndarray:
        """Fisheye RGB image seen from the camera at `T_cam_world` (world → camera) at time t."""
        self.atlas.fill(self.background)  # (a scalar fill: broadcasting an RGB triple is 40x slower)
        R_cw, t_cw = T_cam_world[:3, :3], T_cam_world[:3, 3]
        shown = [q for q in quads if q.shown is None or q.shown[0] <= t < q.shown[1]]
        corners, basis = _plane_bases(shown)
        rigid = np.array([q.camera_rigid for q in shown])
        corners[~rigid] = corners[~rigid] @ R_cw.T + t_cw
        basis[~rigid] = R_cw @ basis[~rigid]
        basis[~rigid, :, 2] += t_cw
        normal = np.cross(corners[:, 1] - corners[:, 0], corners[:, 3] - corners[:, 0])
        back = np.array([q.cull_back for q in shown]) & (np.einsum("qi,qi->q", normal, corners[:, 0]) > 0)
        distance = np.linalg.norm(corners.mean(axis=1), axis=1)
        order = [i for i in sorted(range(len(shown)), key=lambda i: (shown[i].layer, -distance[i])) if not back[i]]
        corners, basis = corners[order], basis[order]
        for face in self.faces:
            R_fc = face.R_cam_face.T
            corners_f = corners @ R_fc.T
            inside = corners_f @ face.planes[:, :3].T + face.planes[:, 3]  # (Q, 4, planes) ≥ 0 inside
            visible = ~(inside < 0).all(axis=1).any(axis=1)
            crosses_near = (inside[:, :, -1] <= 0).any(axis=1)
            roi = self.atlas[face.y0:face.y0 + face.h, face.x0:face.x0 + face.w]
            for k in np.flatnonzero(visible):
                H = face.K @ R_fc @ basis[k]
                if crosses_near[k]:
                    _draw_clipped(roi, face, shown[order[k]].texture, corners_f[k], H)
                else:
                    _draw(roi, face.K, shown[order[k]].texture, corners_f[k], H)
        return cv2.remap(self.atlas, self._map1, self._map2, cv2.INTER_LINEAR,
                         borderMode=cv2.BORDER_CONSTANT, borderValue=0)


def _clip(poly: np.ndarray, planes: np.ndarray) -> np.ndarray:
    """Sutherland-Hodgman clip of a convex planar polygon (N, 3) to n·X + d ≥ 0 for each plane row (n, d).
    On Python scalars (numpy's per-call cost on 4-vertex polygons was a quarter of a 64 px frame);
    a plane that cuts nothing is skipped."""
    for plane in planes:
        values = (poly @ plane[:3] + plane[3]).tolist()
        keep = [v >= 0 for v in values]
        if all(keep):
            continue
        out = []
        for i in range(len(values)):
            j = (i + 1) % len(values)
            if keep[i]:
                out.append(poly[i])
            if keep[i] != keep[j]:
                s = values[i] / (values[i] - values[j])
                out.append(poly[i] + s * (poly[j] - poly[i]))
        if not out:
            return np.empty((0, 3))
        poly = np.array(out)
    return poly


def _bbox(pix: np.ndarray, w: int, h: int) -> tuple[int, int, int, int]:
    lo, hi = pix.min(axis=0), pix.max(axis=0)
    return (max(0, math.floor(lo[0])), max(0, math.floor(lo[1])),
            min(w, math.ceil(hi[0]) + 1), min(h, math.ceil(hi[1]) + 1))


def _shifted(H: np.ndarray, x0: int, y0: int) -> np.ndarray:
    return np.array([[1, 0, -x0], [0, 1, -y0], [0, 0, 1.0]]) @ H


def _draw(roi: np.ndarray, K: np.ndarray, texture: np.ndarray, corners: np.ndarray, H: np.ndarray) -> None:
    """Quad fully in front of the face: one warp straight into the face image."""
    pix = corners @ K.T
    x0, y0, x1, y1 = _bbox(pix[:, :2] / pix[:, 2:3], roi.shape[1], roi.shape[0])
    if x1 > x0 and y1 > y0:
        cv2.warpPerspective(texture, _shifted(H, x0, y0), (x1 - x0, y1 - y0), dst=roi[y0:y1, x0:x1],
                            flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_TRANSPARENT)


def _draw_clipped(roi: np.ndarray, face: "_Face", texture: np.ndarray, corners: np.ndarray, H: np.ndarray) -> None:
    """Quad crossing the face's image plane: the homography would also paint a mirrored ghost of
    the part behind, so warp and composite through the mask of the frustum-clipped polygon."""
    poly = _clip(corners, face.planes)
    if len(poly) < 3:
        return
    pix = poly @ face.K.T
    pix = pix[:, :2] / pix[:, 2:3]
    x0, y0, x1, y1 = _bbox(pix, roi.shape[1], roi.shape[0])
    if x1 <= x0 or y1 <= y0:
        return
    warped = cv2.warpPerspective(texture, _shifted(H, x0, y0), (x1 - x0, y1 - y0), flags=cv2.INTER_LINEAR,
                                 borderMode=cv2.BORDER_CONSTANT)
    mask = np.zeros((y1 - y0, x1 - x0), np.uint8)
    cv2.fillConvexPoly(mask, np.round((pix - [x0, y0]) * 16).astype(np.int32), 1, cv2.LINE_8, 4)
    cv2.copyTo(warped, mask, dst=roi[y0:y1, x0:x1])
