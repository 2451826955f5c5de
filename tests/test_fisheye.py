"""The fisheye model agrees with OpenCV and the renderer draws points where the model projects them."""

from __future__ import annotations

import cv2
import numpy as np

from umi2robot.synth.generate import THETA_MAX, fisheye_for
from umi2robot.synth.render import FisheyeRenderer, Quad, _clip


def _directions(n=200, max_angle=80.0, seed=0):
    rng = np.random.default_rng(seed)
    theta = np.deg2rad(rng.uniform(0, max_angle, n))
    phi = rng.uniform(0, 2 * np.pi, n)
    return np.stack([np.sin(theta) * np.cos(phi), np.sin(theta) * np.sin(phi), np.cos(theta)], axis=1)


def test_projection_matches_opencv_and_inverts():
    camera = fisheye_for(960)
    points = _directions() * np.random.default_rng(1).uniform(0.1, 3.0, (200, 1))
    ours = camera.project(points)
    theirs, _ = cv2.fisheye.projectPoints(points.reshape(-1, 1, 3), np.zeros(3), np.zeros(3), camera.K, camera.D)
    np.testing.assert_allclose(ours, theirs.reshape(-1, 2), atol=1e-6)
    rays = camera.unproject(ours)
    np.testing.assert_allclose(rays, points / np.linalg.norm(points, axis=1, keepdims=True), atol=1e-9)


def test_rendered_dots_land_on_their_projection():
    camera = fisheye_for(960)
    renderer = FisheyeRenderer(camera, THETA_MAX, background=0)
    dot = np.zeros((41, 41, 3), np.uint8)
    cv2.circle(dot, (20, 20), 12, (255, 255, 255), -1, cv2.LINE_AA)
    errors = []
    for d in _directions(12, max_angle=82.0, seed=2):
        center = 0.5 * d
        u = np.cross(d, [0.3, 1, 0.1])
        u /= np.linalg.norm(u)
        v = np.cross(d, u)
        h = 0.006
        quad = Quad(np.array([center - h * u - h * v, center + h * u - h * v, center + h * u + h * v,
                              center - h * u + h * v]), dot, camera_rigid=True)
        img = renderer.render(np.eye(4), [quad])[..., 0].astype(float)
        expected = camera.project(center[None])[0]
        x0, y0 = int(expected[0]) - 20, int(expected[1]) - 20
        win = img[y0:y0 + 40, x0:x0 + 40]
        yy, xx = np.mgrid[0:40, 0:40]
        centroid = np.array([(win * xx).sum() / win.sum() + x0, (win * yy).sum() / win.sum() + y0])
        errors.append(np.linalg.norm(centroid - expected))
    assert max(errors) < 0.2, errors


def test_a_floor_reaching_behind_the_camera_is_drawn_in_front_and_nowhere_else():
    """A quad crossing the camera's plane is clipped to each face's frustum: the floor in front lands
    where its rays hit it, and nothing of the part behind is painted above the horizon."""
    camera = fisheye_for(128)
    renderer = FisheyeRenderer(camera, THETA_MAX, background=0)
    y = 0.3  # the floor's height below the camera (the camera frame's y points down)
    floor = Quad(np.array([[-2, y, 2], [2, y, 2], [2, y, -2], [-2, y, -2]], float), np.full((64, 64, 3), 255, np.uint8),
                 camera_rigid=True)
    img = renderer.render(np.eye(4), [floor])[..., 0]
    vv, uu = np.mgrid[0:camera.height, 0:camera.width]
    rays = camera.unproject(np.stack([uu.ravel(), vv.ravel()], axis=1).astype(float)).reshape(camera.height, camera.width, 3)
    axes = np.sort(np.abs(rays), axis=-1)  # off the cube faces' seams, where the remap blends two crops
    seen = renderer.lens_mask & (np.abs(rays[..., 1]) > 0.1) & (axes[..., 2] - axes[..., 1] > 0.05)  # and the horizon
    with np.errstate(divide="ignore"):
        hit = rays * (y / rays[..., 1])[..., None]
    on_floor = seen & (rays[..., 1] > 0) & (np.abs(hit[..., 0]) < 1.8) & (np.abs(hit[..., 2]) < 1.8)
    above = seen & (rays[..., 1] < 0)
    assert on_floor.sum() > 1000 and above.sum() > 1000
    assert (img[on_floor] == 255).all()
    assert (img[above] == 0).all()


def test_clip_keeps_the_inside_of_a_plane_in_order():
    square = np.array([[0, 0, 1], [1, 0, 1], [1, 1, 1], [0, 1, 1]], float)
    half = _clip(square, np.array([[1.0, 0, 0, -0.5]]))  # x ≥ 0.5
    np.testing.assert_allclose(half, [[0.5, 0, 1], [1, 0, 1], [1, 1, 1], [0.5, 1, 1]])
    assert _clip(square, np.array([[1.0, 0, 0, -2]])).shape == (0, 3)  # x ≥ 2: nothing left
    np.testing.assert_array_equal(_clip(square, np.array([[0, 0, 1.0, 0]])), square)  # z ≥ 0: all of it
