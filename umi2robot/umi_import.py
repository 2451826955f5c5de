"""A UMI recording folder (GoPro MP4 files of two cameras) → session folders in our format.

    plan = plan_import(raw_dir, cameras_yaml)        # read every MP4's facts; find demos, pairs, videos
    sessions = write_sessions(plan, calibration, closed_spacing, out)

Roles by name (UMI's layout): a file under a folder or with a name containing `mapping` is the
mapping video, `gripper_calibration` (or `calibration`) the gripper-calibration videos, the rest
demos. Sides and gripper indices come from `cameras.yaml` (serial → {side, gripper}). Demos of
the two cameras are paired by overlapping absolute time (timecode + creation date). A session's
clock is its left camera's: 0 at the left camera's first frame; the right camera's timestamps are
offset by what the timecodes say (to a frame; to ~1 s where a camera has no timecode, which
the session's import.json says). Videos are hard-linked (or copied) into the session, never
re-encoded.
"""

from __future__ import annotations

import json
import os
import shutil
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import yaml

from umi2robot.gopro import GoProClip, GoProError, probe_gopro, read_gopro_imu
from umi2robot.outputs import claim_output
from umi2robot.umi_files import UMI_MAPPING_TAG_ID, UMI_T_CAM_TCP, UmiCalibration

SIDES = ("left", "right")
MIN_OVERLAP = 0.5  # of the shorter demo, for two demos to be one session
EXPECTED_DEPTH, DEPTH_TOLERANCE = 0.072, 0.008  # UMI's finger tags: 72 ± 8 mm from the camera


class UmiImportError(ValueError):
    """A recording folder that cannot be imported; one sentence naming the file."""


@dataclass(frozen=True)
class Camera:
    serial: str
    side: str
    gripper: int
    closed_spacing: float | None = None  # given in cameras.yaml; else measured from a calibration video


@dataclass
class ImportPlan:
    cameras: dict[str, Camera]  # by side
    demos: list[dict[str, GoProClip]]  # side → clip, one per session
    calibration_videos: dict[str, Path]  # side → gripper-calibration video
    mapping: Path | None
    problems: list[str] = field(default_factory=list)  # demos left out, one sentence each


def role(path: Path, root: Path) -> str:
    name = str(path.relative_to(root)).lower()
    if "mapping" in name:
        return "mapping"
    if "calibration" in name:
        return "gripper_calibration"
    return "demo"


def read_cameras(path: Path) -> dict[str, Camera]:
    """serial → Camera from cameras.yaml: `SERIAL: {side: left, gripper: 0[, finger_tag_spacing_closed: m]}`."""
    try:
        data = yaml.safe_load(path.read_text())
    except (OSError, UnicodeDecodeError, yaml.YAMLError) as e:
        raise UmiImportError(f"{path}: not readable ({str(e).splitlines()[0]})") from None
    if not isinstance(data, dict) or not data:
        raise UmiImportError(f"{path}: expected a mapping of camera serials to {{side, gripper}}")
    cameras = {}
    for serial, entry in data.items():
        if not isinstance(entry, dict) or entry.get("side") not in SIDES:
            raise UmiImportError(f"{path}: camera {serial}: give side: left or side: right")
        gripper = entry.get("gripper", SIDES.index(entry["side"]))
        spacing = entry.get("finger_tag_spacing_closed")
        if not isinstance(gripper, int) or gripper < 0 or (spacing is not None and not 0 < float(spacing) < 0.5):
            raise UmiImportError(f"{path}: camera {serial}: gripper must be an index ≥ 0 and "
                               "finger_tag_spacing_closed a distance in metres")
        cameras[str(serial)] = Camera(str(serial), entry["side"], gripper, None if spacing is None else float(spacing))
    sides = [c.side for c in cameras.values()]
    if len(set(sides)) != len(sides):
        raise UmiImportError(f"{path}: two cameras are given the same side")
    return cameras


def _overlap(a: GoProClip, b: GoProClip) -> float:
    a0, b0 = a.start.timestamp(), b.start.timestamp()
    return min(a0 + a.duration_s, b0 + b.duration_s) - max(a0, b0)


def plan_import(raw_dir: str | Path, cameras_yaml: str | Path | None) -> ImportPlan:
    raw_dir = Path(raw_dir)
    if not raw_dir.is_dir():
        raise UmiImportError(f"{raw_dir}: no such recording folder")
    videos = sorted(p for p in raw_dir.rglob("*") if p.suffix.lower() == ".mp4" and p.is_file())
    if not videos:
        raise UmiImportError(f"{raw_dir}: no MP4 files in the folder")
    if cameras_yaml is None:
        raise UmiImportError(f"{raw_dir}: say which camera is on which hand with --cameras cameras.yaml "
                           "(SERIAL: {side: left, gripper: 0}); telling the sides from the finger tags a camera "
                           "sees is not implemented yet")
    by_serial = read_cameras(Path(cameras_yaml))
    plan = ImportPlan({c.side: c for c in by_serial.values()}, [], {}, None)
    demos: dict[str, list[GoProClip]] = {s: [] for s in SIDES}
    for path in videos:
        try:
            clip = probe_gopro(path)
        except GoProError as e:
            plan.problems.append(str(e))
            continue
        kind = role(path, raw_dir)
        if kind == "mapping":
            plan.mapping = path
            continue
        camera = by_serial.get(clip.serial or "")
        if camera is None:
            plan.problems.append(f"{path}: camera serial {clip.serial or '(none in the file)'} is not in "
                                 f"{cameras_yaml}, so its side is unknown; the file was left out")
            continue
        if kind == "gripper_calibration":
            plan.calibration_videos.setdefault(camera.side, path)
        elif clip.start is None:
            plan.problems.append(f"{path}: neither a timecode nor a creation time, so it cannot be paired; left out")
        else:
            demos[camera.side].append(clip)
    if len(plan.cameras) < 2:
        raise UmiImportError(f"{cameras_yaml}: lists one camera; one-gripper recordings are not imported yet")
    used = set()
    for left in sorted(demos["left"], key=lambda c: c.start):
        candidates = [(r, _overlap(left, r)) for r in demos["right"] if r.path not in used]
        right, overlap = max(candidates, key=lambda c: c[1], default=(None, 0.0))
        if right is None or overlap < MIN_OVERLAP * min(left.duration_s, right.duration_s):
            plan.problems.append(f"{left.path}: no video of the right camera was recorded at the same time "
                                 "(a demo with one camera only); left out")
            continue
        used.add(right.path)
        plan.demos.append({"left": left, "right": right})
    for right in demos["right"]:
        if right.path not in used:
            plan.problems.append(f"{right.path}: no video of the left camera was recorded at the same time "
                                 "(a demo with one camera only); left out")
    return plan


def camera_calibration(calib: UmiCalibration, camera: Camera, clip: GoProClip, closed_spacing: float) -> dict:
    """One camera's calibration.yaml entry, for this video's size."""
    if calib.T_cam_imu is None or calib.imu_noise is None:
        raise UmiImportError("the calibration folder has no camera-IMU calibration (gopro9_maxlens_imu.yaml)")
    params, _ = calib.for_video(clip.width, clip.height, str(clip.path))
    ids = calib.finger_tags(camera.gripper)
    return {"model": "OPENCV_FISHEYE", "width": clip.width, "height": clip.height, "params": params,
            "T_cam_tcp": list(UMI_T_CAM_TCP), "T_cam_imu": list(calib.T_cam_imu),
            "finger_tags": {"dictionary": calib.tag_dictionary, "ids": list(ids), "size": calib.tag_size(ids[0]),
                            "expected_depth": EXPECTED_DEPTH, "depth_tolerance": DEPTH_TOLERANCE},
            "mask": f"cameras/{camera.side}/mask.png", "finger_tag_spacing_closed": float(closed_spacing),
            "imu_noise": dict(calib.imu_noise)}


def _link_or_copy(src: Path, dst: Path) -> None:
    try:
        os.link(src, dst)
    except OSError:
        shutil.copy2(src, dst)


def _write_csv(path: Path, header: str, rows: np.ndarray, fmt) -> None:
    np.savetxt(path, rows, delimiter=",", header=header, comments="", fmt=fmt)


def write_sessions(plan: ImportPlan, calib: UmiCalibration, closed_spacing: dict[str, tuple[float, str]],
                   out: str | Path, mask_png: Path | None = None, progress=lambda: None) -> list[Path]:
    """One session folder per paired demo under `out`. closed_spacing: side → (metres, where it came from)."""
    import cv2

    out = claim_output(out, "import-umi")
    written = []
    for pair in plan.demos:
        origin = pair["left"].start
        name = f"umi-{origin:%Y%m%dT%H%M%S}-{pair['left'].path.stem}-{pair['right'].path.stem}"
        folder = claim_output(out / name, "import-umi", fresh=True)
        meta = {"format_version": 1, "session_id": name, "cameras": [], "annotation_clock": "left"}
        calibration = {"world_tag": {"dictionary": calib.tag_dictionary, "id": UMI_MAPPING_TAG_ID,
                                     "size": calib.tag_size(UMI_MAPPING_TAG_ID)}, "cameras": {}}
        report = {"source": {}, "clock": "0 at the left camera's first frame"}
        for side in SIDES:
            clip, camera = pair[side], plan.cameras[side]
            cam_dir = folder / "cameras" / side
            cam_dir.mkdir(parents=True)
            _link_or_copy(clip.path, cam_dir / "video.mp4")
            offset = (clip.start - origin).total_seconds()
            _write_csv(cam_dir / "frames.csv", "frame_index,timestamp",
                       np.column_stack([np.arange(len(clip.frame_times)), clip.frame_times + offset]), ["%d", "%.9f"])
            imu = read_gopro_imu(clip.path, clip)
            rows = imu.rows()
            rows[:, 0] += offset
            _write_csv(cam_dir / "imu.csv", "timestamp,ax,ay,az,gx,gy,gz", rows, "%.9g")
            if mask_png is not None:
                mask = cv2.resize(cv2.imread(str(mask_png), cv2.IMREAD_GRAYSCALE), (clip.width, clip.height),
                                  interpolation=cv2.INTER_NEAREST)
            else:
                mask = calib.mask_image(clip.width, clip.height, str(clip.path))
            cv2.imwrite(str(cam_dir / "mask.png"), mask)
            calibration["cameras"][side] = camera_calibration(calib, camera, clip, closed_spacing[side][0])
            meta["cameras"].append({"name": camera.serial, "side": side, "video": f"cameras/{side}/video.mp4",
                                    "timestamps": f"cameras/{side}/frames.csv", "imu": f"cameras/{side}/imu.csv"})
            report["source"][side] = {
                "video": str(clip.path), "serial": camera.serial, "model": clip.model, "start": clip.start.isoformat(),
                "timecode": clip.timecode, "start_uncertainty_s": clip.start_uncertainty_s,
                "offset_from_left_s": offset, "imu_axis_order_in_file": imu.source_order,
                "finger_tag_spacing_closed_from": closed_spacing[side][1]}
        (folder / "session.yaml").write_text(yaml.safe_dump(meta, sort_keys=False))
        (folder / "calibration.yaml").write_text(yaml.safe_dump(calibration, sort_keys=False))
        (folder / "import.json").write_text(json.dumps(report, indent=1))
        written.append(folder)
        progress()
    return written
