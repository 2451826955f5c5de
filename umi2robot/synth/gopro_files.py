"""GoPro-style MP4 files for synthetic sessions: H.264 video, a GPMF metadata track ('gpmd', one
payload per second with ACCL and GYRO as GoPro stores them: int16 samples, SCAL, SIUN, ORIN, TSMP,
and the camera's serial CASN) and a timecode track, so that the import reads our files through the
same parsers as a real camera's. Tests read what this writes with both GPMF parsers.

GPMF items are KLV: a FourCC key, a type char, a struct size (1 byte), a repeat count (2 bytes,
big-endian), then the big-endian data padded to 4 bytes; nested items have type 0 and their
length in bytes as struct size 1 x repeat.
"""

from __future__ import annotations

import struct
from datetime import datetime
from fractions import Fraction
from pathlib import Path

import numpy as np

ACCEL_SCALE = 1000  # raw / SCAL = m/s^2: 1 mm/s^2 steps, ±32 m/s^2
GYRO_SCALE = 2000  # rad/s: 0.5 mrad/s steps, ±16 rad/s


def _item(key: str, kind: str, size: int, repeat: int, data: bytes) -> bytes:
    return key.encode() + struct.pack(">cBH", kind.encode() if kind else b"\0", size, repeat) + data + b"\0" * (-len(data) % 4)


def _nest(key: str, children: list[bytes]) -> bytes:
    body = b"".join(children)
    return _item(key, "", 1, len(body), body)


def _string(key: str, text: str) -> bytes:
    raw = text.encode("latin-1")
    return _item(key, "c", 1, len(raw), raw)


def _samples(key: str, values: np.ndarray, scale: int) -> bytes:
    raw = np.clip(np.round(values * scale), -32768, 32767).astype(">i2")
    return _item(key, "s", 6, len(raw), raw.tobytes())


def gpmf_payload(serial: str, model: str, accel: np.ndarray, gyro: np.ndarray, total_before: int) -> bytes:
    """One second of telemetry: a DEVC with the device strings and an ACCL and a GYRO stream
    (samples in GoPro's standard order ZXY, SI units before scaling)."""
    streams = []
    for key, name, unit, values, scale in (("ACCL", "Accelerometer", b"m/s\xb2", accel, ACCEL_SCALE),
                                           ("GYRO", "Gyroscope", b"rad/s", gyro, GYRO_SCALE)):
        if len(values):
            streams.append(_nest("STRM", [
                _item("TSMP", "L", 4, 1, struct.pack(">I", total_before + len(values))),
                _string("STNM", name), _item("SIUN", "c", len(unit), 1, unit),
                _item("SCAL", "s", 2, 1, struct.pack(">h", scale)), _string("ORIN", "ZXY"),
                _samples(key, values, scale)]))
    return _nest("DEVC", [_item("DVID", "L", 4, 1, struct.pack(">I", 1)), _string("DVNM", model),
                          _string("CASN", serial), _string("MINF", model)] + streams)


def write_gopro_mp4(path: str | Path, frames, fps: Fraction, start: datetime, serial: str,
                    imu: np.ndarray | None = None, model: str = "umi2robot synthetic GoPro") -> None:
    """frames: (H, W, 3) RGB uint8 iterable; imu: (M, 7) t (s from the first frame), accel, gyro in
    GoPro's standard order, or None. The timecode is the start's time of day in frames."""
    import av

    rate = round(float(fps))
    midnight = start.replace(hour=0, minute=0, second=0, microsecond=0)
    seconds = (start - midnight).total_seconds()
    frame = int(round((seconds % 1) * rate))
    whole = int(seconds) + frame // rate
    timecode = f"{whole // 3600:02d}:{whole // 60 % 60:02d}:{whole % 60:02d}:{frame % rate:02d}"
    container = av.open(str(path), mode="w", format="mp4")
    container.metadata["creation_time"] = start.strftime("%Y-%m-%dT%H:%M:%S.%fZ")
    video = container.add_stream("libx264", rate=fps, options={"crf": "18", "preset": "veryfast"})
    video.metadata["timecode"] = timecode
    data = container.add_data_stream("bin_data")  # FFmpeg's mp4 muxer writes binary data as a 'gpmd' track
    data.metadata["handler_name"] = "GoPro MET"
    opened = False
    count = 0
    for image in frames:
        if not opened:
            video.width, video.height = image.shape[1], image.shape[0]
            video.pix_fmt = "yuv420p"
            opened = True
        out = av.VideoFrame.from_ndarray(image, format="rgb24")
        out.pts = count
        for packet in video.encode(out):
            container.mux(packet)
        count += 1
    for packet in video.encode(None):
        container.mux(packet)
    duration = count / float(fps)
    t = imu[:, 0] if imu is not None else np.zeros(0)
    total = 0
    for second in range(int(np.ceil(duration))):
        pick = (t >= second) & (t < second + 1) if imu is not None else np.zeros(0, bool)
        accel = imu[pick, 1:4] if imu is not None else np.zeros((0, 3))
        gyro = imu[pick, 4:7] if imu is not None else np.zeros((0, 3))
        packet = av.Packet(gpmf_payload(serial, model, accel, gyro, total))
        total += len(accel)
        packet.stream = data
        packet.time_base = Fraction(1, 1000)
        packet.pts = packet.dts = second * 1000
        packet.duration = int(min(1000, round((duration - second) * 1000)))
        container.mux(packet)
    container.close()
