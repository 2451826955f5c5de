"""A gripper's finger-tag spacing range from its calibration video (UMI records one per gripper:
the fingers fully closed and fully opened in front of the camera).

The spacing of a frame is measured as slam measures the aperture (`slam.aperture`): each finger
tag's ray meets the plane of the fingers at their expected depth. The closed spacing is the median
of the frames within 2 mm of the range's low end (its 2nd percentile, so a few bad detections do
not set it), the open spacing the same at the high end.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from slam.aperture import finger_x
from slam.tags import detect_tags, find_tag_corners, make_detector
from umi2robot.fisheye import Fisheye
from umi2robot.session import FingerTags
from umi2robot.video import read_frames

MIN_FRAMES = 10
PLATEAU = 0.002  # m: frames this close to an end of the range count as resting there


@dataclass(frozen=True)
class SpacingRange:
    closed: float  # m, tag-centre distance with the fingers closed
    open: float
    frames_measured: int
    frames: int


def spacing_range(video: str | Path, camera: Fisheye, tags: FingerTags, percentile: float = 2.0) -> SpacingRange:
    """ValueError (one sentence, naming the video) when too few frames show both finger tags."""
    detector = make_detector(tags.dictionary)
    sizes = {i: tags.size for i in tags.ids}
    spacing, frames = [], 0
    for gray in read_frames(video, gray=True):
        frames += 1
        seen = {o.id: o for o in detect_tags(gray, camera, sizes, detector)}
        if all(i in seen and abs(seen[i].T_cam_tag[2, 3] - tags.expected_depth) < tags.depth_tolerance for i in tags.ids):
            left, right = (seen[i] for i in tags.ids)
            spacing.append(finger_x(right, tags.expected_depth) - finger_x(left, tags.expected_depth))
    if len(spacing) < MIN_FRAMES:
        raise ValueError(f"{video}: both finger tags {list(tags.ids)} were seen at the fingers' depth in "
                         f"{len(spacing)} of {frames} frames; a gripper-calibration video needs at least {MIN_FRAMES}")
    values = np.asarray(spacing)
    low, high = np.percentile(values, [percentile, 100 - percentile])
    # the fingers rest at each end: the median of the frames near an end, not its extreme, is the end
    closed = np.median(values[values <= low + PLATEAU])
    opened = np.median(values[values >= high - PLATEAU])
    return SpacingRange(float(closed), float(opened), len(values), frames)


def tag_pair_rates(video: str | Path, frames: int, dictionary: str, grippers: int = 4, samples: int = 60) -> dict[int, float]:
    """gripper g → share of `samples` frames spread over the video (of `frames` frames) where both of
    its finger tags (UMI: ids 6g and 6g + 1) are detected; what tells a camera's gripper without any
    calibration."""
    every = max(1, frames // samples)
    detector = make_detector(dictionary)
    seen = np.zeros(grippers)
    checked = 0
    for k, gray in enumerate(read_frames(video, gray=True)):
        if k % every:
            continue
        ids = {i for i, _ in find_tag_corners(gray, detector)}
        seen += [6 * g in ids and 6 * g + 1 in ids for g in range(grippers)]
        checked += 1
    return {g: float(seen[g] / max(1, checked)) for g in range(grippers)}
