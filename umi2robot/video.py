"""Video I/O through PyAV: probe, read frames as numpy arrays, write H.264 or AV1."""

from __future__ import annotations

import os
import threading
from contextlib import contextmanager
from dataclasses import dataclass
from fractions import Fraction
from pathlib import Path
from typing import Iterator

import numpy as np


class VideoError(ValueError):
    pass


@dataclass(frozen=True)
class VideoInfo:
    width: int
    height: int
    frames: int  # counted from the packets, so a truncated file shows up here
    codec: str


def probe_video(path: str | Path) -> VideoInfo:
    import av

    try:
        with av.open(str(path)) as container:
            if not container.streams.video:
                raise VideoError(f"{path}: the file holds no video stream")
            stream = container.streams.video[0]
            frames = sum(1 for packet in container.demux(stream) if packet.size > 0)
            return VideoInfo(stream.codec_context.width, stream.codec_context.height, frames, stream.codec_context.name)
    except av.error.FFmpegError as e:
        raise VideoError(f"{path}: not a readable video ({e})") from None


def read_frames(path: str | Path, gray: bool = False) -> Iterator[np.ndarray]:
    """Decoded frames, (H, W, 3) RGB uint8 or (H, W) gray uint8; a decode error names the file and frame."""
    import av

    index = 0
    try:
        with av.open(str(path)) as container:
            stream = container.streams.video[0]
            stream.thread_type = "AUTO"
            for frame in container.decode(stream):
                if gray:
                    yield frame.to_ndarray(format="gray")
                else:
                    yield frame.to_ndarray(format="rgb24")
                index += 1
    except av.error.FFmpegError as e:
        raise VideoError(f"{path}: video unreadable at frame {index} ({e})") from None


def _thread_scheduling() -> dict[int, tuple[int, int]]:
    """This process's threads: native id → (scheduling policy, priority)."""
    out = {}
    for name in os.listdir("/proc/self/task"):
        try:
            out[int(name)] = (os.sched_getscheduler(int(name)), os.sched_getparam(int(name)).sched_priority)
        except OSError:  # the thread ended meanwhile
            pass
    return out


@contextmanager
def keep_scheduling():
    """Undo what the block does to thread scheduling: every thread that existed keeps its policy,
    and threads started in the block get that of the thread that started them.

    Why: SVT-AV1, when run as root (containers, CI), switches the thread that opens an encoder to
    SCHED_FIFO at priority 99, and the encoder's ~40 threads inherit it, as does every process
    started from that thread later. Real-time threads of equal priority never share a core by
    time slices, so a converter's worker pool then ran 2.6x slower than one session after another,
    and real-time threads starve everything else on the machine."""
    if not (hasattr(os, "sched_getscheduler") and os.path.isdir("/proc/self/task")):
        yield
        return
    before = _thread_scheduling()
    caller = before.get(threading.get_native_id(), (os.SCHED_OTHER, 0))
    try:
        yield
    finally:
        for tid, now in _thread_scheduling().items():
            want = before.get(tid, caller)
            if now != want:
                try:
                    os.sched_setscheduler(tid, want[0], os.sched_param(want[1]))
                except OSError:
                    pass


class VideoWriter:
    """`with VideoWriter(path, fps, codec="h264") as w: w.write(rgb)`; codec h264 (libx264) or av1 (SVT-AV1)."""

    def __init__(self, path: str | Path, fps: int, codec: str = "h264", crf: int = 18, gop: int | None = None,
                 preset: str | None = None, b_frames: bool = True):
        import av

        os.environ.setdefault("SVT_LOG", "1")  # SVT-AV1 prints its whole configuration at info level
        self._container = av.open(str(path), mode="w")
        self._fps = fps
        name = {"h264": "libx264", "av1": "libsvtav1"}[codec]
        self._stream = self._container.add_stream(name, rate=fps)
        self._stream.pix_fmt = "yuv420p"
        self._stream.time_base = Fraction(1, fps)
        self._frames = 0  # explicit pts: frame k shows at k / fps exactly (LeRobot checks to 1e-4 s)
        options = {"crf": str(crf)}
        if codec == "h264":
            options["preset"] = preset or "veryfast"
        else:
            options["preset"] = preset or "12"
        if gop:
            options["g"] = str(gop)
        if not b_frames and codec == "h264":
            options["bf"] = "0"
        self._stream.options = options
        self._opened = False

    @classmethod
    def for_dataset(cls, path: str | Path, fps: int, codec: str = "av1", crf: int | None = None) -> "VideoWriter":
        """LeRobot's settings: a key frame every 2 frames and no B-frames (readers seek to any
        frame), crf 30 for AV1 and 23 for H.264 unless given."""
        return cls(path, fps, codec=codec, crf=crf if crf is not None else (30 if codec == "av1" else 23), gop=2,
                   b_frames=False)

    def write(self, rgb: np.ndarray) -> None:
        import av

        if not self._opened:
            self._stream.height, self._stream.width = rgb.shape[:2]
            with keep_scheduling():
                self._stream.codec_context.open()
            self._opened = True
        import cv2

        # Convert here rather than in swscale, whose SIMD path made the bytes differ run to run.
        code = cv2.COLOR_GRAY2RGB if rgb.ndim == 2 else None
        rgb = cv2.cvtColor(rgb, code) if code is not None else rgb
        yuv = cv2.cvtColor(np.ascontiguousarray(rgb), cv2.COLOR_RGB2YUV_I420)
        frame = av.VideoFrame.from_ndarray(yuv, format="yuv420p")
        frame.pts, frame.time_base = self._frames, Fraction(1, self._fps)
        self._frames += 1
        for packet in self._stream.encode(frame):
            self._container.mux(packet)

    def close(self) -> None:
        for packet in self._stream.encode():
            self._container.mux(packet)
        self._container.close()

    def __enter__(self) -> "VideoWriter":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
