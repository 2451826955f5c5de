"""The on-disk UMI session format: loader and validator (layout documented in docs/session_format.md).

    SESSION/
      session.yaml        id, cameras (two, or one for a one-gripper recording: name, side, video,
                          timestamps, optional imu), annotation clock, optional mapping video
      calibration.yaml    world tag; per side: OPENCV_FISHEYE intrinsics, T_cam_tcp, T_cam_imu,
                          finger tags, gripper mask image
      annotations.yaml    items (e.g. "fold the red shirt") and fine-grained steps, with time ranges
      <camera files>      video (any container/codec PyAV reads), frames.csv, imu.csv, mask.png
      ground_truth/       synthetic sessions only; no stage reads it

`validate_session` returns every problem it finds, one sentence each naming the file;
`load_session` raises `SessionError` with all of them. Every number must be finite and in its
range, every path must name a regular file inside the session folder, and no file is read past
its size limit, so a hostile or broken session is refused before any stage runs.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np
import yaml
from pydantic import BaseModel, Field, ValidationError, model_validator

from umi2robot.config_files import StrictModel
from umi2robot.geometry import pose7_to_matrix
from umi2robot.video import VideoError, probe_video

SIDES = ("left", "right")
# OpenCV's predefined ArUco / AprilTag dictionaries and how many tags each holds.
ARUCO_DICTIONARIES = {
    **{f"DICT_{b}X{b}_{n}": n for b in (4, 5, 6, 7) for n in (50, 100, 250, 1000)},
    "DICT_ARUCO_ORIGINAL": 1024, "DICT_APRILTAG_16h5": 30, "DICT_APRILTAG_25h9": 35, "DICT_APRILTAG_36h10": 2320,
    "DICT_APRILTAG_36h11": 587, "DICT_ARUCO_MIP_36h12": 250,
}
MAX_YAML_BYTES = 16 * 2**20
MAX_CSV_BYTES = 2 * 2**30  # an IMU file of many hours at 200 Hz
MAX_IMAGE_BYTES = 64 * 2**20


class SessionError(ValueError):
    """A session that cannot be used; the message lists every problem found."""


def _tag_ids_exist(dictionary: str, ids) -> None:
    if dictionary not in ARUCO_DICTIONARIES:
        raise ValueError(f"unknown tag dictionary {dictionary!r}; use one of OpenCV's: {', '.join(ARUCO_DICTIONARIES)}")
    for i in ids:
        if i >= ARUCO_DICTIONARIES[dictionary]:
            raise ValueError(f"tag id {i} is not in {dictionary} (ids 0–{ARUCO_DICTIONARIES[dictionary] - 1})")


class CameraEntry(StrictModel):
    name: str = Field(min_length=1, max_length=200)  # e.g. the camera's serial number
    side: Literal["left", "right"]
    video: str
    timestamps: str  # CSV: frame_index,timestamp (seconds, this camera's clock)
    imu: str | None = None  # CSV: timestamp,ax,ay,az,gx,gy,gz (m/s^2, rad/s, IMU frame)
    # The clock, where it is known (e.g. from timecodes): this camera's time + clock_offset is the
    # annotation clock camera's time, to ± clock_uncertainty (1 sigma). Without an uncertainty slam
    # estimates the offset from the motion; with one it only refines it inside that window.
    clock_offset: float = Field(0.0, ge=-86400, le=86400)
    clock_uncertainty: float | None = Field(None, gt=0, le=60)


class MappingEntry(StrictModel):
    """A slow video of the scene (UMI's mapping video), recorded with one of the wrist cameras."""

    video: str
    timestamps: str  # CSV: frame_index,timestamp (seconds, its own clock: slam only needs the order)
    camera: Literal["left", "right"]  # whose calibration (intrinsics, mask) it was recorded with


class SessionMeta(StrictModel):
    format_version: Literal[1] = 1
    session_id: str = Field(min_length=1, max_length=200)
    cameras: list[CameraEntry] = Field(min_length=1, max_length=2)
    annotation_clock: Literal["left", "right"] = "left"  # annotation times are in this camera's clock
    mapping: MappingEntry | None = None
    synthetic: bool = False


class TagSpec(StrictModel):
    dictionary: str = "DICT_4X4_50"
    id: int = Field(ge=0)
    size: float = Field(gt=0, le=2.0)  # metres, black border edge

    @model_validator(mode="after")
    def _known_tag(self):
        _tag_ids_exist(self.dictionary, [self.id])
        return self


class FingerTags(StrictModel):
    dictionary: str = "DICT_4X4_50"
    ids: tuple[int, int]  # (left finger, right finger) as seen in the image
    size: float = Field(gt=0, le=0.2)
    expected_depth: float = Field(0.072, gt=0, le=1.0)  # metres from the camera; detections off this depth are rejected
    depth_tolerance: float = Field(0.008, gt=0, le=1.0)

    @model_validator(mode="after")
    def _known_tags(self):
        if min(self.ids) < 0 or self.ids[0] == self.ids[1]:
            raise ValueError(f"finger tag ids {list(self.ids)} must be two different ids ≥ 0")
        _tag_ids_exist(self.dictionary, self.ids)
        return self


class ImuNoiseSpec(StrictModel):
    """Continuous-time noise densities (as Kalibr writes them) and the IMU rate."""

    accel_noise_density: float = Field(gt=0)  # m/s^2/sqrt(Hz)
    gyro_noise_density: float = Field(gt=0)  # rad/s/sqrt(Hz)
    accel_random_walk: float = Field(gt=0)  # m/s^3/sqrt(Hz)
    gyro_random_walk: float = Field(gt=0)  # rad/s^2/sqrt(Hz)
    rate: float = Field(gt=0, le=100_000)  # Hz


class CameraCalibration(StrictModel):
    model: Literal["OPENCV_FISHEYE"]
    width: int = Field(gt=0, le=16384)
    height: int = Field(gt=0, le=16384)
    params: list[float] = Field(min_length=8, max_length=8)  # fx fy cx cy k1 k2 k3 k4 (COLMAP order)
    T_cam_tcp: list[float] = Field(min_length=7, max_length=7)
    T_cam_imu: list[float] = Field(min_length=7, max_length=7)
    finger_tags: FingerTags
    mask: str  # PNG, same size as the video: 255 where the scene is visible, 0 on the gripper / outside the lens
    finger_tag_spacing_closed: float = Field(ge=0, le=0.5)  # tag-centre distance (m) when the gripper is closed
    imu_noise: ImuNoiseSpec | None = None
    readout_s: float | None = Field(None, ge=0, le=0.1)  # rolling shutter: first to last row (None: global or unknown)

    @property
    def tcp_in_camera(self) -> np.ndarray:
        """T_cam_tcp as a 4x4 matrix."""
        return pose7_to_matrix(np.array(self.T_cam_tcp))

    @property
    def imu_in_camera(self) -> np.ndarray:
        """T_cam_imu as a 4x4 matrix."""
        return pose7_to_matrix(np.array(self.T_cam_imu))

    @model_validator(mode="after")
    def _plausible(self):
        fx, fy, cx, cy = self.params[:4]
        if fx <= 0 or fy <= 0:
            raise ValueError(f"params: focal lengths must be positive (fx {fx}, fy {fy})")
        if not (0 <= cx <= self.width and 0 <= cy <= self.height):
            raise ValueError(f"params: principal point ({cx}, {cy}) lies outside the {self.width}x{self.height} image")
        for field in ("T_cam_tcp", "T_cam_imu"):
            pose = getattr(self, field)
            if not abs(np.linalg.norm(pose[3:]) - 1.0) <= 1e-6:
                raise ValueError(f"{field} must end in a unit quaternion (qx qy qz qw)")
            if not np.linalg.norm(pose[:3]) <= 2.0:
                raise ValueError(f"{field}: a translation of {np.linalg.norm(pose[:3]):.3g} m is not on a hand-held gripper")
        return self


class Calibration(StrictModel):
    world_tag: TagSpec | None = None
    cameras: dict[Literal["left", "right"], CameraCalibration]


class Segment(StrictModel):
    start: float
    end: float
    text: str = Field(min_length=1)

    @model_validator(mode="after")
    def _ordered(self):
        if self.end <= self.start:
            raise ValueError(f"segment {self.text!r} ends ({self.end}) before it starts ({self.start})")
        return self


class Annotations(StrictModel):
    items: list[Segment] = []  # e.g. "fold the red shirt"
    steps: list[Segment] = []  # e.g. "grasp", "lay flat", "fold one side over"


@dataclass(frozen=True)
class CameraStream:
    side: str
    name: str
    video: Path
    timestamps: np.ndarray  # (N,) seconds, strictly increasing, this camera's clock
    imu: np.ndarray | None  # (M, 7): t, acc xyz, gyro xyz
    calibration: CameraCalibration
    mask_path: Path

    def mask(self) -> np.ndarray:
        import cv2

        return cv2.imread(str(self.mask_path), cv2.IMREAD_GRAYSCALE)


@dataclass(frozen=True)
class Session:
    root: Path
    meta: SessionMeta
    calibration: Calibration
    annotations: Annotations
    cameras: dict[str, CameraStream]  # by side
    mapping: CameraStream | None = None  # side: the camera it was recorded with; name "mapping"

    @property
    def id(self) -> str:
        return self.meta.session_id

    def camera_entry(self, side: str) -> CameraEntry:
        return next(c for c in self.meta.cameras if c.side == side)

    def stream(self, name: str) -> CameraStream:
        """A wrist camera by side, or the mapping video by "mapping"."""
        if name == "mapping" and self.mapping is not None:
            return self.mapping
        return self.cameras[name]


def session_file(root: Path, relative: str, what: str, problems: list[str], max_bytes: int | None = None,
                 key: str | None = None) -> Path | None:
    """The regular file `relative` names inside the session folder, or None (and the problem said):
    a path may not leave the folder (absolute, `..`, a link out), nor name a folder or a device."""
    where = f" (from {key})" if key else ""
    path = root / relative
    if Path(relative).is_absolute():
        problems.append(f"{path}: {what} path{where} must be relative to the session folder")
        return None
    try:
        inside = path.resolve().is_relative_to(root.resolve())
    except (OSError, RuntimeError):  # a link loop
        inside = False
    if not inside:
        problems.append(f"{path}: {what} path{where} leads outside the session folder")
        return None
    if not path.exists():
        problems.append(f"{path}: {what} is missing")
        return None
    if not path.is_file():
        problems.append(f"{path}: {what} is not a regular file")
        return None
    if max_bytes is not None and path.stat().st_size > max_bytes:
        problems.append(f"{path}: {what} is {path.stat().st_size / 2**20:.0f} MiB, more than a session's "
                        f"{max_bytes / 2**20:.0f} MiB limit for it")
        return None
    return path


def _read_yaml(path: Path, schema: type[BaseModel], problems: list[str]):
    found = session_file(path.parent, path.name, "file", problems, MAX_YAML_BYTES)
    if found is None:
        return None
    try:
        return schema.model_validate(yaml.safe_load(path.read_text(encoding="utf-8")))
    except UnicodeDecodeError:
        problems.append(f"{path}: not a text file (not UTF-8)")
    except yaml.YAMLError as e:
        problems.append(f"{path}: not valid YAML ({str(e).splitlines()[0]})")
    except ValidationError as e:
        for err in e.errors():
            where = ".".join(map(str, err["loc"])) or "top level"
            problems.append(f"{path}: {where}: {err['msg']}")
    return None


def write_csv(path: Path, header: str, rows: np.ndarray, fmt="%.9f") -> None:
    """A session CSV (frames.csv, imu.csv) or a ground-truth one: one header line, comma-separated."""
    np.savetxt(path, rows, delimiter=",", header=header, comments="", fmt=fmt)


def _read_csv(root: Path, relative: str, columns: int, what: str, problems: list[str], key: str) -> np.ndarray | None:
    path = session_file(root, relative, f"{what} file", problems, MAX_CSV_BYTES, key)
    if path is None:
        return None
    try:
        rows = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2, encoding="utf-8")
    except (ValueError, UnicodeDecodeError) as e:
        problems.append(f"{path}: {what} is not numeric CSV ({str(e).splitlines()[0][:200]})")
        return None
    if rows.shape[1] != columns or len(rows) == 0:
        problems.append(f"{path}: {what} needs {columns} columns and at least one row, found shape {rows.shape}")
        return None
    if not np.all(np.isfinite(rows)):
        problems.append(f"{path}: {what} contains NaN or infinite values")
        return None
    if columns == 2 and not np.array_equal(rows[:, 0], np.arange(len(rows))):
        first = int(np.flatnonzero(rows[:, 0] != np.arange(len(rows)))[0])
        problems.append(f"{path}: frame_index must count 0, 1, 2, ... (row {first + 2} has {rows[first, 0]:g}, "
                        f"expected {first})")
        return None
    t = rows[:, 0] if columns != 2 else rows[:, 1]
    bad = np.flatnonzero(np.diff(t) <= 0)
    if len(bad):
        problems.append(f"{path}: timestamps do not strictly increase (first at row {bad[0] + 2}, {len(bad)} in all)")
        return None
    return rows


def _check_camera(root: Path, entry: CameraEntry, calib: CameraCalibration | None, check_video: bool,
                  problems: list[str], label: str | None = None) -> CameraStream | None:
    """label: how messages name the stream (default: the side's camera)."""
    problems_before = len(problems)
    what = label or f"{entry.side} camera's"
    frames = _read_csv(root, entry.timestamps, 2, "frame timestamps", problems, f"{what} timestamps")
    imu = _read_csv(root, entry.imu, 7, "IMU", problems, f"{what} imu") if entry.imu else None
    video = session_file(root, entry.video, f"{label or entry.side} video", problems, key=f"{what} video")
    if video is not None and check_video:
        try:
            info = probe_video(video)
            if calib is not None and (info.width, info.height) != (calib.width, calib.height):
                problems.append(f"{video}: video is {info.width}x{info.height} but calibration.yaml says "
                                f"{calib.width}x{calib.height} for the {entry.side} camera")
            if frames is not None and info.frames != len(frames):
                problems.append(f"{video}: video has {info.frames} frames but {entry.timestamps} lists {len(frames)} "
                                "(truncated video or wrong timestamps file)")
        except VideoError as e:
            problems.append(str(e))
    mask_path = session_file(root, calib.mask, "gripper mask image", problems, MAX_IMAGE_BYTES,
                             f"calibration.yaml cameras.{entry.side}.mask") if calib else None
    if mask_path is not None:
        import cv2

        mask = cv2.imread(str(mask_path), cv2.IMREAD_GRAYSCALE)
        if mask is None:
            problems.append(f"{mask_path}: gripper mask image is unreadable")
        elif mask.shape != (calib.height, calib.width):
            problems.append(f"{mask_path}: mask is {mask.shape[1]}x{mask.shape[0]}, the camera is {calib.width}x{calib.height}")
    if calib is None or len(problems) > problems_before:
        return None
    return CameraStream(entry.side, entry.name, video, frames[:, 1], imu, calib, mask_path)


def _inspect(root: Path, check_video: bool) -> tuple[list[str], Session | None]:
    problems: list[str] = []
    if not root.is_dir():
        return [f"{root}: session folder does not exist"], None
    meta = _read_yaml(root / "session.yaml", SessionMeta, problems)
    calibration = _read_yaml(root / "calibration.yaml", Calibration, problems)
    has_annotations = (root / "annotations.yaml").exists() or (root / "annotations.yaml").is_symlink()
    annotations = _read_yaml(root / "annotations.yaml", Annotations, problems) if has_annotations else Annotations()
    cameras: dict[str, CameraStream] = {}
    if meta is not None:
        sides = [c.side for c in meta.cameras]
        for side in SIDES:
            if sides.count(side) > 1:
                problems.append(f"{root / 'session.yaml'}: two cameras claim the {side} side")
        for entry in meta.cameras:
            if entry.side == meta.annotation_clock and (entry.clock_offset != 0 or entry.clock_uncertainty is not None):
                problems.append(f"{root / 'session.yaml'}: the {entry.side} camera is the annotation clock, so its "
                                "clock_offset must be 0 and it has no clock_uncertainty (the others are given against it)")
        if meta.annotation_clock not in sides:
            problems.append(f"{root / 'session.yaml'}: annotation_clock is the {meta.annotation_clock} camera, which "
                            f"the session does not list (a one-gripper session's clock is its camera's)")
        for entry in meta.cameras:
            calib = calibration.cameras.get(entry.side) if calibration else None
            if calibration is not None and calib is None:
                problems.append(f"{root / 'calibration.yaml'}: no calibration for the {entry.side} camera")
            stream = _check_camera(root, entry, calib, check_video, problems)
            if stream is not None:
                cameras[entry.side] = stream
        mapping = None
        if meta.mapping is not None:
            entry = CameraEntry(name="mapping", side=meta.mapping.camera, video=meta.mapping.video,
                                timestamps=meta.mapping.timestamps)
            calib = calibration.cameras.get(entry.side) if calibration else None
            if calibration is not None and calib is None:
                problems.append(f"{root / 'calibration.yaml'}: no calibration for the {entry.side} camera, which "
                                "session.yaml says recorded the mapping video")
            mapping = _check_camera(root, entry, calib, check_video, problems, "mapping")
        clock = cameras.get(meta.annotation_clock)
        if clock is not None and annotations is not None:
            t0, t1 = clock.timestamps[0], clock.timestamps[-1]
            for level in ("items", "steps"):
                for seg in getattr(annotations, level):
                    if seg.start < t0 - 1.0 or seg.end > t1 + 1.0:
                        problems.append(f"{root / 'annotations.yaml'}: {level} segment {seg.text!r} "
                                        f"[{seg.start}, {seg.end}] lies outside the video's time range [{t0:.2f}, {t1:.2f}]")
    if problems:
        return problems, None
    return [], Session(root, meta, calibration, annotations, cameras, mapping)


def read_session_meta(root: str | Path) -> SessionMeta | None:
    """The session.yaml of the session at `root` (nothing else read), or None when it cannot be read as one."""
    return _read_yaml(Path(root) / "session.yaml", SessionMeta, [])


def session_sides(meta: SessionMeta) -> tuple[str, ...]:
    """The recorded grippers, in SIDES order: both, or one for a one-gripper recording."""
    return tuple(s for s in SIDES if s in {c.side for c in meta.cameras})


def validate_session(root: str | Path, check_video: bool = True) -> list[str]:
    """Every problem with the session at `root`, one sentence each; empty when it is usable."""
    return _inspect(Path(root), check_video)[0]


def load_session(root: str | Path, check_video: bool = True) -> Session:
    problems, session = _inspect(Path(root), check_video)
    if problems:
        raise SessionError(f"session {root} has {len(problems)} problem(s):\n  - " + "\n  - ".join(problems))
    return session
