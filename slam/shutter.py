"""Rolling shutter: a CMOS camera reads its rows top to bottom over a readout time, so in a moving
view each row sees the scene at its own instant. To first order a tracked point at row y is seen
(y / height - 1/2) x readout after the frame's middle row, displaced by that much of its image
velocity; moving it back along its own flow puts every point of a frame at one instant.

The readout is a camera's own (a GoPro's rows take ~10-20 ms); a calibration may give it
(`readout_s`). Without one it is measured: PnP residuals that grow with the row in the direction
each point flows are the readout, by least squares over every frame's inliers.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from slam.frontend import Tracks


@dataclass
class ShutterEvidence:
    """Sums over PnP inliers for the fit residual ≈ -row * flow * k (k: readout in frame intervals)."""

    cross: float = 0.0  # sum of g . (-r)
    energy: float = 0.0  # sum of g . g
    residual: float = 0.0  # sum of r . r
    count: int = 0

    def add(self, row: np.ndarray, flow: np.ndarray, residual: np.ndarray) -> None:
        finite = np.isfinite(residual).all(axis=1)  # a point the lens model cannot take
        row, flow, residual = row[finite], flow[finite], residual[finite]
        g = row[:, None] * flow
        self.cross += float(np.sum(g * -residual))
        self.energy += float(np.sum(g * g))
        self.residual += float(np.sum(residual * residual))
        self.count += residual.size

    def readout(self) -> tuple[float, float]:
        """(k, its 1-sigma) in frame intervals; (0, inf) without flow to tell."""
        if self.energy <= 0 or self.count < 10:
            return 0.0, float("inf")
        k = self.cross / self.energy
        noise = max(self.residual / self.count - k * k * self.energy / self.count, 1e-12)
        return k, float(np.sqrt(noise / self.energy))


def row_offsets(points: np.ndarray, height: int) -> np.ndarray:
    """Each point's read time relative to the frame's middle row, as a fraction of the readout."""
    return (points[:, 1] + 0.5) / height - 0.5


def point_flows(tracks: Tracks, f: int) -> np.ndarray:
    """(N, 2) px per frame of frame f's tracks: the central difference where the track is in both
    neighbouring frames, else the one-sided one, else 0."""
    ids, here = tracks.ids[f], tracks.points[f].astype(np.float64)
    flow, weight = np.zeros_like(here), np.zeros(len(ids))
    for other, sign in ((f - 1, 1.0), (f + 1, -1.0)):
        if 0 <= other < len(tracks.ids):
            _, mine, theirs = np.intersect1d(ids, tracks.ids[other], return_indices=True)
            flow[mine] += sign * (here[mine] - tracks.points[other][theirs])
            weight[mine] += 1
    return flow / np.maximum(weight, 1)[:, None]


def corrected(tracks: Tracks, readout_frames: float, height: int) -> Tracks:
    """The tracks with every point moved to its frame's middle-row instant."""
    points = [p.astype(np.float64) - (row_offsets(p, height) * readout_frames)[:, None] * point_flows(tracks, f)
              if len(p) else p for f, p in enumerate(tracks.points)]
    return replace(tracks, points=[p.astype(np.float32) for p in points])
