"""GoPro MP4 files as UMI records them: the video's frames and clocks, the camera's serial, and
its IMU from the GPMF track.

Two maintained readers, none of our own: PyAV for the video stream (frame times from the packets'
PTS, size, rate, the `timecode` and `creation_time` metadata) and GoPro's own GPMF parser
(`py-gpmf-parser`) for the IMU samples, their SI scaling and times, and the device strings.

IMU frame. GoPro cameras store ACCL and GYRO in their own channel order; newer ones say which
(`ORIN`) and give the matrix (`MTRX`) to GoPro's standard output order `ORIO` = "ZXY", which is
also what a HERO9 records natively. Every IMU read here is in that standard frame (`MTRX` applied
when the stream has one, else the `ORIN` letters, else taken as already standard), so one
T_cam_imu (UMI's HERO9 calibration included) serves every model. Times are seconds on the video's
clock (0 = the first frame's PTS); the IMU may start a few ms before it.

Absolute start of a video (UMI's rule): the creation date (UTC) + the timecode read as
non-drop-frame HH:MM:SS:FF at the rounded frame rate; without a timecode, the creation time
itself, which is only good to about a second.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass
from datetime import datetime, timedelta, timezone
from pathlib import Path

import numpy as np

STANDARD_ORDER = "ZXY"  # GoPro's ORIO: the order every IMU sample is returned in
CREATION_TIME_UNCERTAINTY_S = 1.0
MAX_IMU_GAP_FACTOR = 5.0  # a step over this many median steps is a gap in the IMU


class GoProError(ValueError):
    """A GoPro file the import cannot use; the message names the file."""


@dataclass(frozen=True)
class GoProClip:
    path: Path
    width: int
    height: int
    fps: float
    frame_times: np.ndarray  # (N,) s from the first frame (PTS)
    creation_time: datetime | None
    timecode: str | None  # HH:MM:SS:FF
    serial: str | None  # the camera's serial number (GPMF CASN)
    model: str | None  # GPMF MINF, else DVNM

    @property
    def start(self) -> datetime | None:
        """Absolute time of the first frame (UMI's rule), None without a creation time."""
        if self.creation_time is None:
            return None
        if self.timecode is None:
            return self.creation_time
        midnight = self.creation_time.replace(hour=0, minute=0, second=0, microsecond=0)
        return midnight + timedelta(seconds=timecode_seconds(self.timecode, self.fps))

    @property
    def start_uncertainty_s(self) -> float:
        return 1.0 / self.fps if self.timecode is not None else CREATION_TIME_UNCERTAINTY_S

    @property
    def duration_s(self) -> float:
        return float(self.frame_times[-1] + 1.0 / self.fps) if len(self.frame_times) else 0.0


@dataclass(frozen=True)
class ImuTrack:
    t: np.ndarray  # (M,) s on the video clock
    accel: np.ndarray  # (M, 3) m/s^2, specific force, standard order
    gyro: np.ndarray  # (M, 3) rad/s, standard order
    source_order: str  # what the file said (ORIN), or "assumed standard"

    def rows(self) -> np.ndarray:
        """(M, 7): t, ax, ay, az, gx, gy, gz, as a session's imu.csv holds them."""
        return np.column_stack([self.t, self.accel, self.gyro])


def timecode_seconds(timecode: str, fps: float) -> float:
    """HH:MM:SS:FF (or ;FF) as seconds, non-drop-frame at the rounded rate (UMI's reading)."""
    try:
        hh, mm, ss, ff = (int(x) for x in timecode.replace(";", ":").split(":"))
    except ValueError:
        raise GoProError(f"timecode {timecode!r} is not HH:MM:SS:FF") from None
    return hh * 3600 + mm * 60 + ss + ff / max(1, round(fps))


def parse_time(text: str | None) -> datetime | None:
    if not text:
        return None
    try:
        t = datetime.fromisoformat(text.replace("Z", "+00:00"))
    except ValueError:
        return None
    return t if t.tzinfo else t.replace(tzinfo=timezone.utc)


def probe_gopro(path: str | Path) -> GoProClip:
    """The video facts of a GoPro MP4 (no frame is decoded)."""
    import av

    path = Path(path)
    try:
        with av.open(str(path)) as container:
            if not container.streams.video:
                raise GoProError(f"{path}: the file holds no video stream")
            video = container.streams.video[0]
            pts = np.array(sorted(p.pts for p in container.demux(video) if p.pts is not None and p.size > 0), float)
            rate = video.average_rate or video.guessed_rate
            timecode = video.metadata.get("timecode") or next(
                (s.metadata["timecode"] for s in container.streams if "timecode" in s.metadata), None)
            created = parse_time(video.metadata.get("creation_time") or container.metadata.get("creation_time"))
            width, height = video.codec_context.width, video.codec_context.height
            time_base = float(video.time_base)
    except av.error.FFmpegError as e:
        raise GoProError(f"{path}: not a readable video ({e})") from None
    if not len(pts):
        raise GoProError(f"{path}: the video stream holds no frames")
    strings = _device_strings(path)
    return GoProClip(path, width, height, float(rate), (pts - pts[0]) * time_base, created, timecode,
                     strings.get("CASN"), strings.get("MINF") or strings.get("DVNM"))


def _gpmf_source(path: Path):
    import py_gpmf_parser as gpmf

    handle = gpmf.OpenMP4Source(str(path), gpmf.MOV_GPMF_TRAK_TYPE, gpmf.MOV_GPMF_TRAK_SUBTYPE, 0)
    if not handle or gpmf.GetNumberPayloads(handle) == 0:
        if handle:
            gpmf.CloseSource(handle)
        raise GoProError(f"{path}: no GPMF metadata track (a GoPro file keeps its IMU there)")
    return gpmf, handle


def gpmf_items(block) -> list[tuple[str, bytes, int]]:
    """(key, raw bytes, repeat count) of every item of a GPMF block, in order, parsed by GoPro's
    parser (a payload of the metadata track, the udta block, or a .raw payload file's bytes)."""
    import py_gpmf_parser as gpmf

    if isinstance(block, (bytes, bytearray)):
        block = np.frombuffer(bytes(block) + b"\0" * (-len(block) % 4), np.uint32)
    ok, stream = gpmf.GPMF_Init(block, block.nbytes)
    items = []
    if ok == gpmf.GPMF_ERROR.GPMF_OK:
        levels = gpmf.GPMF_LEVELS(gpmf.GPMF_RECURSE_LEVELS)
        while gpmf.GPMF_Next(stream, levels) == gpmf.GPMF_ERROR.GPMF_OK:
            items.append((gpmf.fourCC_to_string(gpmf.GPMF_Key(stream)), bytes(gpmf.GPMF_RawData(stream)),
                          gpmf.GPMF_Repeat(stream)))
    return items


def _payload_items(path: Path, index: int = 0) -> list[tuple[str, bytes, int]]:
    gpmf, handle = _gpmf_source(path)
    try:
        size = gpmf.GetPayloadSize(handle, index)
        resource = gpmf.GetPayloadResource(handle, 0, size)
        return gpmf_items(np.asarray(gpmf.GetPayload(handle, resource, index, size), np.uint32))
    finally:
        gpmf.CloseSource(handle)


def _text(raw: bytes) -> str:
    return raw.split(b"\0", 1)[0].decode("latin-1").strip()


def _boxes(f, start: int, end: int):
    """(type, payload start, payload end) of the MP4 boxes between two offsets (headers only are read)."""
    offset = start
    while offset + 8 <= end:
        f.seek(offset)
        size, kind = struct.unpack(">I4s", f.read(8))
        header = 8
        if size == 1:
            size, header = struct.unpack(">Q", f.read(8))[0], 16
        elif size == 0:
            size = end - offset
        if size < header:
            return
        yield kind.decode("latin-1"), offset + header, offset + size
        offset += size


def _udta_gpmf(path: Path) -> bytes | None:
    """The GPMF block GoPro keeps in moov/udta (the camera's serial and model live there)."""
    with open(path, "rb") as f:
        f.seek(0, 2)
        level = (0, f.tell())
        for wanted in ("moov", "udta", "GPMF"):
            level = next(((a, b) for kind, a, b in _boxes(f, *level) if kind == wanted), None)
            if level is None:
                return None
        f.seek(level[0])
        return f.read(level[1] - level[0])


def _device_strings(path: Path) -> dict[str, str]:
    """CASN (serial), MINF (model), DVNM (device name) from the udta GPMF block where GoPro puts
    them, else from the metadata track's first payload."""
    block = _udta_gpmf(path)
    items = gpmf_items(block) if block else []
    if not any(key == "CASN" for key, _, _ in items):
        try:
            items += _payload_items(path)
        except GoProError:
            pass
    strings: dict[str, str] = {}
    for key, raw, _ in items:
        if key in ("CASN", "MINF", "DVNM"):
            strings.setdefault(key, _text(raw))
    return strings


def _orientations(path: Path) -> dict[str, tuple[str | None, np.ndarray | None]]:
    """sensor (ACCL, GYRO) → (ORIN, MTRX) as the first payload declares them."""
    found, current = {}, {}
    for key, raw, count in _payload_items(path):
        if key == "STRM":
            current = {}
        elif key == "ORIN":
            current["ORIN"] = _text(raw)
        elif key == "MTRX" and len(raw) >= 36:
            current["MTRX"] = np.array(struct.unpack(">9f", raw[:36]), float).reshape(3, 3)
        elif key in ("ACCL", "GYRO"):
            found[key] = (current.get("ORIN"), current.get("MTRX"))
    return found


def order_matrix(orin: str) -> np.ndarray:
    """The matrix taking samples in `orin` order (upper case +, lower case −) to STANDARD_ORDER."""
    if sorted(orin.upper()) != ["X", "Y", "Z"]:
        raise GoProError(f"ORIN {orin!r} does not name the three axes")
    m = np.zeros((3, 3))
    for channel, letter in enumerate(orin):
        m[STANDARD_ORDER.index(letter.upper()), channel] = 1.0 if letter.isupper() else -1.0
    return m


def read_gopro_imu(path: str | Path, clip: GoProClip | None = None) -> ImuTrack:
    """The IMU of a GoPro MP4 in SI units and the standard frame, on the video's clock."""
    from py_gpmf_parser.gopro_telemetry_extractor import GoProTelemetryExtractor

    path = Path(path)
    clip = clip or probe_gopro(path)
    orientations = _orientations(path)
    extractor = GoProTelemetryExtractor(str(path))
    extractor.open_source()
    try:
        samples = {key: extractor.extract_data(key) for key in ("ACCL", "GYRO")}
    finally:
        extractor.close_source()
    for key, (values, _) in samples.items():
        if len(values) < 2:
            raise GoProError(f"{path}: the GPMF track holds no {key} samples (no IMU recorded)")
    (accel, t), (gyro, t_gyro) = samples["ACCL"], samples["GYRO"]
    if len(gyro) != len(accel):  # some models sample them at different rates: gyro onto the accelerometer's times
        gyro = np.column_stack([np.interp(t, t_gyro, gyro[:, k]) for k in range(3)])
    described = []
    for key in ("ACCL", "GYRO"):
        orin, mtrx = orientations.get(key, (None, None))
        m = mtrx if mtrx is not None else order_matrix(orin) if orin else np.eye(3)
        if key == "ACCL":
            accel = accel @ m.T
        else:
            gyro = gyro @ m.T
        described.append(orin or "assumed standard")
    dt = np.diff(t)
    if np.any(dt <= 0):
        raise GoProError(f"{path}: IMU times do not increase (sample {int(np.argmax(dt <= 0)) + 1})")
    gap = np.flatnonzero(dt > MAX_IMU_GAP_FACTOR * np.median(dt))
    if len(gap):
        raise GoProError(f"{path}: a gap of {dt[gap[0]]:.3f} s in the IMU at {t[gap[0]]:.3f} s")
    return ImuTrack(t, accel, gyro, described[0] if described[0] == described[1] else "/".join(described))
