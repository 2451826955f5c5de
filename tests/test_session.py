"""The UMI session format: a good session loads; each kind of bad input is named, all at once."""

from __future__ import annotations

import shutil
import subprocess
import sys
import time

import numpy as np
import pytest
import yaml

from umi2robot.session import SessionError, load_session, validate_session


@pytest.fixture
def session_copy(small_session, tmp_path):
    dst = tmp_path / "session"
    shutil.copytree(small_session, dst)
    return dst


def test_synthetic_session_loads(small_session):
    session = load_session(small_session)
    assert set(session.cameras) == {"left", "right"}
    for stream in session.cameras.values():
        assert np.all(np.diff(stream.timestamps) > 0)
        assert stream.imu.shape[1] == 7 and len(stream.imu) > 150 * 2  # ~200 Hz for 2 s
        assert stream.mask().shape == (320, 320)
    assert session.annotations.items and session.annotations.steps
    assert session.meta.synthetic


def test_every_problem_is_reported_once_with_its_file(session_copy):
    (session_copy / "calibration.yaml").write_text("cameras: [oops")
    frames = session_copy / "cameras/left/frames.csv"
    rows = frames.read_text().splitlines()
    rows[5], rows[6] = rows[6], rows[5]  # timestamps go backwards
    frames.write_text("\n".join(rows) + "\n")
    (session_copy / "cameras/right/imu.csv").unlink()
    problems = validate_session(session_copy)
    assert any("calibration.yaml: not valid YAML" in p for p in problems)
    assert any("frames.csv: timestamps do not strictly increase (first at row 6" in p for p in problems)
    assert any("imu.csv: IMU file is missing" in p for p in problems)
    assert len(problems) == 3
    with pytest.raises(SessionError, match="3 problem"):
        load_session(session_copy)


def test_truncated_video_and_wrong_resolution(session_copy):
    video = session_copy / "cameras/left/video.mp4"
    data = video.read_bytes()
    video.write_bytes(data[: len(data) // 2])
    calib = yaml.safe_load((session_copy / "calibration.yaml").read_text())
    calib["cameras"]["right"]["width"] = 960
    (session_copy / "calibration.yaml").write_text(yaml.safe_dump(calib))
    problems = validate_session(session_copy)
    assert any("cameras/left/video.mp4" in p and ("truncated" in p or "not a readable video" in p) for p in problems)
    assert any("video is 320x320 but calibration.yaml says 960x320" in p for p in problems)
    assert any("mask is 320x320, the camera is 960x320" in p for p in problems)


def test_missing_camera_and_schema_errors(session_copy):
    meta = yaml.safe_load((session_copy / "session.yaml").read_text())
    meta["cameras"] = [c for c in meta["cameras"] if c["side"] == "left"]
    meta["camera_count"] = 1
    (session_copy / "session.yaml").write_text(yaml.safe_dump(meta))
    problems = validate_session(session_copy)
    assert any("camera_count: Extra inputs are not permitted" in p for p in problems)
    meta.pop("camera_count")
    (session_copy / "session.yaml").write_text(yaml.safe_dump(meta))
    assert validate_session(session_copy) == [f"{session_copy / 'session.yaml'}: no right camera listed (a bimanual session needs both)"]


def test_annotations_outside_the_recording(session_copy):
    ann = yaml.safe_load((session_copy / "annotations.yaml").read_text())
    ann["steps"].append({"start": 1e6, "end": 1e6 + 1, "text": "grasp"})
    ann["items"].append({"start": 5.0, "end": 4.0, "text": "fold"})
    (session_copy / "annotations.yaml").write_text(yaml.safe_dump(ann))
    problems = validate_session(session_copy)
    assert any("ends (4.0) before it starts (5.0)" in p for p in problems)


def test_cli_validate_and_fast_help(small_session, session_copy):
    ok = subprocess.run([sys.executable, "-m", "umi2robot.cli", "validate", str(small_session)], capture_output=True, text=True)
    assert ok.returncode == 0 and "valid session" in ok.stdout
    (session_copy / "cameras/left/mask.png").unlink()
    bad = subprocess.run([sys.executable, "-m", "umi2robot.cli", "validate", str(session_copy)], capture_output=True, text=True)
    assert bad.returncode == 1 and "mask.png: gripper mask image is missing" in bad.stderr
    assert "Traceback" not in bad.stderr
    start = time.perf_counter()
    helped = subprocess.run([sys.executable, "-m", "umi2robot.cli", "--help"], capture_output=True, text=True)
    assert helped.returncode == 0 and "synth" in helped.stdout
    assert time.perf_counter() - start < 1.0
    heavy = subprocess.run([sys.executable, "-c", "import sys, umi2robot.cli; "
                            "print(sorted(m for m in ('torch', 'pycolmap', 'placo', 'rerun', 'cv2', 'pinocchio') if m in sys.modules))"],
                           capture_output=True, text=True)
    assert heavy.stdout.strip() == "[]"


def test_imu_noise_densities_are_in_the_calibration(small_session):
    calib = load_session(small_session).cameras["left"].calibration
    assert calib.imu_noise is not None and calib.imu_noise.rate == 200.0
