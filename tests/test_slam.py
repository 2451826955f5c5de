"""slam/: the whole pipeline against ground truth on a short session, and its parts on their own."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys

import numpy as np
import pytest

from slam.aperture import aperture_track
from slam.pipeline import _states, run_slam
from slam.sync import clock_offset
from slam.tags import TagObservation, tag_object_points
from slam.world import align_to_tag, triangulate_rays
from umi2robot.geometry import pose7_to_matrix
from umi2robot.session import FingerTags, SessionError
from umi2robot.synth.generate import SynthConfig, fisheye_for, synthesize
from umi2robot.trajectory import INTERPOLATED, LOST, TRACKED, resample_poses


@pytest.fixture(scope="module")
def slam_session(tmp_path_factory):
    root = tmp_path_factory.mktemp("slam")
    session = synthesize(root / "s", SynthConfig(seed=2, seconds=4.0, resolution=480))
    report = run_slam(session, root / "out", workers=2)
    return session, root / "out", report


def test_pipeline_recovers_both_grippers(slam_session):
    from slam.evaluate import evaluate

    session, out, report = slam_session
    for side in ("left", "right"):
        assert report["grippers"][side]["failure"] is None
        assert report["grippers"][side]["posed_fraction"] > 0.95
        assert report["grippers"][side]["scale_source"].startswith("world tag")
        assert abs(report["grippers"][side]["scale_agreement_imu_vs_tag"]) < 0.03  # two independent scales
        assert report["grippers"][side]["gravity_vs_tag_normal_deg"] < 2.0
    result = evaluate(session, out)
    for side, g in result["grippers"].items():
        assert g["ate_abs_rmse_mm"] < 15.0, (side, g)  # 480 px, 4 s: the 960 px figures are in the benchmark
        assert g["ate_se3_rmse_mm"] < 8.0
        assert g["rotation_rmse_deg"] < 2.0
        assert g["aperture_rmse_mm"] < 2.0
        assert g["tracked_fraction"] > 0.95
    assert result["time_offset_error_ms"] < 30.0
    for name in ("left.tum", "right.tum", "grippers.csv", "left_frames.csv", "report.json"):
        assert (out / name).exists()


def test_output_feeds_retargeting(slam_session):
    from retarget.pipeline import Retargeter
    from umi2robot.embodiment import load_embodiment
    from umi2robot.trajectory import load_trajectory

    _, out, _ = slam_session
    result = Retargeter(load_embodiment("x2w")).run(load_trajectory(out))
    assert result.report["reach_rate_both"] > 0.9


def _tag(x: float, depth: float, tag_id: int) -> TagObservation:
    T = np.eye(4)
    T[:3, 3] = [x * 1.01, 0.03 * 1.01, depth * 1.01]  # PnP distance off by 1 %, direction exact
    return TagObservation(tag_id, np.zeros((4, 2)), T, 0.1)


def test_aperture_from_tag_rays_with_depth_gate_and_gaps():
    tags = FingerTags(ids=(1, 2), size=0.016)
    truth = np.array([0.0, 0.02, 0.04, 0.06, 0.08, 0.09])
    frames = [{1: _tag(-(a + 0.035) / 2, 0.072, 1), 2: _tag((a + 0.035) / 2, 0.072, 2)} for a in truth]
    frames[2] = {1: frames[2][1]}  # one finger tag hidden
    frames[3][2] = _tag(0.03, 0.09, 2)  # a detection at the wrong depth
    track = aperture_track(frames, tags, closed_spacing=0.035)
    np.testing.assert_allclose(track.aperture[[0, 1, 4, 5]], truth[[0, 1, 4, 5]], atol=1e-12)
    assert track.measured.tolist() == [True, True, False, False, True, True]
    np.testing.assert_allclose(track.aperture[2:4], [0.04, 0.06], atol=1e-12)  # linear across the gap
    assert 0 < track.confidence[2] < 1 and track.confidence[0] == 1


def test_se3_resampling_and_tracking_states():
    from scipy.spatial.transform import Rotation

    t = np.array([0.0, 1 / 30, 2 / 30, 10 / 30])
    poses = np.repeat(np.eye(4)[None], 4, axis=0)
    poses[:, 0, 3] = [0.0, 0.1, 0.2, 1.0]
    poses[1, :3, :3] = Rotation.from_rotvec([0, 0, 0.2]).as_matrix()
    grid = np.array([-0.01, 0.5 / 30, 5 / 30, 11 / 30])
    out, inside = resample_poses(t, poses, grid)
    assert inside.tolist() == [False, True, True, False]
    np.testing.assert_allclose(out[1, 0, 3], 0.05)
    np.testing.assert_allclose(Rotation.from_matrix(out[1, :3, :3]).as_rotvec(), [0, 0, 0.1], atol=1e-12)
    states = _states(t, grid, fps=30, max_gap=10)
    assert states.tolist() == [LOST, TRACKED, INTERPOLATED, LOST]
    assert _states(t, grid, fps=30, max_gap=5).tolist()[2] == LOST


def test_clock_offset_from_speed_profiles():
    rng = np.random.default_rng(0)
    t = np.arange(0, 20, 1 / 30)
    bumps = sum(np.exp(-((t - c) / 0.3) ** 2) for c in rng.uniform(1, 19, 12))
    pos = np.stack([np.cumsum(bumps) / 30, np.zeros_like(t), np.zeros_like(t)], axis=1)
    offset_true = 37.123
    t_b = t - offset_true + 0.011  # camera b: another clock, and frames not aligned with a's
    pos_b = np.stack([np.interp(t_b + offset_true, t, pos[:, 0]), np.zeros_like(t), np.zeros_like(t)], axis=1)
    offset, peak = clock_offset(t, pos, t_b, pos_b)
    assert abs(offset - offset_true) < 5e-3 and peak > 0.9  # a sixth of a frame


def test_tag_alignment_recovers_the_similarity():
    camera = fisheye_for(480)
    rng = np.random.default_rng(1)
    s_true, t_true = 0.25, np.array([0.3, -0.1, 0.5])
    corners_world = tag_object_points(0.16)
    poses, detections = [], {}
    for k in range(12):  # cameras above the tag, looking down at it; the map is the world scaled by 1/s
        T_world_cam = pose7_to_matrix(np.array([*rng.uniform(-0.2, 0.2, 2), 0.4, 1.0, 0.0, 0.0, 0.0]))
        T_cam_world = np.linalg.inv(T_world_cam)
        detections[k] = camera.project(corners_world @ T_cam_world[:3, :3].T + T_cam_world[:3, 3])
        T_map_cam = T_world_cam.copy()
        T_map_cam[:3, 3] = (T_world_cam[:3, 3] - t_true) / s_true
        poses.append(T_map_cam)
    alignment = align_to_tag(np.array(poses), detections, camera, 0.16)
    assert abs(alignment.scale - s_true) < 1e-6
    np.testing.assert_allclose(alignment.t, t_true, atol=1e-6)
    assert alignment.corner_residual < 1e-6
    d = np.array([[1.0, 0, 0], [0, 1.0, 0]])
    np.testing.assert_allclose(triangulate_rays(np.array([[0, 0, 0], [1, -1, 0]]), d), [1, 0, 0], atol=1e-12)


def test_bad_sessions_get_one_clear_message(slam_session, tmp_path):
    session, _, _ = slam_session
    broken = tmp_path / "broken"
    shutil.copytree(session, broken)
    video = broken / "cameras/right/video.mp4"
    video.write_bytes(video.read_bytes()[:2000])
    with pytest.raises(SessionError, match="right/video.mp4"):
        run_slam(broken, tmp_path / "out")
    done = subprocess.run([sys.executable, "-m", "umi2robot.cli", "slam", str(broken), "--out", str(tmp_path / "o")],
                          capture_output=True, text=True)
    assert done.returncode == 1 and "right/video.mp4" in done.stderr and "Traceback" not in done.stderr


def test_no_world_tag_is_reported_not_guessed(tmp_path):
    session = synthesize(tmp_path / "notag", SynthConfig(seed=4, seconds=2.0, resolution=320, world_tag=False))
    done = subprocess.run([sys.executable, "-m", "umi2robot.cli", "slam", str(session), "--out", str(tmp_path / "o")],
                          capture_output=True, text=True)
    assert done.returncode == 2
    assert "no world tag" in done.stderr and "IMU gives metric scale" in done.stderr
    report = json.loads((tmp_path / "o/report.json").read_text())
    assert all(g["failure"] for g in report["grippers"].values())
    assert (tmp_path / "o/left.tum").exists()  # partial result written, every frame marked lost
