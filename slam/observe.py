"""One pass over a wrist video: KLT tracks and keyframes, finger tags, world-tag sightings.

This is all the pipeline reads from the pixels, so the video is decoded once: the world tag's
sightings keep a small crop each (some of them), refined on the tag's edges at the end.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from slam.frontend import FrontendConfig, KLTFrontend, Tracks
from slam.tags import REFINE_MARGIN, TagObservation, detect_tags, make_detector, refine_tag_pose, tag_crop
from umi2robot.fisheye import Fisheye
from umi2robot.session import Session
from umi2robot.video import read_frames


@dataclass
class CameraObservations:
    side: str
    tracks: Tracks
    fingers: list[dict[int, TagObservation]]  # per frame: finger tag id → observation
    world_seen: np.ndarray  # (N,) bool: frames that saw the world tag
    world_corners: dict[int, np.ndarray]  # an even spread of them: frame → (4, 2) edge-refined corner pixels
    change: np.ndarray = field(default_factory=lambda: np.zeros(0))  # (N,) grey-level change from the frame before
    brightness: np.ndarray = field(default_factory=lambda: np.zeros(0))  # (N,) mean grey level in view (auto exposure)
    timings: dict = field(default_factory=dict)

    @property
    def frames(self) -> int:
        return len(self.fingers)


def camera_model(session: Session, side: str) -> Fisheye:
    c = session.stream(side).calibration
    return Fisheye(c.width, c.height, tuple(c.params))


def observe_camera(session: Session, side: str, config: FrontendConfig = FrontendConfig(),
                   tag_refinements: int = 80, crop_every: int = 4) -> CameraObservations:
    """side: a wrist camera, or "mapping" (the session's mapping video). tag_refinements: world-tag
    sightings refined on their edges, spread over the video, from the crops of every
    `crop_every`-th sighting."""
    import cv2

    cv2.setNumThreads(1)  # one process per camera already fills the cores
    stream = session.stream(side)
    calib, camera = stream.calibration, camera_model(session, side)
    world = session.calibration.world_tag
    sizes = {i: calib.finger_tags.size for i in calib.finger_tags.ids}
    if world is not None:
        sizes[world.id] = world.size
    mask = stream.mask()
    frontend = KLTFrontend(mask, config)
    detector = make_detector(calib.finger_tags.dictionary)
    fingers, world_obs, crops = [], {}, {}
    change, brightness, previous, visible = [np.inf], [], None, None
    start = time.perf_counter()
    for k, gray in enumerate(read_frames(stream.video, gray=True)):
        small = cv2.resize(gray, (gray.shape[1] // 4, gray.shape[0] // 4), interpolation=cv2.INTER_AREA)
        if previous is None:
            visible = cv2.resize(mask, small.shape[::-1], interpolation=cv2.INTER_NEAREST) > 0
        else:
            change.append(float(cv2.absdiff(small, previous)[visible].mean()))
        brightness.append(float(small[visible].mean()))
        previous = small
        # KLT assumes a point keeps its grey level: under auto exposure it does only relative to the
        # frame's, so the tracker sees every frame at the first frame's mean brightness
        frontend.process(cv2.convertScaleAbs(gray, alpha=brightness[0] / max(brightness[-1], 1.0)))
        seen = {o.id: o for o in detect_tags(gray, camera, sizes, detector)}
        if world is not None and world.id in seen:
            world_obs[k] = seen.pop(world.id)
            if (len(world_obs) - 1) % crop_every == 0:
                crop, origin = tag_crop(gray, world_obs[k].corners, REFINE_MARGIN)
                crops[k] = (crop.copy(), origin)
        fingers.append(seen)
    timings = {"frontend_s": time.perf_counter() - start}
    start = time.perf_counter()
    chosen = sorted(crops)[:: max(1, int(np.ceil(len(crops) / max(1, tag_refinements))))]
    refined = {k: refine_tag_pose(crops[k][0], world_obs[k], camera, world.size, origin=crops[k][1]).corners
               for k in chosen}
    timings["tag_refinement_s"] = time.perf_counter() - start
    seen = np.zeros(len(fingers), bool)
    seen[list(world_obs)] = True
    return CameraObservations(side, frontend.tracks, fingers, seen, refined, np.array(change[:len(fingers)]),
                              np.array(brightness), timings)
