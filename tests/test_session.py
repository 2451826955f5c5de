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
    (i5, t5), (i6, t6) = rows[5].split(","), rows[6].split(",")
    rows[5], rows[6] = f"{i5},{t6}", f"{i6},{t5}"  # timestamps go backwards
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


def test_one_camera_sessions_and_schema_errors(session_copy):
    meta = yaml.safe_load((session_copy / "session.yaml").read_text())
    meta["cameras"] = [c for c in meta["cameras"] if c["side"] == "right"]
    meta["camera_count"] = 1
    (session_copy / "session.yaml").write_text(yaml.safe_dump(meta))
    problems = validate_session(session_copy)
    assert any("camera_count: Extra inputs are not permitted" in p for p in problems)
    meta.pop("camera_count")
    (session_copy / "session.yaml").write_text(yaml.safe_dump(meta))
    # a one-gripper session is valid, but its annotations must be on the clock of the camera it has
    assert validate_session(session_copy) == [f"{session_copy / 'session.yaml'}: annotation_clock is the left camera, "
                                              "which the session does not list (a one-gripper session's clock is its camera's)"]
    meta["annotation_clock"] = "right"
    (session_copy / "session.yaml").write_text(yaml.safe_dump(meta))
    ann = yaml.safe_load((session_copy / "annotations.yaml").read_text())
    offset = float(np.loadtxt(session_copy / "cameras/right/frames.csv", delimiter=",", skiprows=1)[0, 1]
              - np.loadtxt(session_copy / "cameras/left/frames.csv", delimiter=",", skiprows=1)[0, 1])
    for level in ("items", "steps"):
        for seg in ann[level]:
            seg["start"], seg["end"] = seg["start"] + offset, seg["end"] + offset
    (session_copy / "annotations.yaml").write_text(yaml.safe_dump(ann))
    assert validate_session(session_copy) == []
    assert list(load_session(session_copy).cameras) == ["right"]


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


def _edit(path, change):
    data = yaml.safe_load(path.read_text())
    change(data)
    path.write_text(yaml.safe_dump(data))


def _one_problem(session, *fragments):
    problems = validate_session(session, check_video=False)
    assert len(problems) == 1, problems
    assert all(f in problems[0] for f in fragments), problems[0]
    assert "Traceback" not in problems[0] and "\n" not in problems[0]


def test_files_that_are_not_files_are_one_sentence_each(session_copy, tmp_path):
    rng = np.random.default_rng(0)
    (session_copy / "session.yaml").write_bytes(rng.integers(0, 256, 4096, dtype=np.uint8).tobytes())
    _one_problem(session_copy, "session.yaml")
    (session_copy / "session.yaml").unlink()
    (session_copy / "session.yaml").mkdir()
    _one_problem(session_copy, "session.yaml: file is not a regular file")


def test_session_paths_stay_inside_the_session_folder(small_session, tmp_path):
    cases = {
        "imu folder": lambda s: (s / "cameras/left/imu.csv").unlink() or (s / "cameras/left/imu.csv").mkdir(),
        "device": lambda s: _edit(s / "session.yaml", lambda d: d["cameras"][0].update(imu="/dev/zero")),
        "parent": lambda s: _edit(s / "session.yaml", lambda d: d["cameras"][0].update(timestamps="../elsewhere.csv")),
        "link out": lambda s: (s / "cameras/left/imu.csv").unlink() or (s / "cameras/left/imu.csv").symlink_to("/etc/hostname"),
        "mask device": lambda s: _edit(s / "calibration.yaml", lambda d: d["cameras"]["left"].update(mask="../../../dev/zero")),
    }
    expected = {"imu folder": "IMU file is not a regular file", "device": "must be relative to the session folder",
                "parent": "leads outside the session folder", "link out": "leads outside the session folder",
                "mask device": "leads outside the session folder"}
    (tmp_path / "elsewhere.csv").write_text("frame_index,timestamp\n0,0.0\n")
    for name, damage in cases.items():
        copy = tmp_path / name.replace(" ", "_")
        shutil.copytree(small_session, copy)
        damage(copy)
        start = time.perf_counter()
        _one_problem(copy, expected[name])
        assert time.perf_counter() - start < 5.0  # /dev/zero is never read


@pytest.mark.parametrize("file, change, fragments", [
    ("calibration.yaml", lambda d: d["cameras"]["left"]["params"].__setitem__(0, float("nan")), ["cameras.left.params.0", "finite"]),
    ("calibration.yaml", lambda d: d["cameras"]["left"]["T_cam_tcp"].__setitem__(3, float("nan")), ["T_cam_tcp.3", "finite"]),
    ("calibration.yaml", lambda d: d["world_tag"].update(size=float("inf")), ["world_tag.size", "finite"]),
    ("calibration.yaml", lambda d: d["world_tag"].update(dictionary="DICT_9X9_1"), ["world_tag", "unknown tag dictionary"]),
    ("calibration.yaml", lambda d: d["world_tag"].update(id=50), ["world_tag", "tag id 50 is not in DICT_4X4_50"]),
    ("calibration.yaml", lambda d: d["cameras"]["right"]["finger_tags"].update(ids=[3, 3]), ["finger_tags", "two different ids"]),
    ("calibration.yaml", lambda d: d["cameras"]["left"]["params"].__setitem__(2, 5000.0), ["principal point", "outside"]),
    ("calibration.yaml", lambda d: d["cameras"]["left"]["params"].__setitem__(1, -1.0), ["focal lengths must be positive"]),
    ("calibration.yaml", lambda d: d["cameras"]["left"]["T_cam_tcp"].__setitem__(0, 40.0), ["T_cam_tcp", "not on a hand-held gripper"]),
    ("annotations.yaml", lambda d: d["items"][0].update(start=float("nan")), ["annotations.yaml", "items.0.start", "finite"]),
])
def test_numbers_must_be_finite_and_in_range(session_copy, file, change, fragments):
    _edit(session_copy / file, change)
    _one_problem(session_copy, file, *fragments)


def test_frame_index_must_count_up(session_copy):
    frames = session_copy / "cameras/right/frames.csv"
    rows = frames.read_text().splitlines()
    rows[3] = "7," + rows[3].split(",")[1]
    frames.write_text("\n".join(rows) + "\n")
    _one_problem(session_copy, "right/frames.csv", "frame_index must count 0, 1, 2", "row 4 has 7, expected 2")


def test_a_mapping_video_needs_its_camera_calibrated(session_copy):
    meta = yaml.safe_load((session_copy / "session.yaml").read_text())
    meta["mapping"] = {"video": "cameras/left/video.mp4", "timestamps": "cameras/left/frames.csv", "camera": "left"}
    (session_copy / "session.yaml").write_text(yaml.safe_dump(meta))
    session = load_session(session_copy)
    assert session.mapping.side == "left" and session.stream("mapping").calibration == session.cameras["left"].calibration
    meta["mapping"]["timestamps"] = "mapping/frames.csv"
    calib = yaml.safe_load((session_copy / "calibration.yaml").read_text())
    calib["cameras"].pop("left")
    meta["cameras"] = [c for c in meta["cameras"] if c["side"] == "right"]
    meta["annotation_clock"] = "right"
    (session_copy / "session.yaml").write_text(yaml.safe_dump(meta))
    (session_copy / "calibration.yaml").write_text(yaml.safe_dump(calib))
    (session_copy / "annotations.yaml").unlink()
    problems = validate_session(session_copy)
    assert any("no calibration for the left camera, which session.yaml says recorded the mapping video" in p for p in problems)
    assert any(p.endswith("mapping/frames.csv: frame timestamps file is missing") for p in problems), problems
