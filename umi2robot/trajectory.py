"""Gripper trajectories: the data type slam/ writes and retarget/ reads.

A trajectory folder holds, on one common time grid (the session clock):

    left.tum, right.tum     TCP poses in the world frame (TUM: t tx ty tz qx qy qz qw), only
                            the grid frames that have one (a lost frame has no line, so an
                            evaluator that reads the TUM file alone never sees a made-up pose)
    left.tracked.tum, ...   the same, tracked frames only (no pose interpolated across a gap)
    grippers.csv            every grid timestamp, then per side: state (tracked / uncertain /
                            interpolated / lost), aperture (m), aperture confidence (0..1), and from slam the
                            position sigma (mm: 1-sigma RMS 3-D TCP error; empty where not posed)

A one-gripper recording has one hand: one TUM file, and grippers.csv has that side's columns only.

A synthetic session's `ground_truth/` folder (left_tcp.tum, left_aperture.csv, ...) is read too,
after resampling both hands onto one 30 Hz grid.
"""

from __future__ import annotations

import csv
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation, Slerp

from umi2robot.geometry import pose7_to_matrix, read_tum, write_tum

SIDES = ("left", "right")
TRACKED, INTERPOLATED, LOST = "tracked", "interpolated", "lost"
UNCERTAIN = "uncertain"  # posed, but slam's position sigma is over its bound (a weak view): a pose, not a measurement to trust
FPS = 30.0


@dataclass
class HandTrack:
    T_world_tcp: np.ndarray  # (N, 4, 4)
    aperture: np.ndarray  # (N,) metres
    state: np.ndarray  # (N,) str: tracked / interpolated / lost
    aperture_confidence: np.ndarray  # (N,)
    position_sigma: np.ndarray | None = None  # (N,) m, 1-sigma RMS 3-D TCP error (slam's; None: not estimated)

    @property
    def valid(self) -> np.ndarray:
        """Frames with a usable pose (lost frames and non-finite poses are not)."""
        finite = np.isfinite(self.T_world_tcp).all(axis=(1, 2))
        return finite & (self.state != LOST)


@dataclass
class BimanualTrajectory:
    t: np.ndarray  # (N,) seconds, session clock, fixed step 1/FPS
    hands: dict[str, HandTrack]  # both sides, or the one side of a one-gripper recording

    def __len__(self) -> int:
        return len(self.t)

    @property
    def sides(self) -> tuple[str, ...]:
        return tuple(s for s in SIDES if s in self.hands)

    def save(self, folder: str | Path) -> None:
        folder = Path(folder)
        folder.mkdir(parents=True, exist_ok=True)
        for side, hand in self.hands.items():
            write_tum(folder / f"{side}.tum", self.t[hand.valid], hand.T_world_tcp[hand.valid])
            tracked = hand.valid & (hand.state == TRACKED)  # for TUM-only tools: measured poses, none interpolated
            write_tum(folder / f"{side}.tracked.tum", self.t[tracked], hand.T_world_tcp[tracked])
        with open(folder / "grippers.csv", "w", newline="") as f:
            writer = csv.writer(f)
            sigma = {s for s in self.sides if self.hands[s].position_sigma is not None}
            writer.writerow(["timestamp"] + [f"{s}_{c}" for s in self.sides for c in
                                             ("state", "aperture", "aperture_confidence")
                                             + (("position_sigma_mm",) if s in sigma else ())])
            for k, t in enumerate(self.t):
                row = [f"{t:.6f}"]
                for s in self.sides:
                    h = self.hands[s]
                    row += [h.state[k], f"{h.aperture[k]:.6f}", f"{h.aperture_confidence[k]:.3f}"]
                    if s in sigma:
                        value = h.position_sigma[k]
                        row.append(f"{1000 * value:.3f}" if np.isfinite(value) and h.valid[k] else "")
                writer.writerow(row)


def resample_poses(t_src: np.ndarray, T_src: np.ndarray, t_dst: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """SE(3) interpolation (slerp + linear) of poses onto t_dst; (poses, inside-coverage mask)."""
    inside = (t_dst >= t_src[0]) & (t_dst <= t_src[-1])
    out = np.full((len(t_dst), 4, 4), np.nan)
    if inside.any():
        tq = t_dst[inside]
        slerp = Slerp(t_src, Rotation.from_matrix(T_src[:, :3, :3]))
        out[inside, :3, :3] = slerp(tq).as_matrix()
        for axis in range(3):
            out[inside, axis, 3] = np.interp(tq, t_src, T_src[:, axis, 3])
        out[inside, 3] = [0, 0, 0, 1]
    return out, inside


def runs(flags: np.ndarray) -> list[tuple[int, int]]:
    """[start, end) index ranges where flags is True."""
    edges = np.diff(np.concatenate([[0], np.asarray(flags).astype(np.int8), [0]]))
    return list(zip(np.flatnonzero(edges == 1).tolist(), np.flatnonzero(edges == -1).tolist()))


def frame_interval(t: np.ndarray, default: float = 1 / FPS) -> float:
    """The median interval (s) between timestamps t; `default` for fewer than two."""
    return float(np.median(np.diff(t))) if len(t) > 1 else default


def common_grid(starts: list[float], ends: list[float], fps: float = FPS) -> np.ndarray:
    """A fixed-step grid over the union of the streams' coverage."""
    t0, t1 = min(starts), max(ends)
    return t0 + np.arange(int(np.floor((t1 - t0) * fps + 1e-9)) + 1) / fps


def measured_trajectory(t_rows: np.ndarray, measured: dict[str, tuple[np.ndarray, np.ndarray]]) -> BimanualTrajectory:
    """Hands measured elsewhere (a UMI replay buffer, a dataset of end-effector poses): side →
    (T_world_tcp (N, 4, 4), width (N,)) at times t_rows (from 0), onto our grid, every frame tracked
    (those pipelines kept only what they tracked)."""
    grid = common_grid([0.0], [float(t_rows[-1])])
    hands = {}
    for side, (T, width) in measured.items():
        poses = resample_poses(t_rows, T, grid)[0] if len(t_rows) > 1 else np.repeat(T, len(grid), 0)
        hands[side] = HandTrack(poses, np.interp(grid, t_rows, width), np.full(len(grid), TRACKED, dtype=object),
                                np.ones(len(grid)))
    return BimanualTrajectory(grid, {s: hands[s] for s in SIDES if s in hands})


def nearest_rows(times: np.ndarray, fps: float, count: int) -> np.ndarray:
    """The rows (frames at `fps` from 0, `count` of them) nearest each time."""
    return np.clip(np.rint(np.asarray(times) * fps).astype(int), 0, count - 1)


def _aperture_csv(path: Path) -> np.ndarray:
    """(N, 2) time, aperture (m) from a `t,aperture` CSV; one sentence naming the file otherwise."""
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)  # numpy warns on a file with no rows
            rows = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    except (OSError, ValueError) as e:
        raise ValueError(f"{path}: not a readable aperture file (a header, then rows of t,aperture): {e}") from None
    if rows.size == 0 or rows.shape[1] != 2:
        raise ValueError(f"{path}: no rows of t,aperture" if rows.size == 0 else f"{path}: {rows.shape[1]} columns, "
                         "expected 2 (t,aperture)")
    if not np.isfinite(rows).all():
        line = 2 + int(np.argmax(~np.isfinite(rows).all(axis=1)))
        raise ValueError(f"{path} line {line}: NaN or inf")
    return rows


def from_ground_truth(folder: str | Path, fps: float = FPS) -> BimanualTrajectory:
    """Read a synthetic session's ground truth and resample its hands onto one grid."""
    folder = Path(folder)
    raw = {}
    for side in (s for s in SIDES if (folder / f"{s}_tcp.tum").exists()):
        t, pose7 = read_tum(folder / f"{side}_tcp.tum")
        if not len(t):
            raise ValueError(f"{folder / f'{side}_tcp.tum'}: no poses; a ground-truth trajectory needs at least one")
        raw[side] = (t, pose7_to_matrix(pose7), _aperture_csv(folder / f"{side}_aperture.csv"))
    grid = common_grid([r[0][0] for r in raw.values()], [r[0][-1] for r in raw.values()], fps)
    hands = {}
    for side, (t, T, aperture) in raw.items():
        poses, inside = resample_poses(t, T, grid)
        ap = np.interp(grid, aperture[:, 0], aperture[:, 1])
        state = np.where(inside, TRACKED, LOST).astype(object)
        hands[side] = HandTrack(poses, np.where(inside, ap, np.nan), state, inside.astype(float))
    return BimanualTrajectory(grid, hands)


def load_trajectory(folder: str | Path) -> BimanualTrajectory:
    """A trajectory folder (slam output) or a synthetic ground-truth folder; clear errors otherwise."""
    folder = Path(folder)
    if any((folder / f"{s}_tcp.tum").exists() for s in SIDES):
        return from_ground_truth(folder)
    if not (folder / "grippers.csv").exists():
        raise FileNotFoundError(f"{folder}: not a trajectory folder (no grippers.csv); "
                                "give slam output or a synthetic session's ground_truth folder")
    hands = {}
    with open(folder / "grippers.csv", newline="") as f:
        reader = csv.DictReader(f)
        rows = list(reader)
        sides = [s for s in SIDES if f"{s}_state" in (reader.fieldnames or [])]
    missing = [f"{s}.tum" for s in sides if not (folder / f"{s}.tum").exists()]
    if not sides or missing:
        raise FileNotFoundError(f"{folder}: not a trajectory folder (" + (f"missing {', '.join(missing)}" if missing
                                else "grippers.csv names no gripper") + "); give slam output or a synthetic "
                                "session's ground_truth folder")
    grid = np.array([float(r["timestamp"]) for r in rows])
    for side in sides:
        t, pose7 = read_tum(folder / f"{side}.tum")
        k = np.clip(np.searchsorted(grid, t - 1e-4), 0, max(len(grid) - 1, 0))
        if len(t) and (not len(grid) or np.abs(grid[k] - t).max() > 1e-4):
            raise ValueError(f"{folder / f'{side}.tum'}: poses at times that are not on the grid of grippers.csv")
        state = np.array([r[f"{side}_state"] for r in rows], dtype=object)
        poses = np.full((len(grid), 4, 4), np.nan)
        poses[k] = pose7_to_matrix(pose7)
        poses[state == LOST] = np.nan
        column = f"{side}_position_sigma_mm"
        sigma = (np.array([float(r[column]) / 1000 if r[column] else np.nan for r in rows])
                 if column in (reader.fieldnames or []) else None)
        hands[side] = HandTrack(poses, np.array([float(r[f"{side}_aperture"]) for r in rows]), state,
                                np.array([float(r[f"{side}_aperture_confidence"]) for r in rows]), sigma)
    return BimanualTrajectory(grid, hands)
