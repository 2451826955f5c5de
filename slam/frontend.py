"""KLT front-end on the raw fisheye image: feature tracks with ids, and keyframes.

Tracks are pyramidal Lucas-Kanade with a forward-backward check, topped up with new corners
(away from existing tracks, inside the scene mask) whenever they thin out. A keyframe is taken
when the tracks have moved enough (median flow) or too many were lost since the last one.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np


@dataclass(frozen=True)
class FrontendConfig:
    max_corners: int = 600
    min_distance: int = 12  # px between corners
    quality: float = 0.005
    window: int = 11  # px: on these sharp images 11 tracks best (0.5 mm ATE vs 0.9 mm at 21) and 2x faster
    levels: int = 3
    fb_threshold: float = 1.0  # px forward-backward error
    # Sparse keyframes map faster and, with their longer baselines, no less accurately (a 20 s
    # session: 24 instead of 52 keyframes per camera, joint map 7.5 s instead of 21, ATE 0.6 mm)
    keyframe_flow: float = 0.075  # median displacement since the last keyframe, in image widths (72 px at 960)
    keyframe_survival: float = 0.5  # or fewer of its tracks survive
    max_keyframe_gap: int = 40  # frames
    loop_features: int = 1500  # ORB features per keyframe for links between distant keyframes (0: none)


@dataclass
class Tracks:
    """Per frame: track ids (N,) and pixel positions (N, 2); keyframe indices."""

    ids: list[np.ndarray] = field(default_factory=list)
    points: list[np.ndarray] = field(default_factory=list)
    keyframes: list[int] = field(default_factory=list)
    # per keyframe, for loop links: ORB keypoints (M, 2), descriptors (M, 32), a small thumbnail
    orb_points: list[np.ndarray] = field(default_factory=list)
    orb_descriptors: list[np.ndarray] = field(default_factory=list)
    thumbnails: list[np.ndarray] = field(default_factory=list)


class KLTFrontend:
    def __init__(self, mask: np.ndarray, config: FrontendConfig = FrontendConfig()):
        self.mask = (mask > 0).astype(np.uint8) * 255
        self.config = config
        self.tracks = Tracks()
        self._prev = None
        self._ids = np.zeros(0, np.int64)
        self._pts = np.zeros((0, 2), np.float32)
        self._next_id = 0
        self._kf_pts: dict[int, np.ndarray] = {}
        self._orb = cv2.ORB_create(config.loop_features) if config.loop_features else None

    def _detect(self, gray: np.ndarray) -> None:
        cfg = self.config
        need = cfg.max_corners - len(self._pts)
        if need < cfg.max_corners // 4:
            return
        mask = self.mask.copy()
        for x, y in self._pts:
            cv2.circle(mask, (int(x), int(y)), cfg.min_distance, 0, -1)
        corners = cv2.goodFeaturesToTrack(gray, need, cfg.quality, cfg.min_distance, mask=mask, blockSize=7)
        if corners is None:
            return
        corners = corners.reshape(-1, 2).astype(np.float32)
        new_ids = np.arange(self._next_id, self._next_id + len(corners))
        self._next_id += len(corners)
        self._ids = np.concatenate([self._ids, new_ids])
        self._pts = np.concatenate([self._pts, corners])

    def _track(self, gray: np.ndarray) -> None:
        cfg = self.config
        if self._prev is None or len(self._pts) == 0:
            return
        lk = dict(winSize=(cfg.window, cfg.window), maxLevel=cfg.levels,
                  criteria=(cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 30, 0.01))
        p0 = self._pts.reshape(-1, 1, 2)
        p1, st1, _ = cv2.calcOpticalFlowPyrLK(self._prev, gray, p0, None, **lk)
        back, st2, _ = cv2.calcOpticalFlowPyrLK(gray, self._prev, p1, None, **lk)
        fb = np.linalg.norm(back.reshape(-1, 2) - self._pts, axis=1)
        p1 = p1.reshape(-1, 2)
        h, w = gray.shape
        xi = np.clip(p1[:, 0].round().astype(int), 0, w - 1)
        yi = np.clip(p1[:, 1].round().astype(int), 0, h - 1)
        good = (st1.ravel() == 1) & (st2.ravel() == 1) & (fb < cfg.fb_threshold) & (self.mask[yi, xi] > 0)
        self._ids, self._pts = self._ids[good], p1[good]

    def _is_keyframe(self, index: int) -> bool:
        cfg = self.config
        if not self.tracks.keyframes:
            return True
        if index - self.tracks.keyframes[-1] >= cfg.max_keyframe_gap:
            return True
        alive = [i for i, tid in enumerate(self._ids) if tid in self._kf_pts]
        if len(alive) < cfg.keyframe_survival * max(1, len(self._kf_pts)):
            return True
        if alive:
            moved = np.linalg.norm(self._pts[alive] - np.array([self._kf_pts[self._ids[i]] for i in alive]), axis=1)
            return float(np.median(moved)) > cfg.keyframe_flow * self.mask.shape[1]
        return True

    def process(self, gray: np.ndarray) -> None:
        index = len(self.tracks.ids)
        self._track(gray)
        if self._is_keyframe(index):
            self._detect(gray)  # new corners start at keyframes, so every track begins in one
            self.tracks.keyframes.append(index)
            self._kf_pts = dict(zip(self._ids.tolist(), self._pts.copy()))
            if self._orb is not None:
                keypoints, descriptors = self._orb.detectAndCompute(gray, self.mask)
                self.tracks.orb_points.append(np.array([k.pt for k in keypoints], np.float32).reshape(-1, 2))
                self.tracks.orb_descriptors.append(descriptors if descriptors is not None else np.zeros((0, 32), np.uint8))
                thumb = cv2.resize(gray, (32, 32), interpolation=cv2.INTER_AREA).astype(np.float32)
                self.tracks.thumbnails.append((thumb - thumb.mean()) / (thumb.std() + 1e-6))
        self.tracks.ids.append(self._ids.copy())
        self.tracks.points.append(self._pts.copy())
        self._prev = gray
