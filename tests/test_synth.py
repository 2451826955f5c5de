"""Synthetic sessions: ground truth consistent with the pixels, the IMU and the annotations."""

from __future__ import annotations

import hashlib

import numpy as np
import pytest
import yaml
from scipy.spatial.transform import Rotation

from slam.tags import detect_tags, make_detector, tag_object_points
from umi2robot.fisheye import Fisheye
from umi2robot.geometry import invert, pose7_to_matrix, read_tum
from umi2robot.session import load_session
from umi2robot.synth.generate import SynthConfig, synthesize
from umi2robot.synth.imu import GRAVITY
from umi2robot.video import read_frames


def _camera(stream) -> Fisheye:
    c = stream.calibration
    return Fisheye(c.width, c.height, tuple(c.params))


def _truth(session_dir, name):
    return np.loadtxt(session_dir / "ground_truth" / name, delimiter=",", skiprows=1)


def test_world_tag_corners_land_where_the_calibration_projects_them(tag_session):
    session = load_session(tag_session)
    stream = session.cameras["left"]
    camera, detector = _camera(stream), make_detector()
    _, cam_poses = read_tum(tag_session / "ground_truth/left_camera.tum")
    errors = []
    for k, gray in enumerate(read_frames(stream.video, gray=True)):
        for obs in detect_tags(gray, camera, {0: 0.16}, detector):
            T_cam_world = invert(pose7_to_matrix(cam_poses[k]))
            corners = tag_object_points(0.16) @ T_cam_world[:3, :3].T + T_cam_world[:3, 3]
            errors.append(np.linalg.norm(camera.project(corners) - obs.corners, axis=1).mean())
    assert len(errors) > 30
    assert np.median(errors) < 1.0  # detector + H.264 on top of the renderer's sub-pixel placement


def test_finger_tags_measure_the_true_aperture(tag_session):
    session = load_session(tag_session)
    for side, stream in session.cameras.items():
        calib = stream.calibration
        left_id, right_id = calib.finger_tags.ids
        sizes = {left_id: calib.finger_tags.size, right_id: calib.finger_tags.size}
        camera, detector = _camera(stream), make_detector()
        truth = _truth(tag_session, f"{side}_aperture.csv")[:, 1]
        measured, true = [], []
        for k, gray in enumerate(read_frames(stream.video, gray=True)):
            tags = {o.id: o for o in detect_tags(gray, camera, sizes, detector)}
            if left_id in tags and right_id in tags:
                spacing = tags[right_id].T_cam_tag[0, 3] - tags[left_id].T_cam_tag[0, 3]
                measured.append(spacing - calib.finger_tag_spacing_closed)
                true.append(truth[k])
        measured, true = np.array(measured), np.array(true)
        assert len(measured) > 0.9 * len(truth)
        assert true.max() - true.min() > 0.05  # the gripper really opened and closed
        error = measured - true
        assert abs(error.mean()) < 0.002  # raw, before any per-gripper calibration
        assert np.sqrt(np.mean((error - error.mean()) ** 2)) < 0.001  # after removing the constant offset


def test_imu_integrates_to_the_true_motion(small_session):
    for side in ("left", "right"):
        truth = _truth(small_session, f"{side}_imu_truth.csv")
        imu = np.loadtxt(small_session / f"cameras/{side}/imu.csv", delimiter=",", skiprows=1)
        t, poses = read_tum(small_session / f"ground_truth/{side}_imu.tum")
        rot = Rotation.from_quat(poses[:, 3:])
        acc = imu[:, 1:4] - truth[:, 10:13]  # measured minus the true bias
        gyro = imu[:, 4:7] - truth[:, 13:16]
        dt = np.diff(t)
        a_world = rot.apply(acc) + GRAVITY
        dv = np.sum(0.5 * (a_world[1:] + a_world[:-1]) * dt[:, None], axis=0)
        np.testing.assert_allclose(dv, truth[-1, 7:10] - truth[0, 7:10], atol=0.02)
        r = Rotation.identity()
        for k in range(len(dt)):
            r = r * Rotation.from_rotvec(0.5 * (gyro[k] + gyro[k + 1]) * dt[k])
        error = (rot[0].inv() * rot[-1]) * r.inv()
        assert np.rad2deg(error.magnitude()) < 0.5
        moving = np.linalg.norm(truth[:, 7:10], axis=1).max()
        assert moving > 0.05  # the hands actually move in this stretch


def test_cameras_have_their_own_clocks(small_session):
    session = load_session(small_session)
    left, right = (session.cameras[s].timestamps for s in ("left", "right"))
    assert abs(left[0] - right[0]) > 1.0  # different clock origins
    period = np.median(np.diff(left))
    assert abs(period - 1 / 29.97) < 1e-4
    offsets = yaml.safe_load((small_session / "ground_truth/truth.yaml").read_text())["clock_offsets"]
    phase = ((left[0] - offsets["left"]["camera_minus_true"]) - (right[0] - offsets["right"]["camera_minus_true"]))
    assert abs(phase) % period > 1e-3  # frames not aligned in true time either


def test_annotations_follow_the_motion(small_session):
    from umi2robot.synth.generate import _motion

    motion = _motion(SynthConfig(seed=4, seconds=30.0))
    hand = motion.hands["left"]
    kinds = {}
    for start, end, text in motion.steps:
        position, _, aperture = hand.evaluate(np.array([start, end]))
        kinds.setdefault(text, []).append((position[1] - position[0], aperture[1] - aperture[0]))
    assert all(da < -0.05 for _, da in kinds["grasp"])
    assert all(da > 0.05 for _, da in kinds["release"])
    assert all(dp[2] > 0.1 for dp, _ in kinds["lift"])
    assert {"reach", "fold one side over", "retreat"} <= set(kinds)
    items = [text for _, _, text in motion.items]
    assert len(items) >= 3 and all(i.startswith("fold the ") for i in items)
    # written in the session (left camera) clock and inside the recording
    session = load_session(small_session)
    left = session.cameras["left"].timestamps
    for seg in session.annotations.steps + session.annotations.items:
        assert left[0] - 0.1 <= seg.start < seg.end <= left[-1] + 0.1


def test_motion_speeds_are_human(tmp_path):
    from umi2robot.synth.generate import _motion

    motion = _motion(SynthConfig(seed=4, seconds=30.0))
    t = np.arange(0, 30, 1 / 200)
    for hand in motion.hands.values():
        pos, _, aperture = hand.evaluate(t)
        speed = np.linalg.norm(np.diff(pos, axis=0), axis=1) * 200
        assert 0.4 < speed.max() < 1.3
        assert (speed < 0.02).mean() > 0.1  # pauses
        assert pos[:, 2].min() > 0.0 and np.abs(pos[:, 0]).max() < 0.7
        assert aperture.min() < 0.015 and aperture.max() > 0.07


def test_a_workspace_scaled_for_another_robot():
    """workspace_scale shrinks the task into the table (y), keeps it across (x) and in height: the
    same motion, its keyframes moved, the tremor (≤ 1.5 mm a component) kept."""
    from umi2robot.synth.generate import _motion

    t = np.arange(0, 20, 1 / 50)
    plain, scaled = (_motion(SynthConfig(seed=4, seconds=20.0, workspace_scale=w)) for w in ((1.0, 1.0), (1.0, 0.7)))
    for side in plain.hands:
        p, q = plain.hands[side].evaluate(t)[0], scaled.hands[side].evaluate(t)[0]
        np.testing.assert_allclose(q, p * [1.0, 0.7, 1.0], atol=0.005)
        assert np.ptp(q[:, 1]) < 0.75 * np.ptp(p[:, 1])
    for bad in ((1.0, 0.1), 0.7):  # out of range; one number where two are meant
        with pytest.raises(ValueError, match="workspace_scale"):
            SynthConfig(workspace_scale=bad)


def test_garment_shift_moves_both_hands_and_the_scene_alike():
    """garment_shift s: at every grasp both hands are s further across the table (x), heights and
    depths kept; the scene's garments move as much, their sizes kept."""
    from umi2robot.synth.generate import _motion
    from umi2robot.synth.scene import FLAT_LAYER, build_scene

    motions = {s: _motion(SynthConfig(seed=4, seconds=8.0, garment_shift=s)) for s in (0.0, 0.12)}
    grasps = {s: [t for t, _, x in m.steps if x == "grasp"] for s, m in motions.items()}
    assert len(grasps[0.0]) == len(grasps[0.12]) >= 1
    for t_plain, t_moved in zip(grasps[0.0], grasps[0.12]):
        for side in ("left", "right"):
            p = motions[0.0].hands[side].evaluate(np.array([t_plain]))[0][0]
            q = motions[0.12].hands[side].evaluate(np.array([t_moved]))[0][0]
            np.testing.assert_allclose(q - p, [0.12, 0, 0], atol=0.004)  # tremor: ≤ 1.5 mm a component
    spec = {"dictionary": "DICT_4X4_50", "id": 0, "size": 0.16}
    quads = {s: [q.corners for q in build_scene(np.random.default_rng(1), spec, "default", 8.0, garment_shift=s)
                 if q.layer == FLAT_LAYER] for s in (0.0, 0.12)}
    assert len(quads[0.0]) == 3
    for plain, moved in zip(quads[0.0], quads[0.12]):
        np.testing.assert_allclose(moved - plain, np.broadcast_to([0.12, 0, 0], plain.shape), atol=1e-12)
    with pytest.raises(ValueError, match="garment shift"):
        SynthConfig(garment_shift=0.3)


def _digest(folder) -> dict[str, str]:
    return {str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(folder.rglob("*")) if p.is_file()}


def _pictures(folder, video: str) -> np.ndarray:
    return np.stack(list(read_frames(folder / video))).astype(int)


def test_same_seed_same_session(tmp_path):
    config = SynthConfig(seed=9, seconds=0.5, resolution=160)
    folders = [synthesize(tmp_path / "a", config), synthesize(tmp_path / "b", config, workers=1),
               synthesize(tmp_path / "c", SynthConfig(seed=10, seconds=0.5, resolution=160))]
    a, b = (_digest(f) for f in folders[:2])
    videos = {name for name in a if name.endswith(".mp4")}
    assert set(a) == set(b) and videos
    # every file but the videos byte for byte; libx264 does not give the same bytes for the same
    # pictures every time in a long-lived process (measured: about 1 encode in 10 here, the first
    # frame a few bytes apart, decoded up to 6 levels off in a pixel, 0.008 on average)
    assert {k: v for k, v in a.items() if k not in videos} == {k: v for k, v in b.items() if k not in videos}
    for video in sorted(videos):
        same, other = (np.abs(_pictures(folders[0], video) - _pictures(f, video)) for f in folders[1:])
        assert same.max() <= 12 and same.mean() < 0.1, video
        assert other.mean() > 5, video  # another seed is another session


def test_tag_occluded_preset_hides_the_world_tag(tmp_path):
    seen = {}
    for preset in ("default", "tag_occluded"):
        config = SynthConfig(seed=2, seconds=2.0, resolution=480, preset=preset)
        stream = load_session(synthesize(tmp_path / preset, config)).cameras["right"]
        camera, detector = _camera(stream), make_detector()
        seen[preset] = np.array([bool(detect_tags(g, camera, {0: 0.16}, detector))
                                 for g in read_frames(stream.video, gray=True)])
    t_true = stream.timestamps - stream.timestamps[0]
    hidden = (t_true > 0.3 * 2.0 + 0.05) & (t_true < 0.6 * 2.0 - 0.05)
    assert seen["default"][hidden].mean() > 0.5  # the tag would be in view ...
    assert not seen["tag_occluded"][hidden].any()  # ... but the cloth covers it
    outside = (t_true < 0.3 * 2.0 - 0.05) | (t_true > 0.6 * 2.0 + 0.05)
    np.testing.assert_array_equal(seen["tag_occluded"][outside], seen["default"][outside])
