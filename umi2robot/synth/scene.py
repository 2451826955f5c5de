"""The synthetic household scene and the UMI gripper as the wrist camera sees it.

World = table-tag frame: the 160 mm world tag lies at the origin of the table top (z up).
The gripper (body and two fingers with 16 mm tags) is rigid to the camera except for the
fingers' sideways motion with the aperture.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from umi2robot.fisheye import Fisheye
from umi2robot.synth import textures
from umi2robot.synth.motion import garments
from umi2robot.synth.render import Quad

TABLE = (-0.8, 0.8, -0.45, 0.45)  # x0 x1 y0 y1, top at z = 0
FLOOR_Z, CEILING_Z = -0.75, 1.8
ROOM = (-2.5, 2.5, -2.5, 2.0)  # x0 x1 y0 y1

# Table and garment textures at 800 px/m (1.25 mm): larger ones cost warp time in cache misses
# for detail the fisheye rarely resolves.
# Layers (painter's order): the cameras always stay above the table top, so flat things on it
# never hide standing things and the table top always hides what is under it.
ROOM_LAYER, TABLE_LAYER, FLAT_LAYER, TAG_LAYER, OCCLUDER_LAYER, STANDING_LAYER, GRIPPER_LAYER = range(7)


@dataclass(frozen=True)
class GripperGeometry:
    """Finger plates in the camera frame (z forward, y down). Tag centres at x = ±(aperture + spacing)/2."""

    tag_depth: float = 0.072
    tag_y: float = 0.030
    closed_spacing: float = 0.035  # tag-centre distance at zero aperture
    plate_width: float = 0.026
    plate_top: float = 0.012
    plate_bottom: float = 0.10
    max_aperture: float = 0.09
    body_sin_elevation: float = 0.62  # rays pointing further down than this hit the gripper body


def _rect(center, u, v, half_u, half_v) -> np.ndarray:
    """Corners (TL, TR, BR, BL) of a rectangle with in-plane axes u (right) and v (down)."""
    c, u, v = np.asarray(center, float), np.asarray(u, float), np.asarray(v, float)
    return np.array([c - half_u * u - half_v * v, c + half_u * u - half_v * v,
                     c + half_u * u + half_v * v, c - half_u * u + half_v * v])


def _texture_for(size_m: tuple[float, float], px_per_m: float, make) -> np.ndarray:
    w, h = (max(16, int(s * px_per_m)) for s in size_m)
    return make(h, w)


def _box(rng, center, size, layer=STANDING_LAYER) -> list[Quad]:
    """Five outward-facing faces (no bottom) of an axis-aligned box standing at center (x, y, z_bottom)."""
    cx, cy, z0 = center
    sx, sy, sz = size
    zc = z0 + sz / 2
    quads = []
    faces = [  # centre, u (right as seen from outside), v (down as seen from outside), half sizes
        ((cx, cy - sy / 2, zc), (1, 0, 0), (0, 0, -1), sx / 2, sz / 2),
        ((cx, cy + sy / 2, zc), (-1, 0, 0), (0, 0, -1), sx / 2, sz / 2),
        ((cx - sx / 2, cy, zc), (0, -1, 0), (0, 0, -1), sy / 2, sz / 2),
        ((cx + sx / 2, cy, zc), (0, 1, 0), (0, 0, -1), sy / 2, sz / 2),
        ((cx, cy, z0 + sz), (1, 0, 0), (0, -1, 0), sx / 2, sy / 2),
    ]
    for c, u, v, hu, hv in faces:
        tex = _texture_for((2 * hu, 2 * hv), 900, lambda h, w: textures.box_face(rng, h, w))
        quads.append(Quad(_rect(c, u, v, hu, hv), tex, layer, cull_back=True))
    return quads


def build_scene(rng: np.random.Generator, world_tag: dict, preset: str, duration: float,
                workspace_scale: tuple[float, float] = (1.0, 1.0), garment_shift: float = 0.0) -> list[Quad]:
    x0, x1, y0, y1 = ROOM
    zf, zc = FLOOR_Z, CEILING_Z
    quads = [
        Quad(_rect(((x0 + x1) / 2, (y0 + y1) / 2, zf), (1, 0, 0), (0, -1, 0), (x1 - x0) / 2, (y1 - y0) / 2),
             _texture_for((x1 - x0, y1 - y0), 250, lambda h, w: textures.wood_floor(rng, h, w)), ROOM_LAYER),
        Quad(_rect(((x0 + x1) / 2, (y0 + y1) / 2, zc), (1, 0, 0), (0, 1, 0), (x1 - x0) / 2, (y1 - y0) / 2),
             _texture_for((x1 - x0, y1 - y0), 100, lambda h, w: textures.painted_wall(rng, h, w, posters=0)), ROOM_LAYER),
    ]
    walls = [  # centre, inward-facing right axis, half width
        (((x0 + x1) / 2, y1), (1, 0, 0), (x1 - x0) / 2),
        (((x0 + x1) / 2, y0), (-1, 0, 0), (x1 - x0) / 2),
        ((x0, (y0 + y1) / 2), (0, 1, 0), (y1 - y0) / 2),
        ((x1, (y0 + y1) / 2), (0, -1, 0), (y1 - y0) / 2),
    ]
    for (cx, cy), u, half in walls:
        tex = _texture_for((2 * half, zc - zf), 250, lambda h, w: textures.painted_wall(rng, h, w, posters=8))
        if preset == "plain_wall" and cy == y1:  # the far wall, bare, for the right camera's look across the room
            tex = textures.plain_wall(*tex.shape[:2])
        quads.append(Quad(_rect((cx, cy, (zf + zc) / 2), u, (0, 0, -1), half, (zc - zf) / 2), tex, ROOM_LAYER))
    tx0, tx1, ty0, ty1 = TABLE
    table_size = (tx1 - tx0, ty1 - ty0)
    quads.append(Quad(_rect(((tx0 + tx1) / 2, (ty0 + ty1) / 2, 0.0), (1, 0, 0), (0, -1, 0), *(s / 2 for s in table_size)),
                      _texture_for(table_size, 800, lambda h, w: textures.table_top(rng, h, w)), TABLE_LAYER))
    quads.append(Quad(_rect(((tx0 + tx1) / 2, ty0, -0.05), (1, 0, 0), (0, 0, -1), table_size[0] / 2, 0.05),
                      _texture_for((table_size[0], 0.1), 600, lambda h, w: textures.box_face(rng, h, w)), TABLE_LAYER))
    for _, color, centre, size in garments(garment_shift):
        (gx, gy), (gw, gh) = (workspace_scale * np.array(centre), workspace_scale * np.array(size))  # see fold_motion
        tex = _texture_for((gw, gh), 800, lambda h, w: textures.cloth(rng, h, w, color))
        quads.append(Quad(_rect((gx, gy, 0.002), (1, 0, 0), (0, -1, 0), gw / 2, gh / 2), tex, FLAT_LAYER))
    tag_tex = textures.aruco_tag(world_tag["dictionary"], world_tag["id"], cell_px=40)
    half = world_tag["size"] / 2 * textures.tag_padding_ratio(world_tag["dictionary"])
    quads.append(Quad(_rect((0, 0, 0.001), (1, 0, 0), (0, -1, 0), half, half), tag_tex, TAG_LAYER))
    for center, size in [((-0.68, 0.33, 0.0), (0.14, 0.12, 0.16)), ((0.66, 0.34, 0.0), (0.12, 0.16, 0.10)),
                         ((1.1, -0.3, zf), (0.5, 0.4, 0.35)), ((-1.4, 1.6, zf), (0.7, 0.35, 1.3)),
                         ((1.5, 1.5, zf), (0.5, 0.5, 0.8))]:
        quads.extend(_box(rng, center, size))
    if preset == "tag_occluded":
        occluder = textures.cloth(rng, 300, 300, (150, 120, 60))
        quads.append(Quad(_rect((0.0, 0.0, 0.004), (1, 0, 0), (0, -1, 0), 0.14, 0.14), occluder, OCCLUDER_LAYER,
                          shown=(0.3 * duration, 0.6 * duration)))
    if preset == "textureless":
        # A plain board standing at the far table edge, for the textureless stretch.
        quads.append(Quad(_rect((0.0, 0.44, 0.45), (1, 0, 0), (0, 0, -1), 0.8, 0.45),
                          textures.plain_wall(400, 700), STANDING_LAYER))
    return quads


def finger_quads(geometry: GripperGeometry, aperture: float, tag_textures: tuple[np.ndarray, np.ndarray],
                 tag_size: float, padding: float) -> list[Quad]:
    """Camera-frame quads of the two finger plates, each carrying its tag, at `aperture` (m)."""
    g = geometry
    quads = []
    for sign, tex in zip((-1.0, 1.0), tag_textures):
        x = sign * (aperture + g.closed_spacing) / 2
        top, bottom = g.plate_top, g.plate_bottom
        plate_h_px = int(round((bottom - top) / (tag_size * padding) * tex.shape[0]))
        plate_w_px = int(round(g.plate_width / (tag_size * padding) * tex.shape[1]))
        plate = np.empty((plate_h_px, plate_w_px, 3), np.uint8)
        plate[:] = (230, 120, 30)
        ty = int(round((g.tag_y - tag_size * padding / 2 - top) / (bottom - top) * plate_h_px))
        tx = (plate_w_px - tex.shape[1]) // 2
        plate[ty:ty + tex.shape[0], tx:tx + tex.shape[1]] = tex
        corners = _rect((x, (top + bottom) / 2, g.tag_depth), (1, 0, 0), (0, 1, 0), g.plate_width / 2, (bottom - top) / 2)
        quads.append(Quad(corners, plate, GRIPPER_LAYER, camera_rigid=True))
    return quads


def gripper_body(camera: Fisheye, geometry: GripperGeometry) -> np.ndarray:
    """Boolean image of the pixels the gripper body covers (rigid, bottom of the image)."""
    vv, uu = np.mgrid[0:camera.height, 0:camera.width].astype(np.float64)
    rays = camera.unproject(np.stack([uu.ravel(), vv.ravel()], axis=1))
    return (rays[:, 1] > geometry.body_sin_elevation).reshape(camera.height, camera.width)


def scene_mask(camera: Fisheye, geometry: GripperGeometry, lens: np.ndarray, body: np.ndarray) -> np.ndarray:
    """255 where the scene is visible at every aperture; 0 on the body, the finger sweep and outside the lens."""
    g = geometry
    sweep = np.zeros((camera.height, camera.width), np.uint8)
    for sign in (-1.0, 1.0):
        inner = sign * g.closed_spacing / 2 - sign * g.plate_width / 2
        outer = sign * (g.max_aperture + g.closed_spacing) / 2 + sign * g.plate_width / 2
        xs = np.linspace(inner, outer, 40)
        ys = np.linspace(g.plate_top, g.plate_bottom, 40)
        boundary = np.concatenate([
            np.column_stack([xs, np.full(40, ys[0])]), np.column_stack([np.full(40, xs[-1]), ys]),
            np.column_stack([xs[::-1], np.full(40, ys[-1])]), np.column_stack([np.full(40, xs[0]), ys[::-1]])])
        pts = camera.project(np.column_stack([boundary, np.full(len(boundary), g.tag_depth)]))
        cv2.fillPoly(sweep, [np.round(pts).astype(np.int32)], 255)
    sweep = cv2.dilate(sweep, np.ones((9, 9), np.uint8))
    body_grown = cv2.dilate(body.astype(np.uint8) * 255, np.ones((9, 9), np.uint8))
    lens_shrunk = cv2.erode(lens.astype(np.uint8) * 255, np.ones((9, 9), np.uint8))
    return np.where((lens_shrunk > 0) & (sweep == 0) & (body_grown == 0), 255, 0).astype(np.uint8)
