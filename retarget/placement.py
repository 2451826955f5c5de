"""Where the robot stands: place the UMI world in front of the robot for the best reach.

A reachability map per hand (TCP voxel x approach-direction bin, filled by forward kinematics of
random configurations of that hand's whole kinematic chain, waist included) scores thousands of
SE(2) placements of the whole episode at once. The UMI world moves rigidly, so the two hands'
relative pose is kept exactly. Where no single placement reaches the episode, the base follows
a smoothed per-window placement and the wheels move it.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from umi2robot.robot_model import RobotModel
from umi2robot.trajectory import frame_interval


@dataclass(frozen=True)
class PlacementConfig:
    table_height: float = 0.75  # m: the UMI world's z = 0 (table-top tag) above the robot's floor
    voxel: float = 0.05
    samples: int = 15000
    azimuth_bins: int = 4
    elevation_bins: int = 3
    scored_frames: int = 150  # frames subsampled for the reach-map scores
    stance_distances: tuple[float, ...] = (0.45, 0.55, 0.65, 0.75, 0.85, 0.95)  # m behind the hands' centroid
    verified_candidates: int = 6  # best map candidates checked with IK
    verified_frames: int = 120  # tracked in time order, warm-started
    verify_iterations: int = 4
    held_groups: tuple[str, ...] = ("waist",)  # joints kept at home in the reach maps: the arms reach first
    window: float = 4.0  # s, for a moving base
    min_fixed_reach: float = 0.98  # below this fraction a fixed base is not enough
    # the base's planar pose (x m, y m, yaw rad) in the UMI world, given instead of searched: a
    # robot cell's one station at the table, the same for every episode (None: searched per episode)
    stance: tuple[float, float, float] | None = None


def _direction_bin(z_axes: np.ndarray, cfg: PlacementConfig) -> np.ndarray:
    az = np.arctan2(z_axes[..., 1], z_axes[..., 0])
    el = np.arcsin(np.clip(z_axes[..., 2], -1, 1))
    a = np.clip(((az + np.pi) / (2 * np.pi) * cfg.azimuth_bins).astype(int), 0, cfg.azimuth_bins - 1)
    e = np.clip(((el + np.pi / 2) / np.pi * cfg.elevation_bins).astype(int), 0, cfg.elevation_bins - 1)
    return a * cfg.elevation_bins + e


class ReachMap:
    """Occupancy of (voxel, approach bin) for one TCP frame, in the robot base frame."""

    def __init__(self, robot: RobotModel, frame: str, cfg: PlacementConfig, seed: int = 0):
        import pinocchio as pin

        model = robot.model
        data = model.createData()
        frame_id = model.getFrameId(frame)
        chain = set(model.supports[model.frames[frame_id].parentJoint])
        lower, upper = robot.lower_upper()
        rng = np.random.default_rng(seed)
        home = robot.embodiment.home_vector()
        held = {j for g in cfg.held_groups for j in robot.embodiment.spec.groups.get(g, [])}
        in_chain = np.array([model.getJointId(j) in chain and j not in held for j in robot.embodiment.joints])
        positions, axes = np.empty((cfg.samples, 3)), np.empty((cfg.samples, 3))
        for i in range(cfg.samples):
            joints = home.copy()
            joints[in_chain] = rng.uniform(lower[in_chain], upper[in_chain])
            pin.framesForwardKinematics(model, data, robot.q_from_joints(joints))
            pose = data.oMf[frame_id]
            positions[i], axes[i] = pose.translation, pose.rotation[:, 2]
        self.cfg = cfg
        self.origin = positions.min(axis=0) - cfg.voxel
        self.shape = np.ceil((positions.max(axis=0) + cfg.voxel - self.origin) / cfg.voxel).astype(int) + 1
        bins = cfg.azimuth_bins * cfg.elevation_bins
        self.occupied = np.zeros((*self.shape, bins), bool)
        v = self._voxel(positions)
        self.occupied[v[:, 0], v[:, 1], v[:, 2], _direction_bin(axes, cfg)] = True
        # Random samples leave holes inside the workspace: close them by one voxel.
        from scipy.ndimage import binary_dilation

        self.occupied = binary_dilation(self.occupied, structure=np.ones((3, 3, 3, 1), bool))

    def _voxel(self, p: np.ndarray) -> np.ndarray:
        return np.floor((p - self.origin) / self.cfg.voxel).astype(int)

    def reachable(self, positions: np.ndarray, z_axes: np.ndarray) -> np.ndarray:
        """positions, z_axes (..., 3) in the base frame → bool (...)."""
        v = self._voxel(positions)
        inside = np.all((v >= 0) & (v < self.shape), axis=-1)
        v = np.where(inside[..., None], v, 0)
        hit = self.occupied[v[..., 0], v[..., 1], v[..., 2], _direction_bin(z_axes, self.cfg)]
        return hit & inside


def planar_pose(x: float, y: float, yaw: float, z: float) -> np.ndarray:
    T = np.eye(4)
    c, s = np.cos(yaw), np.sin(yaw)
    T[:3, :3] = [[c, -s, 0], [s, c, 0], [0, 0, 1]]
    T[:3, 3] = [x, y, z]
    return T


@dataclass
class Placement:
    T_world_base: np.ndarray  # (N, 4, 4): the base pose per frame (constant for a fixed base)
    reach_estimate: float  # fraction of frames both hands are in the reach maps
    moving: bool
    reason: str


def _reachable(maps, targets, mask, xs, ys, yaws, z) -> np.ndarray:
    """Both hands reachable, for bases (xs, ys, yaws) broadcast against the masked frames:
    shape (C, 1) scores C candidates on every frame, shape (N,) one base per frame."""
    c, s = np.cos(yaws), np.sin(yaws)
    both = True
    for side, reach in maps.items():
        p, zax = targets[side][mask, :3, 3], targets[side][mask, :3, 2]
        dx, dy = p[..., 0] - xs, p[..., 1] - ys
        local = np.stack([c * dx + s * dy, -s * dx + c * dy, np.broadcast_to(p[..., 2] - z, dx.shape)], axis=-1)
        local_z = np.stack([c * zax[..., 0] + s * zax[..., 1], -s * zax[..., 0] + c * zax[..., 1],
                            np.broadcast_to(zax[..., 2], dx.shape)], axis=-1)
        both = both & reach.reachable(local, local_z)
    return both


def _score(maps, targets, valid, xs, ys, yaws, z) -> np.ndarray:
    """Reach fraction of the valid frames per candidate base (C,)."""
    return _reachable(maps, targets, valid, xs[:, None], ys[:, None], yaws[:, None], z).mean(axis=1)


def _subsample(valid, count):
    sub = np.zeros_like(valid)
    idx = np.flatnonzero(valid)
    sub[idx[np.linspace(0, len(idx) - 1, min(len(idx), count)).astype(int)]] = True
    return sub


def _stance_candidates(maps, targets, valid, centroid, yaw0, cfg, z):
    """Stances behind the hands' centroid (several distances, small side steps and turns),
    the reach maps' best first: the maps rank, IK decides."""
    xs, ys, yaws = [], [], []
    for d in cfg.stance_distances:
        for side in (-0.1, 0.0, 0.1):
            for dyaw in (-0.25, 0.0, 0.25):
                yaw = yaw0 + dyaw
                forward, left = np.array([np.cos(yaw), np.sin(yaw)]), np.array([-np.sin(yaw), np.cos(yaw)])
                x, y = centroid[:2] - d * forward + side * left
                xs.append(x), ys.append(y), yaws.append(yaw)
    xs, ys, yaws = map(np.array, (xs, ys, yaws))
    scores = _score(maps, targets, _subsample(valid, cfg.scored_frames), xs, ys, yaws, z)
    order = np.argsort(-scores, kind="stable")[:cfg.verified_candidates]
    return [((xs[k], ys[k], yaws[k]), float(scores[k])) for k in order]


# (T_world_base (N, 4, 4), frames mask) → (score, reach fraction): the score ranks (reach, then
# clearance and accuracy as tie-breaks), the fraction is what the placement reason reports
Verifier = Callable[[np.ndarray, np.ndarray], tuple[float, float]]


def place_base(maps: dict[str, ReachMap], targets: dict[str, np.ndarray], valid: np.ndarray, t: np.ndarray,
               cfg: PlacementConfig, forward_reach: float, verify: Verifier, can_move: bool = True,
               sideways: bool = True) -> Placement:
    """Search the base pose(s) in the UMI world (z fixed by the table height).

    The reach maps rank thousands of placements; `verify` (real IK on a subsample of frames)
    decides between the few best, since the maps only approximate orientation reach. sideways:
    False for a differential base, whose moving stance then goes only forward and back along its
    own heading (its wheels cannot move it sideways; the arms take up the rest)."""
    z = -cfg.table_height
    n = len(t)
    if not valid.any():
        return Placement(np.repeat(np.eye(4)[None], n, axis=0), 0.0, False, "no valid frame to place the robot for")
    checked = _subsample(valid, cfg.verified_frames)
    if cfg.stance is not None:
        poses = np.repeat(planar_pose(*cfg.stance, z)[None], n, axis=0)
        _, reach = verify(poses, checked)
        return Placement(poses, reach, False, f"the given stance reaches {reach:.0%} of the checked frames")
    # Initial guess: face the way the grippers point, stand back from the hands' centroid.
    approach = np.concatenate([targets[s][valid, :3, 2] for s in targets])
    heading = approach[:, :2].mean(axis=0)
    yaw0 = float(np.arctan2(heading[1], heading[0])) if np.linalg.norm(heading) > 1e-3 else 0.0
    centroid = np.concatenate([targets[s][valid, :3, 3] for s in targets]).mean(axis=0)
    best = None
    for (x, y, yaw), _ in _stance_candidates(maps, targets, valid, centroid, yaw0, cfg, z):
        poses = np.repeat(planar_pose(x, y, yaw, z)[None], n, axis=0)
        score, reach = verify(poses, checked)
        if best is None or score > best[1]:
            best = (poses, score, (x, y, yaw), reach)
    fixed, score, (x, y, yaw), reach = best
    if reach >= cfg.min_fixed_reach or not can_move:
        how = "" if can_move else " (the robot has a fixed base)"
        return Placement(fixed, reach, False, f"one base placement reaches {reach:.0%} of the checked frames{how}")
    # Moving base: the best fixed stance carried along with the hands' centroid, window by window
    # (a walk takes the hands metres away from any one stance; the hands keep their posture
    # relative to the body), then smoothed over time.
    fps = 1.0 / frame_interval(t)
    half = int(cfg.window * fps / 2)
    keys, poses = [], []
    for k in range(0, n, half):
        window = np.zeros(n, bool)
        window[max(0, k - half):k + half] = True
        window &= valid
        if window.sum() < 3:
            continue
        here = np.concatenate([targets[s][window, :3, 3] for s in targets]).mean(axis=0)
        shift = here[:2] - centroid[:2]
        if not sideways:  # non-holonomic: only along the heading
            heading = np.array([np.cos(yaw), np.sin(yaw)])
            shift = (shift @ heading) * heading
        wx, wy, wyaw = x + shift[0], y + shift[1], yaw  # the stance, carried along
        keys.append(k)
        poses.append((wx, wy, wyaw))
    if len(keys) < 2:
        return Placement(fixed, reach, False, f"one base placement reaches {reach:.0%}; the episode is too short to move")
    poses = np.array(poses)
    frame = np.arange(n)
    smooth = np.stack([np.interp(frame, keys, poses[:, i]) for i in range(3)], axis=1)
    kernel = np.hanning(max(3, int(fps)))  # ~1 s smoothing: no jerky wheel commands
    kernel /= kernel.sum()
    padded = np.pad(smooth, ((len(kernel), len(kernel)), (0, 0)), mode="edge")
    smooth = np.stack([np.convolve(padded[:, i], kernel, mode="same")[len(kernel):-len(kernel)] for i in range(3)], axis=1)
    moving = np.array([planar_pose(px, py, pyaw, z) for px, py, pyaw in smooth])
    score_moving, reach_moving = verify(moving, checked)
    if score_moving <= score:
        return Placement(fixed, reach, False, f"one base placement reaches {reach:.0%}; moving the base did not help")
    return Placement(moving, reach_moving, True,
                     f"one base placement reaches only {reach:.0%} of the checked frames; "
                     f"the base follows the hands ({reach_moving:.0%})")
