"""A UMI recording folder (GoPro MP4 files of two cameras) → session folders in our format.

    recordings, problems = scan(raw_dir)              # every MP4's facts and role
    cameras = read_cameras(cameras_yaml)              # or cameras_from_tags(recordings, pair_rates)
    plan = plan_import(recordings, cameras, source)   # demos paired across the cameras
    sessions = write_sessions(plan, calibration, closed_spacing, out)

Roles by name (UMI's layout): a file under a folder or with a name containing `mapping` is the
mapping video (linked into every session of the camera that recorded it, for slam's joint map),
`gripper_calibration` (or `calibration`) the gripper-calibration videos (each kept beside its
camera's demos), the rest demos. One camera in all makes one-camera (one-gripper) sessions. Sides
and gripper indices come from `cameras.yaml` (serial → {side, gripper}) or from the finger tags
each camera sees (`cameras_from_tags`). Demos of the two cameras are paired by overlapping absolute
time (timecode + creation date). A session's clock is its left camera's: 0 at the left camera's
first frame; the right camera's timestamps are offset by what the timecodes say (to a frame; to
~1 s where a camera has no timecode), and its `clock_uncertainty` in session.yaml says how well,
so slam only refines the offset within it. Videos are hard-linked (or copied) into the session,
never re-encoded.
"""

from __future__ import annotations

import csv
import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import yaml

from umi2robot.gopro import GoProClip, GoProError, parse_time, probe_gopro, read_gopro_imu
from umi2robot.outputs import claim_output, link_or_copy
from umi2robot.session import write_csv
from umi2robot.umi_files import UMI_MAPPING_TAG_ID, UMI_T_CAM_TCP, UmiCalibration
from umi2robot.video import VideoWriter, read_frames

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
    calibration_videos: dict[str, GoProClip]  # side → gripper-calibration video
    mapping: GoProClip | None  # the scene's mapping video, by a camera of `cameras`
    problems: list[str] = field(default_factory=list)  # demos left out, one sentence each

    def cameras_side(self, clip: GoProClip) -> str | None:
        return next((c.side for c in self.cameras.values() if c.serial == clip.serial), None)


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


@dataclass(frozen=True)
class Recording:
    clip: GoProClip
    role: str  # demo, mapping or gripper_calibration


def scan(raw_dir: str | Path) -> tuple[list[Recording], list[str]]:
    """Every readable MP4 of the folder with its role, and one sentence per file that is not."""
    raw_dir = Path(raw_dir)
    if not raw_dir.is_dir():
        raise UmiImportError(f"{raw_dir}: no such recording folder")
    videos = sorted(p for p in raw_dir.rglob("*") if p.suffix.lower() == ".mp4" and p.is_file())
    if not videos:
        raise UmiImportError(f"{raw_dir}: no MP4 files in the folder")
    found, problems = [], []
    for path in videos:
        try:
            found.append(Recording(probe_gopro(path), role(path, raw_dir)))
        except GoProError as e:
            problems.append(str(e))
    return found, problems


def cameras_from_tags(recordings: list[Recording], pair_rates, min_rate: float = 0.8) -> tuple[dict[str, Camera], list[str]]:
    """Sides from the finger tags each camera sees, without cameras.yaml: gripper g owns tags 6g
    and 6g + 1 (UMI's rule), and a camera is gripper g's where that pair shows in ≥ 80 % of the
    sampled frames of its calibration video (else of its first demo). Gripper 0 is the left hand,
    1 the right (a cameras.yaml says otherwise). pair_rates(clip) → {g: rate}. Returns the cameras
    by serial and one line of evidence per camera."""
    cameras, evidence = {}, []
    serials = sorted({r.clip.serial for r in recordings if r.clip.serial and r.role != "mapping"})
    for serial in serials:
        mine = [r for r in recordings if r.clip.serial == serial and r.role != "mapping"]
        clip = min(mine, key=lambda r: (r.role != "gripper_calibration", str(r.clip.path))).clip
        video = clip.path
        rates = pair_rates(clip)
        best = max(rates, key=rates.get, default=None)
        shown = ", ".join(f"tags {6 * g}+{6 * g + 1}: {100 * r:.0f} %" for g, r in sorted(rates.items()))
        if best is None or rates[best] < min_rate or best > 1:
            raise UmiImportError(f"{video}: camera {serial} sees no gripper's finger-tag pair in ≥ {100 * min_rate:.0f} % "
                                 f"of its frames ({shown or 'none seen'}); give its side in cameras.yaml")
        side = SIDES[best]
        cameras[serial] = Camera(serial, side, best)
        evidence.append(f"camera {serial} is the {side} hand's (gripper {best}): {shown} of the frames of {video.name}")
    sides = [c.side for c in cameras.values()]
    if len(set(sides)) != len(sides):
        raise UmiImportError("two cameras see the same gripper's finger tags: " + "; ".join(evidence))
    return cameras, evidence


def plan_import(recordings: list[Recording], by_serial: dict[str, Camera], source: str) -> ImportPlan:
    """Pair the demos of the cameras in `by_serial` (source: where the sides came from, for messages)."""
    plan = ImportPlan({c.side: c for c in by_serial.values()}, [], {}, None)
    demos: dict[str, list[GoProClip]] = {s: [] for s in SIDES}
    for rec in recordings:
        clip = rec.clip
        camera = by_serial.get(clip.serial or "")
        if rec.role == "mapping":
            if camera is None:
                plan.problems.append(f"{clip.path}: the mapping video's camera ({clip.serial or 'no serial in the file'}) "
                                     f"is not in {source}, so its calibration is unknown; slam runs without it")
            elif plan.mapping is not None:
                plan.problems.append(f"{clip.path}: a second mapping video ({plan.mapping.path.name} is used); left out")
            else:
                plan.mapping = clip
            continue
        if camera is None:
            plan.problems.append(f"{clip.path}: camera serial {clip.serial or '(none in the file)'} is not in "
                                 f"{source}, so its side is unknown; the file was left out")
            continue
        if rec.role == "gripper_calibration":
            plan.calibration_videos.setdefault(camera.side, clip)
        elif clip.start is None:
            plan.problems.append(f"{clip.path}: neither a timecode nor a creation time, so it cannot be paired; left out")
        else:
            demos[camera.side].append(clip)
    if len(plan.cameras) == 1:  # a one-gripper recording (UMI's single-arm setup): each demo alone
        (side,) = plan.cameras
        plan.demos = [{side: clip} for clip in sorted(demos[side], key=lambda c: c.start)]
        return plan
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


def read_annotations(path: Path) -> list[dict]:
    """Item and step segments from a YAML list or a CSV (columns start, end, text, level[, video]):
    with `video` (a file name of either camera) the times are seconds into that video; without,
    start and end are absolute ISO times (e.g. 2026-01-01T10:00:03.5Z). level: item or step."""

    try:
        text = path.read_text()
        rows = list(csv.DictReader(text.splitlines())) if path.suffix.lower() == ".csv" else yaml.safe_load(text)
    except (OSError, UnicodeDecodeError, yaml.YAMLError, csv.Error) as e:
        raise UmiImportError(f"{path}: not readable ({str(e).splitlines()[0]})") from None
    if not isinstance(rows, list):
        raise UmiImportError(f"{path}: expected a list of segments (start, end, text, level[, video])")
    segments = []
    for n, row in enumerate(rows, start=1):
        try:
            level, text_ = str(row.get("level", "item")), str(row["text"])
            if level not in ("item", "step") or not text_:
                raise ValueError("level must be item or step and text non-empty")
            if row.get("video"):
                start, end = float(row["start"]), float(row["end"])
            else:
                start, end = (parse_time(str(row[k])) for k in ("start", "end"))
                if start is None or end is None:
                    raise ValueError("without a video, start and end must be ISO times")
            segments.append({"video": row.get("video") or None, "start": start, "end": end, "text": text_,
                             "level": level})
        except (KeyError, TypeError, ValueError, AttributeError) as e:
            raise UmiImportError(f"{path}: segment {n}: {e}") from None
    return segments


def clock_side(pair: dict[str, GoProClip]) -> str:
    """The camera whose clock a session uses: the left one, or the only one."""
    return "left" if "left" in pair else next(iter(pair))


def _session_annotations(segments: list[dict], pair: dict[str, GoProClip]) -> dict:
    """The segments that fall in this session, on its clock (0 at its clock camera's first frame)."""
    origin = pair[clock_side(pair)].start
    length = max((c.start - origin).total_seconds() + c.duration_s for c in pair.values())
    out = {"items": [], "steps": []}
    for seg in segments:
        if seg["video"]:
            clip = next((c for c in pair.values() if c.path.name == seg["video"]), None)
            if clip is None:
                continue
            shift = (clip.start - origin).total_seconds()
            start, end = seg["start"] + shift, seg["end"] + shift
        else:
            start, end = ((seg[k] - origin).total_seconds() for k in ("start", "end"))
        if end > 0 and start < length:
            out["items" if seg["level"] == "item" else "steps"].append(
                {"start": round(max(start, 0.0), 4), "end": round(min(end, length), 4), "text": seg["text"]})
    return out


@dataclass(frozen=True)
class SquareView:
    """The centred square of a width x height image, resized to `size` px: what `--resolution` makes."""

    width: int
    height: int
    size: int

    @property
    def corner(self) -> tuple[int, int]:
        side = min(self.width, self.height)
        return (self.width - side) // 2, (self.height - side) // 2

    @property
    def scale(self) -> float:
        return self.size / min(self.width, self.height)

    def image(self, img: np.ndarray, interpolation=None) -> np.ndarray:
        import cv2

        x0, y0 = self.corner
        side = min(self.width, self.height)
        return cv2.resize(img[y0:y0 + side, x0:x0 + side], (self.size, self.size),
                          interpolation=cv2.INTER_AREA if interpolation is None else interpolation)

    def intrinsics(self, params: list[float]) -> list[float]:
        """The same rays: a pixel (u, v) of the original lands at ((u - x0 + ½)·s − ½, (v − y0 + ½)·s − ½)."""
        (x0, y0), s = self.corner, self.scale
        fx, fy, cx, cy, *k = params
        return [fx * s, fy * s, (cx - x0 + 0.5) * s - 0.5, (cy - y0 + 0.5) * s - 0.5, *k]


def finger_tag_spec(calib: UmiCalibration, camera: Camera) -> dict:
    """The camera's finger tags as calibration.yaml states them (UMI: gripper g owns ids 6g, 6g + 1)."""
    ids = calib.finger_tags(camera.gripper)
    return {"dictionary": calib.tag_dictionary, "ids": list(ids), "size": calib.tag_size(ids[0]),
            "expected_depth": EXPECTED_DEPTH, "depth_tolerance": DEPTH_TOLERANCE}


def camera_calibration(calib: UmiCalibration, camera: Camera, clip: GoProClip, closed_spacing: float,
                       view: SquareView | None = None) -> dict:
    """One camera's calibration.yaml entry, for this video's size (or for its square view)."""
    if calib.T_cam_imu is None or calib.imu_noise is None:
        raise UmiImportError("the calibration folder has no camera-IMU calibration (gopro9_maxlens_imu.yaml)")
    params, _ = calib.for_video(clip.width, clip.height, str(clip.path))
    width, height = clip.width, clip.height
    if view is not None:
        params, width, height = view.intrinsics(params), view.size, view.size
    return {"model": "OPENCV_FISHEYE", "width": width, "height": height, "params": params,
            "T_cam_tcp": list(UMI_T_CAM_TCP), "T_cam_imu": list(calib.T_cam_imu),
            "finger_tags": finger_tag_spec(calib, camera),
            "mask": f"cameras/{camera.side}/mask.png", "finger_tag_spacing_closed": float(closed_spacing),
            "imu_noise": dict(calib.imu_noise)}


def _place_video(clip: GoProClip, view: SquareView | None, dst: Path) -> None:
    """The video into the session: linked as it is, or re-encoded as its square view."""
    if view is None:
        link_or_copy(clip.path, dst)
    else:
        _write_square(clip, view, dst)


def _write_square(clip: GoProClip, view: SquareView, dst: Path) -> None:
    # frames.csv keeps the original times; the new file only has to hold the same frames in order
    with VideoWriter(dst, max(1, round(clip.fps)), codec="h264", crf=18) as writer:
        for frame in read_frames(clip.path):
            writer.write(view.image(frame))


def write_sessions(plan: ImportPlan, calib: UmiCalibration, closed_spacing: dict[str, tuple[float, str]],
                   out: str | Path, mask_png: Path | None = None, annotations: list[dict] | None = None,
                   resolution: int = 0, progress=lambda: None) -> list[Path]:
    """One session folder per paired demo under `out`. closed_spacing: side → (metres, where it came
    from); annotations: read_annotations' segments, each given to the sessions it falls in;
    resolution: 0 links the videos as they are, N re-encodes their centred square at N x N px (the
    intrinsics and mask changed to match)."""
    import cv2

    out = claim_output(out, "import-umi")
    written = []
    for pair in plan.demos:
        clock = clock_side(pair)
        origin = pair[clock].start
        name = f"umi-{origin:%Y%m%dT%H%M%S}-" + "-".join(pair[s].path.stem for s in SIDES if s in pair)
        folder = claim_output(out / name, "import-umi", fresh=True)
        meta = {"format_version": 1, "session_id": name, "cameras": [], "annotation_clock": clock}
        calibration = {"world_tag": {"dictionary": calib.tag_dictionary, "id": UMI_MAPPING_TAG_ID,
                                     "size": calib.tag_size(UMI_MAPPING_TAG_ID)}, "cameras": {}}
        report = {"source": {}, "clock": f"0 at the {clock} camera's first frame", "mapping_video": None}
        for side in (s for s in SIDES if s in pair):
            clip, camera = pair[side], plan.cameras[side]
            cam_dir = folder / "cameras" / side
            cam_dir.mkdir(parents=True)
            view = SquareView(clip.width, clip.height, resolution) if resolution else None
            _place_video(clip, view, cam_dir / "video.mp4")
            if side in plan.calibration_videos:  # kept beside the demo: what the aperture range came from
                link_or_copy(plan.calibration_videos[side].path, cam_dir / "gripper_calibration.mp4")
            offset = (clip.start - origin).total_seconds()
            write_csv(cam_dir / "frames.csv", "frame_index,timestamp",
                       np.column_stack([np.arange(len(clip.frame_times)), clip.frame_times + offset]), ["%d", "%.9f"])
            imu = read_gopro_imu(clip.path, clip)
            rows = imu.rows()
            rows[:, 0] += offset
            write_csv(cam_dir / "imu.csv", "timestamp,ax,ay,az,gx,gy,gz", rows, "%.9g")
            if mask_png is not None:
                mask = cv2.resize(cv2.imread(str(mask_png), cv2.IMREAD_GRAYSCALE), (clip.width, clip.height),
                                  interpolation=cv2.INTER_NEAREST)
            else:
                mask = calib.mask_image(clip.width, clip.height, str(clip.path))
            if view is not None:
                mask = view.image(mask, cv2.INTER_NEAREST)
            cv2.imwrite(str(cam_dir / "mask.png"), mask)
            calibration["cameras"][side] = camera_calibration(calib, camera, clip, closed_spacing[side][0], view)
            entry = {"name": camera.serial, "side": side, "video": f"cameras/{side}/video.mp4",
                     "timestamps": f"cameras/{side}/frames.csv", "imu": f"cameras/{side}/imu.csv"}
            if side != clock:  # its times are already on the session clock, as well as the two starts are known
                entry["clock_uncertainty"] = float(np.hypot(clip.start_uncertainty_s, pair[clock].start_uncertainty_s))
            meta["cameras"].append(entry)
            report["source"][side] = {
                "video": str(clip.path), "serial": camera.serial, "model": clip.model, "start": clip.start.isoformat(),
                "timecode": clip.timecode, "start_uncertainty_s": clip.start_uncertainty_s,
                f"offset_from_{clock}_s": offset, "imu_axis_order_in_file": imu.source_order,
                "finger_tag_spacing_closed_from": closed_spacing[side][1]}
        mapping_side = plan.cameras_side(plan.mapping) if plan.mapping is not None else None
        if mapping_side is not None and mapping_side in pair:
            clip = plan.mapping
            (folder / "mapping").mkdir()
            view = SquareView(clip.width, clip.height, resolution) if resolution else None
            _place_video(clip, view, folder / "mapping/video.mp4")
            write_csv(folder / "mapping/frames.csv", "frame_index,timestamp",
                      np.column_stack([np.arange(len(clip.frame_times)), clip.frame_times]), ["%d", "%.9f"])
            meta["mapping"] = {"video": "mapping/video.mp4", "timestamps": "mapping/frames.csv", "camera": mapping_side}
            report["mapping_video"] = {"video": str(clip.path), "camera": mapping_side, "serial": clip.serial}
        (folder / "session.yaml").write_text(yaml.safe_dump(meta, sort_keys=False))
        if annotations:
            (folder / "annotations.yaml").write_text(yaml.safe_dump(_session_annotations(annotations, pair), sort_keys=False))
        (folder / "calibration.yaml").write_text(yaml.safe_dump(calibration, sort_keys=False))
        (folder / "import.json").write_text(json.dumps(report, indent=1))
        written.append(folder)
        progress()
    return written
