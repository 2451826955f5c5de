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
from umi2robot.session import FingerTags, SessionError, load_session
from umi2robot.synth.generate import SynthConfig, fisheye_for, synthesize
from umi2robot.trajectory import INTERPOLATED, LOST, TRACKED, UNCERTAIN, load_trajectory, resample_poses


@pytest.fixture(scope="module")
def slam_session(tmp_path_factory):
    root = tmp_path_factory.mktemp("slam")
    session = synthesize(root / "s", SynthConfig(seed=2, seconds=4.0, resolution=480))
    report = run_slam(session, root / "out", workers=2).report
    return session, root / "out", report


def test_pipeline_recovers_both_grippers(slam_session):
    from slam.evaluate import evaluate

    session, out, report = slam_session
    for side in ("left", "right"):
        assert report["grippers"][side]["failure"] is None
        assert report["grippers"][side]["posed_fraction"] > 0.95
        assert report["grippers"][side]["scale_source"].startswith("world tag")
        assert report["grippers"][side]["map"] == "joint"  # both cameras localise into one map
        assert abs(report["grippers"][side]["scale_agreement_imu_vs_tag"]) < 0.03  # two independent scales
        assert report["grippers"][side]["gravity_vs_tag_normal_deg"] < 2.0
    result = evaluate(session, out)
    for side, g in result["grippers"].items():
        assert g["ate_abs_rmse_mm"] < 15.0, (side, g)  # 480 px, 4 s: the 960 px figures are in the benchmark
        assert g["ate_se3_rmse_mm"] < 8.0
        assert g["rotation_rmse_deg"] < 2.0
        assert g["aperture_rmse_mm"] < 2.0
        # at 480 px a few frames' sigma tops the 5 mm bound: posed, but `uncertain` rather than tracked
        assert g["tracked_fraction"] > 0.85
        states = report["grippers"][side]["grid_states"]
        assert states["tracked"] + states["uncertain"] >= 0.95 * report["grid"]["frames"]
    assert result["inter_gripper_rmse_mm"] < 15.0
    assert result["time_offset_error_ms"] < 30.0
    for name in ("left.tum", "right.tum", "grippers.csv", "left_frames.csv", "report.json"):
        assert (out / name).exists()


def test_position_sigma_is_honest_and_written(slam_session):
    """Each posed frame's TCP position sigma (PnP information, the map points' own triangulation
    error, the scale's uncertainty): the true error within 2 sigma on (nearly) every tracked frame,
    and not so loose it says nothing (the median sigma within 3x the RMS error)."""
    from slam.evaluate import evaluate

    session, out, _ = slam_session
    trajectory = load_trajectory(out)
    for side, g in evaluate(session, out)["grippers"].items():
        assert g["within_2_sigma"] >= 0.95, (side, g)
        assert g["median_position_sigma_mm"] < 3 * g["ate_abs_rmse_mm"], (side, g)
        sigma = trajectory.hands[side].position_sigma
        assert np.isfinite(sigma[trajectory.hands[side].valid]).all()
    header = (out / "grippers.csv").read_text().splitlines()[0]
    assert "left_position_sigma_mm" in header and "right_position_sigma_mm" in header


@pytest.mark.slow  # a hard case's own session through slam (CI runs it: make test-slow)
def test_a_weak_view_is_uncertain_not_tracked(tmp_path):
    """The left camera looks at a plain board for 2.8 s (preset textureless: as few as 6 PnP
    inliers). Its poses there wander by up to 24 cm; they were marked tracked, and their speeds
    broke the clock sync (3 s off). Now their sigma is over the bound: `uncertain`, said, and left
    out of the clock estimate and the IMU fit; no frame still marked tracked is 10 mm off."""
    from slam.evaluate import evaluate

    session = synthesize(tmp_path / "s", SynthConfig(seed=1, seconds=8.0, resolution=480, preset="textureless"))
    report = run_slam(session, tmp_path / "out").report
    said = [e for e in report["grippers"]["left"]["events"] if e.startswith("uncertain pose")]
    result = evaluate(session, tmp_path / "out")
    assert result["time_offset_error_ms"] < 5.0
    for side, g in result["grippers"].items():
        assert g["max_error_mm"] < 10.0, (side, g)
    assert said and report["grippers"]["left"]["grid_states"]["uncertain"] >= 15, report["grippers"]["left"]
    assert abs(report["grippers"]["left"]["scale_agreement_imu_vs_tag"]) < 0.02  # was 21 %: the weak poses bent it


@pytest.mark.slow  # a hard case's own session through slam (CI runs it: make test-slow)
def test_a_rolling_shutter_is_measured_and_undone(slam_session, tmp_path):
    """Rows read top to bottom over 15 ms (preset rolling_shutter). The poses absorb most of it, so
    the PnP residuals show ~2 ms; a trial correction gives their ratio and the readout, and the
    points are moved to their frame's middle-row instant. A global-shutter session shows none."""
    _, _, normal = slam_session
    assert not any("rolling shutter" in e for g in normal["grippers"].values() for e in g["events"])
    session = synthesize(tmp_path / "s", SynthConfig(seed=1, seconds=4.0, resolution=480, preset="rolling_shutter"))
    report = run_slam(session, tmp_path / "out").report
    for side, g in report["grippers"].items():
        assert 9.0 < g.get("rolling_shutter_corrected_ms", 0.0) < 21.0, (side, g.get("rolling_shutter_corrected_ms"))
        assert any(e.startswith("rolling shutter: rows read over") for e in g["events"])
        assert abs(g["rolling_shutter_readout_ms"]) < 5 * g["rolling_shutter_sigma_ms"] + 0.5  # none left to see


@pytest.mark.slow  # a hard case's own session through slam (CI runs it: make test-slow)
def test_a_look_at_a_bare_wall_is_said(tmp_path):
    """The right camera, raised, looks across the room at a bare far wall for 2 s (preset
    plain_wall): the stretch is said (weakly localised or uncertain) and no frame still marked
    tracked is 10 mm off."""
    from slam.evaluate import evaluate

    session = synthesize(tmp_path / "s", SynthConfig(seed=1, seconds=6.0, resolution=480, preset="plain_wall"))
    report = run_slam(session, tmp_path / "out").report
    events = report["grippers"]["right"]["events"]
    assert any(e.startswith(("weakly localised", "uncertain pose")) for e in events), events
    for side, g in evaluate(session, tmp_path / "out")["grippers"].items():
        assert g["max_error_mm"] < 10.0, (side, g)


@pytest.mark.slow  # a hard case's own session through slam (CI runs it: make test-slow)
def test_auto_exposure_is_tracked_through_and_said(tmp_path):
    """Both cameras' brightness swings 0.6x-1.6x every 3 s (preset auto_exposure). KLT assumes a
    point keeps its grey level: tracked as recorded, a quarter of the frames were uncertain and the
    worst 6.5 mm off (8 s, 480 px); at a normalised brightness every frame is posed and accurate.
    How many of them slam calls tracked rather than uncertain (its sigma over 5 mm in a weak stretch)
    depends on the encode: libx264 does not give the same bytes on every machine, or every run, and
    over 8 runs here a camera had 0.63, 0.84, 0.88 or 1.0 of its frames tracked (known weak: the
    uncertain stretches are honest, their poses 2.5-2.7 mm RMSE, but a robust tracker keeps them)."""
    from slam.evaluate import evaluate

    session = synthesize(tmp_path / "s", SynthConfig(seed=1, seconds=8.0, resolution=480, preset="auto_exposure"))
    report = run_slam(session, tmp_path / "out").report
    trajectory = load_trajectory(tmp_path / "out")
    for side, g in evaluate(session, tmp_path / "out", states=(TRACKED, UNCERTAIN))["grippers"].items():
        posed = np.isin(trajectory.hands[side].state, (TRACKED, UNCERTAIN)).mean()
        assert posed > 0.98 and g["tracked_fraction"] > 0.5, (side, posed, g)
        assert g["max_error_mm"] < 10.0 and g["ate_abs_rmse_mm"] < 4.0, (side, g)
        assert any(e.startswith("image brightness swings") for e in report["grippers"][side]["events"])


def test_a_covered_camera_is_marked_lost_not_guessed(slam_session, tmp_path):
    """Half a second of black frames (the lens covered): those frames must not come out as tracked,
    the report must say so, and what is still marked tracked must be as accurate as before."""
    from slam.evaluate import evaluate
    from umi2robot.video import VideoWriter, read_frames

    session, _, _ = slam_session
    covered = tmp_path / "covered"
    shutil.copytree(session, covered)
    frames = list(read_frames(session / "cameras/left/video.mp4"))
    with VideoWriter(covered / "cameras/left/video.mp4", 30) as writer:
        for k, frame in enumerate(frames):
            writer.write(np.zeros_like(frame) if 50 <= k < 65 else frame)
    report = run_slam(covered, tmp_path / "out").report
    left = report["grippers"]["left"]
    assert left["failure"] is None and report["grippers"]["right"]["failure"] is None
    trajectory = load_trajectory(tmp_path / "out")
    own = np.loadtxt(covered / "cameras/left/frames.csv", delimiter=",", skiprows=1)[:, 1]
    dark = (trajectory.t >= own[50]) & (trajectory.t <= own[64])  # the left camera's clock is the session clock
    assert dark.sum() >= 14 and not (trajectory.hands["left"].state[dark] == TRACKED).any()
    # left.tum has a line only where there is a pose: a TUM reader never sees a made-up one
    from umi2robot.geometry import read_tum

    t_tum, _ = read_tum(tmp_path / "out/left.tum")
    assert len(t_tum) == trajectory.hands["left"].valid.sum() < len(trajectory)
    # left.tracked.tum: only what was measured, so a TUM-only tool scores no interpolated pose
    t_tracked, _ = read_tum(tmp_path / "out/left.tracked.tum")
    np.testing.assert_allclose(t_tracked, trajectory.t[trajectory.hands["left"].valid
                                                       & (trajectory.hands["left"].state == TRACKED)], atol=1e-6)
    assert any(e.startswith(("lost", "interpolated")) for e in left["events"])
    assert any(e.startswith("finger tags not seen") for e in left["events"])
    result = evaluate(covered, tmp_path / "out")
    assert result["grippers"]["left"]["frames_evaluated"] > 30
    assert result["grippers"]["left"]["ate_abs_rmse_mm"] < 15.0  # the same bound as the uncovered session
    assert result["inter_gripper_rmse_mm"] < 15.0


def test_frozen_frames_are_found_and_not_posed(slam_session, tmp_path):
    """15 frames of the left video repeat the one before them (preset frozen_frames) while the hand
    moves: they are found, left unposed and said, and no tracked frame is far off; a normal video has
    none (its held-still moments look alike but the IMU and the next frame say they are real)."""
    import yaml

    from slam.evaluate import evaluate

    _, _, normal = slam_session
    assert all(g["frozen_frames"] == 0 for g in normal["grippers"].values())
    session = synthesize(tmp_path / "frozen", SynthConfig(seed=2, seconds=4.0, resolution=480, preset="frozen_frames"))
    report = run_slam(session, tmp_path / "out").report
    left = report["grippers"]["left"]
    assert left["frozen_frames"] == 15 and report["grippers"]["right"]["frozen_frames"] == 0
    assert any(e.startswith("frozen video (each frame repeats the one before; not posed)") for e in left["events"])
    start, stop = yaml.safe_load((session / "ground_truth/truth.yaml").read_text())["frozen_frames"]["left"]
    own = np.loadtxt(session / "cameras/left/frames.csv", delimiter=",", skiprows=1)[:, 1]
    trajectory = load_trajectory(tmp_path / "out")
    inside = (trajectory.t > own[start]) & (trajectory.t < own[stop - 1])
    assert inside.sum() >= 12 and not (trajectory.hands["left"].state[inside] == TRACKED).any()
    assert (trajectory.hands["left"].state[inside] == INTERPOLATED).all()  # bridged by the IMU, not lost
    assert any(e.startswith("bridged by the IMU") for e in left["events"])
    from umi2robot.geometry import read_tum

    t_truth, truth = read_tum(session / "ground_truth/left_tcp.tum")
    hand = trajectory.hands["left"]
    tracked = hand.state == TRACKED
    error = np.linalg.norm(hand.T_world_tcp[tracked, :3, 3] - np.stack(
        [np.interp(trajectory.t[tracked], t_truth, truth[:, i]) for i in range(3)], axis=1), axis=1)
    assert error.max() < 0.010  # the bound: no frame marked tracked more than 10 mm off
    assert evaluate(session, tmp_path / "out")["grippers"]["left"]["ate_abs_rmse_mm"] < 15.0


@pytest.mark.slow  # a hard case's own session through slam (CI runs it: make test-slow)
def test_intrinsics_of_another_unit_are_said(slam_session, tmp_path):
    """calibration.yaml with another unit's intrinsics (focal +0.8 %, principal point off by a few px,
    k1 +0.004; preset miscalibrated): reprojection error hardly moves, but the IMU and the world tag
    no longer agree on scale, and the report says the calibration is likely off. A correct one does not."""
    import yaml

    _, _, normal = slam_session
    assert not any("disagree on scale" in e for g in normal["grippers"].values() for e in g["events"])
    session = synthesize(tmp_path / "mis", SynthConfig(seed=1, seconds=6.0, resolution=480, preset="miscalibrated"))
    given = yaml.safe_load((session / "calibration.yaml").read_text())["cameras"]["left"]["params"]
    true = yaml.safe_load((session / "ground_truth/calibration.yaml").read_text())["cameras"]["left"]["params"]
    assert given[0] == pytest.approx(true[0] * 1.008) and given[4] == pytest.approx(true[4] + 0.004)
    report = run_slam(session, tmp_path / "out").report
    said = [e for g in report["grippers"].values() for e in g["events"] if "disagree on scale" in e]
    assert said and all("intrinsics (or T_cam_imu, or the tag's size) are likely off" in e for e in said)


def test_a_split_map_is_said(slam_session, tmp_path):
    """Cameras that end up in maps of their own (here: no links between the two cameras) share the
    world frame only through the tag: each says so, and the tag still puts them in one frame."""
    from slam.evaluate import evaluate
    from slam.mapping import MappingConfig
    from slam.pipeline import SlamConfig

    session, _, _ = slam_session
    report = run_slam(session, tmp_path / "out", SlamConfig(mapping=MappingConfig(cross_pairs=0))).report
    for side, g in report["grippers"].items():
        assert g["failure"] is None and g["map"] == "own"
        assert any(e.startswith("map split: this camera's keyframes did not join") for e in g["events"]), g["events"]
    # a camera alone in its map sees the tag in few views: its frames are posed but uncertain (the
    # scale is known to ~1 %), and both are scored
    assert evaluate(session, tmp_path / "out", (TRACKED, UNCERTAIN))["inter_gripper_rmse_mm"] < 15.0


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


def test_pnp_covariance_matches_its_scatter_and_skips_what_the_lens_cannot_see():
    """The centre's covariance from 50 points seen with 0.5 px noise predicts the scatter of the
    true PnP solutions (cv2's, over 200 noise draws) within 30 %; a point behind the lens (NaN
    projection: it stopped a benchmark session) is left out instead of failing the SVD."""
    import cv2

    from slam.uncertainty import pnp_covariance

    camera = fisheye_for(480)
    rng = np.random.default_rng(0)
    points = rng.uniform([-1, -1, 1], [1, 1, 3], (50, 3))
    pixels = camera.project(points)
    undistorted = lambda uv: cv2.fisheye.undistortPoints(uv.reshape(-1, 1, 2), camera.K, camera.D)  # noqa: E731
    centres = []
    for _ in range(200):
        noisy = pixels + rng.normal(0, 0.5, pixels.shape)
        ok, rvec, tvec = cv2.solvePnP(points, undistorted(noisy), np.eye(3), None, flags=cv2.SOLVEPNP_ITERATIVE)
        R = cv2.Rodrigues(rvec)[0]
        centres.append(-R.T @ tvec.ravel())
    scatter = np.sqrt(np.sum(np.var(centres, axis=0)))
    noisy = pixels + rng.normal(0, 0.5, pixels.shape)
    with_behind = pnp_covariance(camera, np.eye(4), np.vstack([points, [[0, 0, -1.0]]]), np.vstack([noisy, [[240, 240]]]))
    predicted = np.sqrt(np.trace(with_behind[3:, 3:]))
    assert np.isfinite(with_behind).all() and 0.7 < predicted / scatter < 1.3, (predicted, scatter)


def test_the_imu_bridges_a_gap_in_the_poses(slam_session):
    """Half a second of the left camera's true poses taken out mid-motion (as frozen frames leave
    them): SE(3) interpolation misses the motion by centimetres, the IMU's bridge (gyro rotation and
    twice-integrated accelerometer, pinned to the poses at both ends) follows it to a millimetre."""
    import yaml

    from slam.inertial import bridge_gaps
    from umi2robot.geometry import pose7_to_matrix, read_tum

    session, _, _ = slam_session
    stream = load_session(session).stream("left")
    offset = yaml.safe_load((session / "ground_truth/truth.yaml").read_text())["clock_offsets"]["left"]["camera_minus_session"]
    t_truth, pose7 = read_tum(session / "ground_truth/left_camera.tum")
    truth, _ = resample_poses(t_truth + offset, pose7_to_matrix(pose7), stream.timestamps)
    bias = np.loadtxt(session / "ground_truth/left_imu_truth.csv", delimiter=",", skiprows=1)[:, 10:13].mean(axis=0)
    for start in (40, 60, 80):
        holed = truth.copy()
        holed[start:start + 15] = np.nan
        bridged, mask = bridge_gaps(stream.timestamps, holed, stream.imu, stream.calibration.imu_in_camera,
                                    np.array([0.0, 0.0, -9.81]), bias, 30)
        assert mask.sum() == 15 and np.isfinite(bridged).all()
        kept = np.isfinite(holed).all(axis=(1, 2))
        linear, _ = resample_poses(stream.timestamps[kept], holed[kept], stream.timestamps)
        imu_error = np.linalg.norm(bridged[mask, :3, 3] - truth[mask, :3, 3], axis=1).max()
        linear_error = np.linalg.norm(linear[mask, :3, 3] - truth[mask, :3, 3], axis=1).max()
        assert imu_error < 0.001 and linear_error > 10 * imu_error, (start, imu_error, linear_error)
        holed[start:start + 31] = np.nan  # longer than the bridge may reach: left as it was
        assert not bridge_gaps(stream.timestamps, holed, stream.imu, np.eye(4), np.zeros(3), bias, 30)[1].any()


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
    # the grid's first time is often the clock camera's first frame itself: tracked, not lost
    assert _states(t, np.array([0.0, 1 / 30, 10 / 30]), fps=30, max_gap=10).tolist() == [TRACKED, TRACKED, INTERPOLATED]


def test_events_say_what_happened_to_a_gripper():
    from slam.events import gripper_events

    t = np.arange(300) / 30.0
    states = np.array([TRACKED] * 300, dtype=object)
    states[100:106] = INTERPOLATED
    states[250:] = LOST
    inliers = np.full(300, 200)
    inliers[30:60] = 25  # a second of weak localisation
    inliers[200:205] = 30  # too short to mention
    world = np.ones(300, bool)
    world[50:250] = False  # over six seconds without the world tag
    world[260:270] = False  # a third of a second: the tag leaves the view all the time
    aperture = np.ones(300, bool)
    aperture[10:40] = False
    events = gripper_events(t, states, t[:280], inliers[:280], world[:280], aperture[:280])
    assert events == [
        "outside this camera's recording (no video there): 9.33-9.97 s (20 frames)",
        "lost (no pose): 8.33-9.30 s (30 frames)",
        "interpolated across a tracking gap: 3.33-3.50 s (6 frames)",
        "weakly localised (as few as 25 PnP inliers, textureless or fast view): 1.00-1.97 s (30 frames)",
        "world tag not seen: 1.67-8.30 s (200 frames)",
        "finger tags not seen, aperture interpolated: 0.33-1.30 s (30 frames)",
    ]
    assert gripper_events(t, np.array([TRACKED] * 300, dtype=object), t, np.full(300, 200), world | True,
                          aperture | True) == []
    sigma = np.full(300, 0.002)
    sigma[120:150] = np.linspace(0.006, 0.012, 30)
    states = np.where(sigma > 0.005, UNCERTAIN, TRACKED).astype(object)
    assert gripper_events(t, states, t, np.full(300, 200), world | True, aperture | True, sigma, 0.005) == [
        "uncertain pose (position sigma up to 12 mm, over the 5 mm a tracked frame may have; a weak view): "
        "4.00-4.97 s (30 frames), 30 of them uncertain"]
    states[[160, 162, 163]] = UNCERTAIN  # a few frames 0.3 s on: the same stretch, said once
    sigma[[160, 162, 163]] = 0.02
    assert gripper_events(t, states, t, np.full(300, 200), world | True, aperture | True, sigma, 0.005) == [
        "uncertain pose (position sigma up to 20 mm, over the 5 mm a tracked frame may have; a weak view): "
        "4.00-5.43 s (44 frames), 33 of them uncertain"]


def _bumpy_track(times, centres, shift=0.0):
    bumps = sum(np.exp(-((times - c - shift) / 0.3) ** 2) for c in centres)
    return np.stack([np.cumsum(bumps) / 30, np.zeros_like(times), np.zeros_like(times)], axis=1)


def test_clock_offset_from_speed_profiles_and_when_not_to_trust_it():
    rng = np.random.default_rng(0)
    t = np.arange(0, 20, 1 / 30)
    centres = rng.uniform(1, 19, 12)
    pos = _bumpy_track(t, centres)
    offset_true = 37.123
    t_b = t - offset_true + 0.011  # camera b: another clock, and frames not aligned with a's
    together = _bumpy_track(t_b + offset_true, centres)
    free = clock_offset(t, pos, t_b, together)
    assert abs(free.offset - offset_true) < 5e-3 and free.peak > 0.9 and not free.ambiguous  # a sixth of a frame
    # a given offset 50 ms off (timecodes, ± 50 ms) is refined onto the motion's peak
    refined = clock_offset(t, pos, t_b, together, prior=offset_true + 0.05, prior_uncertainty=0.05)
    # (combined with it by their uncertainties: the motion's 2 ms outweighs the given 50 ms): the issue's ≤ 1 ms
    assert refined.source == "refined" and abs(refined.offset - offset_true) < 1e-3 and abs(refined.offset - free.offset) < 1e-4
    # one hand steadying: nothing to correlate, and the estimate says so; a given offset is kept
    still = np.stack([1e-4 * rng.normal(size=len(t)), np.zeros_like(t), np.zeros_like(t)], axis=1)
    assert clock_offset(t, pos, t_b, still).ambiguous
    kept = clock_offset(t, pos, t_b, still, prior=offset_true + 0.05, prior_uncertainty=0.05)
    assert kept.source == "given" and kept.offset == offset_true + 0.05
    # hands taking turns (each moves 1.2 s after the other): the free estimate is confidently wrong by
    # the turn, which speed alone cannot tell; a given offset is not replaced by it
    # with measurement noise, the stated uncertainty holds the error (and is not vacuous)
    for seed in range(5):
        noise = np.random.default_rng(seed).normal(0, 0.003, (2, len(t), 3))
        noisy = clock_offset(t, pos + noise[0], t_b, together + noise[1])
        assert abs(noisy.offset - offset_true) <= 2 * noisy.uncertainty < 0.02, (seed, noisy)
    turns = _bumpy_track(t_b + offset_true, centres, shift=1.2)
    assert abs(clock_offset(t, pos, t_b, turns).offset - (offset_true - 1.2)) < 0.01
    assert clock_offset(t, pos, t_b, turns, prior=offset_true, prior_uncertainty=0.02).offset == offset_true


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
    poses = np.array(poses)
    alignment = align_to_tag([(poses, detections, camera)], 0.16)
    assert abs(alignment.scale - s_true) < 1e-6
    np.testing.assert_allclose(alignment.t, t_true, atol=1e-6)
    assert alignment.corner_residual < 1e-6
    # two cameras in one map: each sees the tag in half the frames, their rays meet in the same corners
    halves = [(poses, {k: c for k, c in detections.items() if k % 2 == i}, camera) for i in (0, 1)]
    joint = align_to_tag(halves, 0.16)
    assert abs(joint.scale - s_true) < 1e-6 and joint.views == 12
    assert align_to_tag(halves[:1], 0.16, min_views=7) is None  # 6 views are too few for 7
    d = np.array([[1.0, 0, 0], [0, 1.0, 0]])
    np.testing.assert_allclose(triangulate_rays(np.array([[0, 0, 0], [1, -1, 0]]), d), [1, 0, 0], atol=1e-12)


def test_coarse_to_fine_tags_equal_full_image_detection(tmp_path):
    """The 960 px search runs on a downscaled image; the corners must still be the full image's,
    and the edge refinement on a stored crop must equal the refinement on the whole frame."""
    from slam.observe import camera_model
    from slam.tags import REFINE_MARGIN, detect_tags, find_tag_corners, make_detector, refine_tag_pose, tag_crop
    from umi2robot.session import load_session
    from umi2robot.video import read_frames

    session = load_session(synthesize(tmp_path / "s", SynthConfig(seed=0, seconds=0.4, resolution=960)))
    detector, camera = make_detector(), camera_model(session, "left")
    compared = refined = 0
    for gray in read_frames(session.cameras["left"].video, gray=True):
        corners, ids, _ = detector.detectMarkers(gray)
        full = {int(i): c.reshape(4, 2) for c, i in zip(corners, ids.ravel())}
        found = dict(find_tag_corners(gray, detector))
        assert found.keys() == full.keys() and {1, 2} <= full.keys()  # the two finger tags, maybe the world tag
        for i in full:
            np.testing.assert_allclose(found[i], full[i], atol=1e-3)
            compared += 1
        world = {o.id: o for o in detect_tags(gray, camera, {0: 0.16}, detector)}
        if 0 in world:
            crop, origin = tag_crop(gray, world[0].corners, REFINE_MARGIN)
            np.testing.assert_allclose(refine_tag_pose(crop, world[0], camera, 0.16, origin=origin).corners,
                                       refine_tag_pose(gray, world[0], camera, 0.16).corners, atol=1e-3)
            refined += 1
    assert compared >= 24 and refined >= 4


def test_gravity_frame_puts_z_up_and_the_first_camera_at_the_origin():
    from scipy.spatial.transform import Rotation

    from slam.world import gravity_frame

    R_map = Rotation.from_euler("xyz", [30, -20, 50], degrees=True).as_matrix()  # map ← world, unknown to slam
    g_map = R_map @ np.array([0, 0, -9.81])
    T0 = np.eye(4)
    T0[:3, :3] = R_map @ Rotation.from_euler("x", 120, degrees=True).as_matrix()  # camera tilted down
    T0[:3, 3] = [0.4, -0.2, 1.1]
    s, R, t = gravity_frame(2.0, g_map, T0)
    np.testing.assert_allclose(R @ g_map, [0, 0, -9.81], atol=1e-9)
    np.testing.assert_allclose(s * R @ T0[:3, 3] + t, 0, atol=1e-12)
    axis = R @ T0[:3, 2]  # the optical axis points along +x in the horizontal plane
    assert axis[0] > 0 and abs(axis[1]) < 1e-9
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)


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


def test_without_world_tag_the_imu_makes_one_metric_gravity_aligned_frame(tmp_path):
    from slam.evaluate import evaluate
    from umi2robot.geometry import read_tum, umeyama

    session = synthesize(tmp_path / "notag", SynthConfig(seed=4, seconds=3.0, resolution=480, world_tag=False))
    report = run_slam(session, tmp_path / "o").report
    for g in report["grippers"].values():
        assert g["failure"] is None and g["map"] == "joint"
        assert g["scale_source"].startswith("IMU")
    result = evaluate(session, tmp_path / "o")
    for side, g in result["grippers"].items():
        assert g["ate_se3_rmse_mm"] < 5.0 and g["scale_error_pct"] < 2.0, (side, g)  # measured 0.6-1.2 mm, 0.3-0.5 %
    assert result["inter_gripper_rmse_mm"] < 10.0  # one frame for both grippers without the tag (measured 3 mm)
    # the world frame's z is up: the rotation onto the truth's (tag) frame is about z only
    estimate = load_trajectory(tmp_path / "o")
    t, pose7 = read_tum(session / "ground_truth/left_tcp.tum")
    truth, inside = resample_poses(t, pose7_to_matrix(pose7), estimate.t)
    ok = inside & (estimate.hands["left"].state == TRACKED)
    _, R, _ = umeyama(estimate.hands["left"].T_world_tcp[ok, :3, 3], truth[ok, :3, 3], with_scale=False)
    assert np.degrees(np.arccos(np.clip(R[2, 2], -1, 1))) < 2.0


def test_neither_world_tag_nor_imu_is_reported_not_guessed(tmp_path):
    session = synthesize(tmp_path / "bare", SynthConfig(seed=4, seconds=3.0, resolution=480, world_tag=False, imu=False))
    done = subprocess.run([sys.executable, "-m", "umi2robot.cli", "slam", str(session), "--out", str(tmp_path / "o")],
                          capture_output=True, text=True)
    assert done.returncode == 2
    assert "no world tag" in done.stderr and "cannot be metric" in done.stderr
    report = json.loads((tmp_path / "o/report.json").read_text())
    assert all(g["failure"] for g in report["grippers"].values())
    assert (tmp_path / "o/left.tum").exists()  # partial result written, every frame marked lost
    trajectory = load_trajectory(tmp_path / "o")
    assert len(trajectory) > 80 and not any(h.valid.any() for h in trajectory.hands.values())


def test_slam_is_repeatable_byte_for_byte_and_quiet(slam_session, tmp_path):
    import re

    session, out, _ = slam_session
    again = tmp_path / "again"
    run = subprocess.run([sys.executable, "-m", "umi2robot.cli", "slam", str(session), "--out", str(again)],
                         capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stderr
    glog = [line for line in (run.stdout + run.stderr).splitlines() if re.match(r"[IWE]\d{8} ", line)]
    assert not glog, glog[:3]  # COLMAP's log only with --verbose
    for name in ("left.tum", "right.tum", "grippers.csv", "left_frames.csv", "right_frames.csv"):
        assert (again / name).read_bytes() == (out / name).read_bytes(), name


def test_clock_alignment_says_when_the_motion_cannot_tell(tag_session, tmp_path):
    """align_clocks on the true camera poses: the hands moving together give the true offset; the
    right hand held still gives no clear peak, and the report says so unless the session gives its
    offset (timecodes), which is then kept."""
    import yaml

    from slam.aperture import ApertureTrack
    from slam.clocks import align_clocks
    from slam.pipeline import CameraResult
    from umi2robot.geometry import read_tum
    from umi2robot.session import load_session

    session_dir = tmp_path / "s"
    shutil.copytree(tag_session, session_dir)
    truth = yaml.safe_load((session_dir / "ground_truth/truth.yaml").read_text())
    true_offset = -truth["clock_offsets"]["right"]["camera_minus_session"]

    def results(session, still: bool):
        out = {}
        for side, stream in session.cameras.items():
            _, pose7 = read_tum(session_dir / f"ground_truth/{side}_camera.tum")
            T = pose7_to_matrix(pose7)
            if still and side == "right":
                T = np.repeat(T[:1], len(T), axis=0)
                T[:, :3, 3] += np.random.default_rng(0).normal(0, 2e-5, (len(T), 3))
            n = len(stream.timestamps)
            out[side] = CameraResult(side, stream.timestamps, T, ApertureTrack(np.zeros(n), np.ones(n, bool), np.ones(n)))
        return out

    session = load_session(session_dir)
    offsets, sync, events = align_clocks(session, results(session, still=False))
    assert abs(offsets["right"] - true_offset) < 0.01 and not sync["ambiguous"] and events["right"] == []
    offsets, sync, events = align_clocks(session, results(session, still=True))
    assert sync["ambiguous"] and any(e.startswith("clock offset not trustworthy") for e in events["right"]), (sync, events)
    meta = yaml.safe_load((session_dir / "session.yaml").read_text())
    meta["cameras"][1].update(clock_offset=float(true_offset), clock_uncertainty=0.02)
    (session_dir / "session.yaml").write_text(yaml.safe_dump(meta))
    session = load_session(session_dir)
    offsets, sync, events = align_clocks(session, results(session, still=True))
    assert offsets["right"] == true_offset and sync["method"].startswith("the given offset (") and events["right"] == []


@pytest.mark.slow  # a hard case's own session through slam (CI runs it: make test-slow)
@pytest.mark.parametrize("preset", ["one_hand_still", "turns"])
def test_hands_that_do_not_move_alike(preset, tmp_path):
    """One hand steadying: its camera, held still, triangulates none of its own tracks (no parallax),
    yet its keyframes join the map through the other camera; their mapped features, carried along by
    the flow, pose it, though not well enough to call tracked. Hands taking turns: the motion alone would be confidently wrong by a turn, so
    a session that knows its offset (timecodes, as import-umi writes it) keeps it, refined, never
    further off than it was given; one that does not says so."""
    import yaml

    from slam.evaluate import evaluate

    session = synthesize(tmp_path / "s", SynthConfig(seed=4, seconds=6.0, resolution=320, preset=preset))
    report = run_slam(session, tmp_path / "free").report
    assert any(e.startswith("clock offset not trustworthy") for e in report["grippers"]["right"]["events"]), report
    truth = yaml.safe_load((session / "ground_truth/truth.yaml").read_text())
    meta = yaml.safe_load((session / "session.yaml").read_text())
    given = -truth["clock_offsets"]["right"]["camera_minus_session"] + 0.012  # a timecode is good to a frame or so
    meta["cameras"][1].update(clock_offset=float(given), clock_uncertainty=1 / 60)
    (session / "session.yaml").write_text(yaml.safe_dump(meta))
    report = run_slam(session, tmp_path / "out").report
    result = evaluate(session, tmp_path / "out", (TRACKED, UNCERTAIN))
    assert result["time_offset_error_ms"] < 13.0  # never worse than what was given
    if preset == "one_hand_still":  # posed, 15-35 mm off (a constant offset): uncertain, and said, not tracked
        still = report["grippers"]["right"]
        assert still["failure"] is None and still["grid_states"]["tracked"] == 0, still
        assert any("posed only from the other camera's map points" in e for e in still["events"])
        assert "imu_scale_uncertainty" not in still  # a still hand's IMU cannot scale: no fit
        assert result["grippers"]["right"]["max_error_mm"] < 50.0, result


@pytest.mark.parametrize("preset", ["turns", pytest.param("one_hand_still", marks=pytest.mark.slow)])
def test_a_tap_of_the_grippers_sets_the_clocks(preset, tmp_path):
    """Without timecodes and without common motion, two taps of the grippers together (sync_tap: an
    impact both IMUs feel at the same instants) give the offset to a few ms, with its uncertainty;
    the hands' motion then refines it only within that."""
    from slam.evaluate import evaluate
    from slam.sync import impact_offset

    session = synthesize(tmp_path / "s", SynthConfig(seed=4, seconds=6.0, resolution=320, preset=preset, sync_tap=True))
    report = run_slam(session, tmp_path / "out").report
    sync = report["time_sync"]
    assert sync["method"].startswith("the IMUs' common impact") and sync["impacts"]["pairings"] == 2, sync
    error = evaluate(session, tmp_path / "out")["time_offset_error_ms"]
    assert error < 5.0 and error <= 2000 * sync["uncertainty_s"], (error, sync)
    # the same motion without the taps: no impact pairs up, and the motion's estimate is said to be weak
    imus = [np.loadtxt(session / f"cameras/{s}/imu.csv", delimiter=",", skiprows=1) for s in ("left", "right")]
    untapped = synthesize(tmp_path / "u", SynthConfig(seed=4, seconds=6.0, resolution=320, preset=preset), render=False)
    plain = [np.loadtxt(untapped / f"cameras/{s}/imu.csv", delimiter=",", skiprows=1) for s in ("left", "right")]
    assert impact_offset(*imus) is not None and impact_offset(*plain) is None