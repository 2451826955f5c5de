"""Gripper aperture from the two finger tags.

The fingers slide sideways in a plane at a fixed depth from the camera, so each tag's position
comes from the ray to its centre meeting that plane; the tag's own size only gates the detection
by depth. The ray is the direction of the tag's pose (PnP on the undistorted corners): corners
pulled symmetrically inwards change the distance PnP finds, not the direction.
Width = x_right - x_left - spacing at closed.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from slam.tags import TagObservation
from umi2robot.session import FingerTags


@dataclass
class ApertureTrack:
    aperture: np.ndarray  # (N,) metres (interpolated where not measured)
    measured: np.ndarray  # (N,) bool: both tags seen at the expected depth
    confidence: np.ndarray  # (N,) 1 measured, decaying across interpolated gaps, 0 with no data


def finger_x(obs: TagObservation, depth: float) -> float:
    t = obs.T_cam_tag[:3, 3]
    return float(depth * t[0] / t[2])


def aperture_track(per_frame: list[dict[int, TagObservation]], tags: FingerTags,
                   closed_spacing: float, max_gap: int = 15) -> ApertureTrack:
    n = len(per_frame)
    width = np.full(n, np.nan)
    left_id, right_id = tags.ids
    for k, seen in enumerate(per_frame):
        if left_id in seen and right_id in seen:
            depths = [seen[i].T_cam_tag[2, 3] for i in (left_id, right_id)]
            if all(abs(d - tags.expected_depth) < tags.depth_tolerance for d in depths):
                width[k] = (finger_x(seen[right_id], tags.expected_depth)
                            - finger_x(seen[left_id], tags.expected_depth) - closed_spacing)
    measured = np.isfinite(width)
    confidence = measured.astype(float)
    if not measured.any():
        return ApertureTrack(np.full(n, np.nan), measured, confidence)
    idx = np.flatnonzero(measured)
    aperture = np.interp(np.arange(n), idx, width[idx])
    # confidence decays with the distance to the nearest measurement; long gaps stay flagged at 0
    frames = np.arange(n)
    after = np.clip(np.searchsorted(idx, frames), 0, len(idx) - 1)
    before = np.clip(after - 1, 0, len(idx) - 1)
    nearest = np.minimum(np.abs(idx[after] - frames), np.abs(frames - idx[before]))
    confidence = np.where(measured, 1.0, np.clip(1 - nearest / max_gap, 0, 1) * 0.5)
    return ApertureTrack(aperture, measured, confidence)
