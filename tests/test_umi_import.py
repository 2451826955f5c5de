"""Real UMI recordings in: GoPro files we write are read back by both GPMF parsers; a synthetic
recording folder imports into a session that slam measures against its ground truth; UMI's own
calibration files convert, and a video of another size is refused in one sentence."""

from __future__ import annotations

import subprocess
import sys
from datetime import datetime, timezone
from fractions import Fraction
from pathlib import Path

import numpy as np
import pytest
import yaml

from umi2robot.gopro import probe_gopro, read_gopro_imu
from umi2robot.synth.gopro_files import ACCEL_SCALE, GYRO_SCALE, write_gopro_mp4

FIXTURES = Path(__file__).resolve().parents[2] / "shared" / "fixtures"


def test_the_gpmf_we_write_reads_back_with_both_parsers(tmp_path):
    rng = np.random.default_rng(1)
    t = np.arange(0, 3.0, 1 / 200)
    imu = np.column_stack([t, rng.normal(0, 2, (len(t), 3)) + [0, 9.81, 0], rng.normal(0, 0.5, (len(t), 3))])
    start = datetime(2026, 3, 4, 12, 30, 15, 400000, tzinfo=timezone.utc)
    path = tmp_path / "GX010007.MP4"
    write_gopro_mp4(path, (np.full((48, 64, 3), 2 * k, np.uint8) for k in range(90)), Fraction(30000, 1001), start,
                    "C3301234567890", imu)
    clip = probe_gopro(path)
    assert (clip.width, clip.height, len(clip.frame_times), clip.serial) == (64, 48, 90, "C3301234567890")
    assert clip.timecode == "12:30:15:12" and abs((clip.start - start).total_seconds()) <= 1 / 60
    ours = read_gopro_imu(path, clip)
    np.testing.assert_allclose(ours.t, t, atol=1e-9)
    np.testing.assert_allclose(ours.accel, imu[:, 1:4], atol=0.5 / ACCEL_SCALE + 1e-9)  # int16 steps
    np.testing.assert_allclose(ours.gyro, imu[:, 4:7], atol=0.5 / GYRO_SCALE + 1e-9)
    telemetry_parser = pytest.importorskip("telemetry_parser")
    rows = telemetry_parser.Parser(str(path)).normalized_imu()
    np.testing.assert_allclose(np.array([r["accl"] for r in rows]), ours.accel, atol=1e-9)
    np.testing.assert_allclose(np.deg2rad(np.array([r["gyro"] for r in rows])), ours.gyro, atol=1e-9)


@pytest.fixture(scope="module")
def imported(tmp_path_factory):
    root = tmp_path_factory.mktemp("umi")
    raw = root / "raw"
    cli = [sys.executable, "-m", "umi2robot.cli"]
    made = subprocess.run(cli + ["synth", str(raw), "--gopro", "--seconds", "4", "--resolution", "480", "--seed", "2",
                                 "--mapping", "4"], capture_output=True, text=True, timeout=300)
    assert made.returncode == 0, made.stderr
    run = subprocess.run(cli + ["import-umi", str(raw), "--out", str(root / "sessions")], capture_output=True, text=True,
                         timeout=300)
    assert run.returncode == 0, run.stderr
    sessions = sorted((root / "sessions").glob("umi-*"))
    assert len(sessions) == 1
    return raw, sessions[0], run.stdout


def test_a_recording_folder_imports_into_a_valid_session(imported):
    from umi2robot.session import load_session

    raw, session_dir, printed = imported
    session = load_session(session_dir)
    assert "GX010001.MP4 + GX010002.MP4" in printed and "measured in GX020001.MP4" in printed
    truth = yaml.safe_load((raw / "ground_truth" / "truth.yaml").read_text())
    spacing = truth["gripper"]["closed_spacing"]
    for side in ("left", "right"):
        calib = session.cameras[side].calibration
        assert (calib.width, calib.height) == (640, 480)  # GoPro's 4:3, videos not re-encoded
        assert abs(calib.finger_tag_spacing_closed - spacing) < 0.0005  # measured from the calibration video
        assert calib.finger_tags.ids == ((0, 1) if side == "left" else (6, 7))  # UMI: gripper g owns 6g, 6g + 1
        assert (session_dir / "cameras" / side / "video.mp4").stat().st_ino == (raw / f"GX01000{1 + (side == 'right')}.MP4").stat().st_ino
        kept = session_dir / "cameras" / side / "gripper_calibration.mp4"  # what the aperture range came from
        assert kept.stat().st_ino == (raw / f"gripper_calibration/GX02000{1 + (side == 'right')}.MP4").stat().st_ino
    # the mapping video (the left camera's, by its serial) is linked in with that camera's calibration
    assert session.mapping.side == "left" and session.mapping.video.stat().st_ino == (raw / "mapping/GX030001.MP4").stat().st_ino
    # the right camera's clock is the timecodes' offset: the truth says what is left of it
    right = session.cameras["right"].timestamps
    assert abs(truth["clock_offsets"]["right"]["camera_minus_session"]) <= 1 / 60
    assert abs(right[0]) < 1 / 29  # both started within a frame of each other
    # the IMU is the synthetic one (on the writer's 200 Hz grid), to the int16 steps GPMF stores
    imu = session.cameras["left"].imu
    assert np.all(np.diff(imu[:, 0]) > 0) and 9.0 < np.median(np.linalg.norm(imu[:, 1:4], axis=1)) < 10.6


@pytest.mark.slow  # slam on a whole recording (CI runs it: make test-slow)
def test_slam_on_the_imported_session_meets_the_native_bounds(imported, tmp_path):
    import shutil

    from slam.evaluate import evaluate
    from slam.pipeline import run_slam

    raw, session_dir, _ = imported
    session = tmp_path / "session"
    shutil.copytree(session_dir, session)
    shutil.copytree(raw / "ground_truth", session / "ground_truth")  # for the evaluation only
    report = run_slam(session, tmp_path / "slam").report
    assert all(g["failure"] is None for g in report["grippers"].values())
    mapping = report["mapping_video"]  # its keyframes joined the demo cameras' map
    assert mapping["used"] and mapping["map"] == "joint" and mapping["keyframes_in_map"] > 0.8, mapping
    assert mapping["frames"] == 240 and mapping["world_tag_frames"] > 100  # 4 s at 59.94 fps, all decoded
    result = evaluate(session, tmp_path / "slam")
    for side, g in result["grippers"].items():  # the bounds of the native 480 px test (test_slam.py)
        assert g["ate_abs_rmse_mm"] < 15.0 and g["ate_se3_rmse_mm"] < 8.0, (side, g)
        assert g["rotation_rmse_deg"] < 2.0 and g["aperture_rmse_mm"] < 2.0, (side, g)
    assert result["time_offset_error_ms"] < 30.0
    # the timecodes' offset is given (± a frame of each camera) and only refined by the motion within it
    sync = report["time_sync"]
    assert sync["given_offset_s"] == 0.0 and abs(sync["given_uncertainty_s"] - np.hypot(1 / 59.94, 1 / 59.94)) < 1e-6
    assert sync["method"].startswith("the given offset") and abs(report["time_offset_s"]["right"]) <= 3 * sync["given_uncertainty_s"]


def test_problems_are_one_sentence_each(imported, tmp_path):
    from umi2robot.umi_import import UmiImportError, cameras_from_tags, plan_import, read_cameras, scan

    raw, _, _ = imported
    lonely = tmp_path / "lonely"
    lonely.mkdir()
    (lonely / "GX010001.MP4").symlink_to(raw / "GX010001.MP4")
    (lonely / "GX030001.MP4").symlink_to(raw / "GX010002.MP4")
    cameras = yaml.safe_load((raw / "cameras.yaml").read_text())
    other = dict(cameras)
    other["C3399999999R"] = other.pop(next(s for s, c in cameras.items() if c["side"] == "right"))
    (tmp_path / "cameras.yaml").write_text(yaml.safe_dump(other))
    recordings, unreadable = scan(lonely)
    plan = plan_import(recordings, read_cameras(tmp_path / "cameras.yaml"), "cameras.yaml")
    assert not plan.demos and not unreadable
    assert any("GX030001.MP4: camera serial" in p and "is not in cameras.yaml" in p for p in plan.problems)
    assert any("GX010001.MP4: no video of the right camera" in p for p in plan.problems)
    with pytest.raises(UmiImportError, match="sees no gripper's finger-tag pair in ≥ 80 %"):
        cameras_from_tags(recordings, lambda clip: {0: 0.3, 1: 0.1})
    (tmp_path / "bad.yaml").write_text("C33: {side: up}")
    with pytest.raises(UmiImportError, match="bad.yaml: camera C33: give side: left or side: right"):
        read_cameras(tmp_path / "bad.yaml")


def test_without_cameras_yaml_the_finger_tags_tell_the_sides(imported, tmp_path):
    import shutil

    raw, session_dir, _ = imported
    bare = tmp_path / "bare"
    shutil.copytree(raw, bare, ignore=shutil.ignore_patterns("cameras.yaml", "ground_truth"))
    run = subprocess.run([sys.executable, "-m", "umi2robot.cli", "import-umi", str(bare), "--out", str(tmp_path / "s")],
                         capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stderr
    assert "is the left hand's (gripper 0): tags 0+1: 100 %" in run.stdout  # the decision with its evidence
    imported_again = next((tmp_path / "s").glob("umi-*"))
    assert (imported_again / "session.yaml").read_text() == (session_dir / "session.yaml").read_text()


@pytest.mark.skipif(not (FIXTURES / "umi").exists(), reason="UMI fixtures not found")
def test_umis_calibration_files_convert():
    from umi2robot.fisheye import Fisheye
    from umi2robot.geometry import pose7_to_matrix
    from umi2robot.umi_files import CalibrationFilesError, load_umi_calibration

    calib = load_umi_calibration(FIXTURES / "umi")
    assert (calib.width, calib.height) == (2704, 2028)
    assert calib.params[:4] == pytest.approx([796.8544625226342, 796.8544625226342, 1354.4265245977356, 1011.4847310011687])
    assert calib.finger_tags(1) == (6, 7) and calib.tag_size(6) == 0.016 and calib.tag_size(13) == 0.16
    R = pose7_to_matrix(np.array(calib.T_cam_imu))[:3, :3]
    np.testing.assert_allclose(R, [[-1, 0, 0], [0, 0, -1], [0, -1, 0]], atol=0.01)  # UMI's Tbc, inverted
    # a half-size proxy of the same mode: the same rays through the scaled intrinsics
    full = Fisheye(2704, 2028, tuple(calib.params))
    half = Fisheye(1352, 1014, tuple(calib.for_video(1352, 1014, "proxy")[0]))
    points = np.array([[0.1, -0.2, 1.0], [-0.5, 0.3, 0.8], [0.02, 0.01, 0.5]])
    np.testing.assert_allclose((half.project(points) + 0.5) * 2 - 0.5, full.project(points), atol=1e-6)
    mask = calib.mask_image(1352, 1014, "proxy")
    assert mask.shape == (1014, 1352) and 0.05 < (mask == 0).mean() < 0.4 and mask[10, 676] == 255
    with pytest.raises(CalibrationFilesError, match="848x480 but the intrinsics .* are for 2704x2028"):
        calib.for_video(848, 480, "max-heromode.mp4")


@pytest.mark.slow  # slam on a whole recording (CI runs it: make test-slow)
def test_convert_takes_a_recording_folder_and_resumes(imported, tmp_path):
    from umi2robot.dataset import LeRobotV3

    raw, _, _ = imported
    command = [sys.executable, "-m", "umi2robot.cli", "convert", str(raw), "--out", str(tmp_path / "ds"),
               "--codec", "h264", "--resolution", "64"]
    first = subprocess.run(command, capture_output=True, text=True, timeout=300)
    assert first.returncode == 0, first.stderr
    assert "GX010001.MP4 + GX010002.MP4 →" in first.stdout  # which demos became which session
    episodes = LeRobotV3(tmp_path / "ds").episodes
    assert episodes and all(e["umi2robot/session"].endswith("GX010001-GX010002") for e in episodes)
    again = subprocess.run(command, capture_output=True, text=True, timeout=300)
    assert again.returncode == 0 and "resumed" in again.stderr  # re-importing changes nothing


def test_annotations_land_on_the_session_clock(imported, tmp_path):
    from umi2robot.session import load_session

    raw, _, _ = imported
    (tmp_path / "notes.csv").write_text(
        "start,end,text,level,video\n"
        "0.5,3.0,fold the red shirt,item,GX010001.MP4\n"
        "2026-01-01T10:00:01.5Z,2026-01-01T10:00:02.5Z,grasp,step,\n"
        "100,101,after the end,step,GX010002.MP4\n")
    run = subprocess.run([sys.executable, "-m", "umi2robot.cli", "import-umi", str(raw), "--out", str(tmp_path / "s"),
                          "--annotations", str(tmp_path / "notes.csv")], capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stderr
    session = load_session(next((tmp_path / "s").glob("umi-*")))
    assert [(s.start, s.end, s.text) for s in session.annotations.items] == [(0.5, 3.0, "fold the red shirt")]
    assert [(s.start, s.end, s.text) for s in session.annotations.steps] == [(1.5, 2.5, "grasp")]  # absolute time
    (tmp_path / "bad.csv").write_text("start,end,text,level\n1,2,grasp,phase\n")
    bad = subprocess.run([sys.executable, "-m", "umi2robot.cli", "import-umi", str(raw), "--out", str(tmp_path / "t"),
                          "--annotations", str(tmp_path / "bad.csv")], capture_output=True, text=True, timeout=300)
    assert bad.returncode == 1 and "bad.csv: segment 1: level must be item or step" in bad.stderr


def test_a_square_view_keeps_every_ray(imported, tmp_path):
    from umi2robot.fisheye import Fisheye
    from umi2robot.session import load_session
    from umi2robot.umi_import import SquareView

    params = [796.85, 796.85, 1354.43, 1011.48, -0.022, -0.019, 0.0017, -0.00017]  # UMI's 2.7K lens
    view = SquareView(2704, 2028, 960)
    full, square = Fisheye(2704, 2028, tuple(params)), Fisheye(960, 960, tuple(view.intrinsics(params)))
    points = np.array([[0.1, -0.2, 1.0], [-0.3, 0.3, 0.8], [0.02, 0.01, 0.5], [0.4, 0.1, 0.6]])
    (x0, y0), s = view.corner, view.scale
    np.testing.assert_allclose((full.project(points) - [x0, y0] + 0.5) * s - 0.5, square.project(points), atol=1e-6)
    raw, _, _ = imported
    run = subprocess.run([sys.executable, "-m", "umi2robot.cli", "import-umi", str(raw), "--out", str(tmp_path / "s"),
                          "--resolution", "240"], capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stderr
    session = load_session(next((tmp_path / "s").glob("umi-*")))  # validated: video size and frame count match
    assert session.cameras["left"].calibration.width == 240 and session.cameras["left"].mask().shape == (240, 240)


@pytest.mark.slow  # slam on a whole recording (CI runs it: make test-slow)
def test_a_one_gripper_recording_converts_to_one_arm_episodes(tmp_path):
    """UMI's single-arm setup: one camera, so one-camera sessions; slam, retarget and convert take
    them, the TCP agrees with the ground truth, and the other arm's dimensions are masked."""
    from umi2robot.dataset import LeRobotV3
    from umi2robot.geometry import read_tum

    raw = tmp_path / "raw"
    cli = [sys.executable, "-m", "umi2robot.cli"]
    made = subprocess.run(cli + ["synth", str(raw), "--gopro", "--grippers", "right", "--seconds", "3", "--resolution",
                                 "320", "--seed", "4", "--mapping", "0"], capture_output=True, text=True, timeout=300)
    assert made.returncode == 0, made.stderr
    run = subprocess.run(cli + ["convert", str(raw), "--out", str(tmp_path / "ds"), "--codec", "h264", "--resolution", "64"],
                         capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stderr
    assert "GX010002.MP4 →" in run.stdout and "right: camera C33" in run.stdout
    ds = LeRobotV3(tmp_path / "ds")
    assert ds.video_keys == ["observation.images.right_wrist"]
    episode = ds.episode(0)
    names = ds.features["action"]["names"]
    assert all(m == (not n.startswith("left_")) for n, m in zip(names, episode["mask.action"][0]))
    start = ds.episodes[0]["umi2robot/session_start_s"]
    t, pose7 = read_tum(raw / "ground_truth" / "right_tcp.tum")
    truth = np.stack([np.interp(start + episode["timestamp"], t, pose7[:, i]) for i in range(3)], axis=1)
    error = np.linalg.norm(episode["umi.right.tcp_pose"][:, :3] - truth, axis=1)
    assert np.sqrt(np.mean(error ** 2)) < 0.015  # the 320 px bound of the native tests


@pytest.mark.slow  # slam on a whole recording (CI runs it: make test-slow)
@pytest.mark.skipif(not (FIXTURES / "gopro").exists(), reason="GoPro fixtures not found")
def test_slam_on_a_real_gopro_clip_says_what_it_could_not_do(tmp_path):
    """GoPro's own sample clip (a walk outdoors: no tags, no gripper, a GoPro Max, one camera): it
    imports as a one-camera session once intrinsics for its 848x480 mode are given, and slam
    finishes on the IMU-only path, saying what it could not measure. The intrinsics below are an
    assumption for the test (a ~100° lens), not a calibration of that camera."""
    import json
    import shutil

    raw, calibration = tmp_path / "raw", tmp_path / "calibration"
    raw.mkdir(), calibration.mkdir()
    (raw / "GX010001.MP4").symlink_to(FIXTURES / "gopro" / "max-heromode.mp4")
    for name in ("aruco_config.yaml", "gopro9_maxlens_imu.yaml", "gopro_intrinsics_2_7k.json"):
        shutil.copy(FIXTURES / "umi" / name, calibration / name)
    (calibration / "mask.json").write_text(json.dumps({"resolution": [480, 848]}))  # no gripper in view
    cameras = tmp_path / "cameras.yaml"
    cameras.write_text("C3353424500199: {side: right, gripper: 1, finger_tag_spacing_closed: 0.035}\n")
    cli = [sys.executable, "-m", "umi2robot.cli"]
    command = cli + ["import-umi", str(raw), "--out", str(tmp_path / "sessions"), "--cameras", str(cameras),
                     "--calibration", str(calibration)]
    refused = subprocess.run(command, capture_output=True, text=True, timeout=120)
    assert refused.returncode == 1 and "848x480 but the intrinsics" in refused.stderr and "Traceback" not in refused.stderr
    (calibration / "gopro_intrinsics_2_7k.json").write_text(json.dumps({
        "image_width": 848, "image_height": 480, "intrinsic_type": "FISHEYE",
        "intrinsics": {"focal_length": 330.0, "aspect_ratio": 1.0, "principal_pt_x": 423.5, "principal_pt_y": 239.5,
                       **{f"radial_distortion_{k}": 0.0 for k in range(1, 5)}}}))
    imported = subprocess.run(command, capture_output=True, text=True, timeout=120)
    assert imported.returncode == 0, imported.stderr
    session = next((tmp_path / "sessions").glob("umi-20191118T154435-*"))  # timecode 15:44:35:10, creation date
    slam = subprocess.run(cli + ["slam", str(session), "--out", str(tmp_path / "slam")], capture_output=True, text=True,
                          timeout=300)
    assert slam.returncode == 0, slam.stderr
    report = json.loads((tmp_path / "slam" / "report.json").read_text())
    right = report["grippers"]["right"]
    assert right["failure"] is None and right["video_frames"] == 315 and report["time_sync"]["method"] == "none (one camera)"
    assert right["scale_source"].startswith("IMU") and right["world_tag_frames"] == 0
    events = " | ".join(right["events"])
    assert "world tag never seen" in events and "finger tags never seen: no aperture measured" in events
    assert "T_cam_imu or the intrinsics are likely not this camera's" in events  # a HERO9 calibration on a Max
    assert "right_aperture" in (tmp_path / "slam" / "grippers.csv").read_text().splitlines()[0]
    apertures = np.loadtxt(tmp_path / "slam" / "grippers.csv", delimiter=",", skiprows=1, usecols=2)
    assert np.isnan(apertures).all()  # never measured, never made up
