"""Frozen frames: a video that repeats a frame (a capture or transcoding glitch) shows the past at
the wrong time, and tracking it gives a confident wrong pose. A repeated frame is near-identical to
the one before it; so is every frame of a hand held still, which is why a run of them counts as
frozen only with evidence that the camera moved meanwhile: its IMU turning, or the image jumping
when the run ends (the video catching up)."""

from __future__ import annotations

import numpy as np

from umi2robot.trajectory import runs


def repeated_frames(change: np.ndarray, gyro: np.ndarray | None = None, still: float = 0.1,
                    turning: float = 0.2, jump: float = 4.0, min_jump: float = 10.0, max_run: int = 90) -> np.ndarray:
    """Frames that repeat an earlier one. change: per-frame image change (grey levels, inf first);
    gyro: |angular rate| (rad/s) at each frame, when the camera has an IMU. A run of frames changing
    by < `still` is frozen when the gyro exceeds `turning` in it, or when the frame after it changes
    by more than `jump` x the video's median change and `min_jump` grey levels (a camera held still
    sees small changes when something moves in view), in a run of at most `max_run` frames (a glitch,
    not a camera put down)."""
    frozen = np.zeros(len(change), bool)
    if len(change) < 3:
        return frozen
    typical = float(np.median(change[np.isfinite(change)]))
    for a, b in runs(change < still):
        turned = gyro is not None and float(np.max(gyro[a:b])) > turning
        caught_up = b < len(change) and b - a <= max_run and change[b] > max(jump * typical, min_jump)
        if turned or caught_up:
            frozen[a:b] = True
    return frozen
