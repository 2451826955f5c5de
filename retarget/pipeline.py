"""UMI gripper trajectories → feasible robot actions and states, with a feasibility report.

    retargeter = Retargeter(load_embodiment("x2w"))
    result = retargeter.run(load_trajectory("slam_out/"))
    write_result(result, "retarget_out/")
"""

from __future__ import annotations

import dataclasses
import json
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from retarget.placement import Placement, PlacementConfig, ReachMap, place_base
from retarget.report import FeasibilityConfig, SolvedFrames, build_report, summary_text
from retarget.solver import SolverConfig, WholeBodyIK
from retarget.states import EpisodeArrays, build_episode
from umi2robot.collision import min_distances
from umi2robot.embodiment import Embodiment
from umi2robot.geometry import pose7_to_matrix, rotation_angle, write_tum
from umi2robot.outputs import claim_output
from umi2robot.robot_model import RobotModel, arm_joints, frame_poses, load_robot_model
from umi2robot.trajectory import SIDES, BimanualTrajectory, frame_interval

_REACH_MAPS: dict[tuple, dict[str, ReachMap]] = {}  # per process: built once per embodiment


@dataclass(frozen=True)
class RetargetConfig:
    solver: SolverConfig = field(default_factory=SolverConfig)
    placement: PlacementConfig = field(default_factory=PlacementConfig)
    feasibility: FeasibilityConfig = field(default_factory=FeasibilityConfig)


@dataclass
class RetargetResult:
    t: np.ndarray
    joints: np.ndarray  # (N, J) in embodiment order
    episode: EpisodeArrays
    T_world_base: np.ndarray  # (N, 4, 4): the base in the UMI world
    targets: dict[str, np.ndarray]  # robot TCP targets, world (N, 4, 4)
    reached: dict[str, np.ndarray]
    valid: np.ndarray
    report: dict
    embodiment: Embodiment
    feasible: np.ndarray  # (N,) bool: the frames report.json counts feasible (the dataset's mask)


def _held(poses: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """Invalid frames take the last valid pose (the first valid one before it): never NaN to the solver."""
    out = poses.copy()
    idx = np.flatnonzero(valid)
    if len(idx) == 0:
        return np.repeat(np.eye(4)[None], len(poses), axis=0)
    source = np.maximum.accumulate(np.where(valid, np.arange(len(valid)), -1))
    source[source < 0] = idx[0]
    return out[source]


class Retargeter:
    def __init__(self, embodiment: Embodiment, config: RetargetConfig = RetargetConfig()):
        self.embodiment, self.config = embodiment, config
        self.robot: RobotModel = load_robot_model(embodiment)
        self.T_umi_robot_tcp = pose7_to_matrix(np.array(embodiment.spec.umi_tcp_to_robot_tcp))
        key = (str(embodiment.path), config.placement.voxel, config.placement.samples)
        if key not in _REACH_MAPS:
            _REACH_MAPS[key] = {s: ReachMap(self.robot, embodiment.spec.tcp_frames[s], config.placement) for s in SIDES}
        self.reach_maps = _REACH_MAPS[key]
        home = self.robot.q_from_joints(embodiment.home_vector())
        poses = frame_poses(self.robot, home, [embodiment.spec.tcp_frames[s] for s in SIDES])
        self.home_forward_reach = float(np.mean([p[0, 3] for p in poses.values()]))
        self._placement_iks: dict[tuple, WholeBodyIK] = {}  # by recorded sides: same constraints as the real solve

    def held_joints(self, sides: tuple[str, ...]) -> tuple[str, ...]:
        """The arms of the hands not recorded (a one-gripper recording): they hold their home pose."""
        return tuple(j for s in SIDES if s not in sides for j in arm_joints(self.robot, s))

    def _ik(self, sides: tuple[str, ...]) -> WholeBodyIK:
        if sides not in self._placement_iks:
            self._placement_iks[sides] = WholeBodyIK(self.embodiment, self.config.solver, sides, self.held_joints(sides))
        return self._placement_iks[sides]

    def run(self, trajectory: BimanualTrajectory) -> RetargetResult:
        targets, valid = self.robot_targets(trajectory)
        sides = tuple(targets)
        placement = place_base({s: self.reach_maps[s] for s in sides}, targets, valid, trajectory.t,
                               self.config.placement, self.home_forward_reach,
                               lambda base, frames: self.reach_fraction(targets, base, frames),
                               can_move=bool(self.embodiment.wheels),
                               sideways=self.embodiment.spec.base.type != "differential")
        solved = self.solve(targets, trajectory, placement)
        dt = frame_interval(trajectory.t)
        held = self.held_joints(sides)
        episode = build_episode(self.robot, solved.joints, placement.T_world_base, dt, held,
                                tuple(s for s in SIDES if s not in sides))
        report, feasible = build_report(self.robot, trajectory.t, targets, valid, solved, episode, placement,
                                        self.config.feasibility)
        report["held_at_home"] = list(held)
        return RetargetResult(trajectory.t, solved.joints, episode, placement.T_world_base, targets, solved.reached, valid,
                              report, self.embodiment, feasible)

    def reach_fraction(self, targets, T_world_base: np.ndarray, frames: np.ndarray) -> tuple[float, float]:
        """Placement score: track the given (sub-sampled) frames with this base and count the
        frames every recorded hand reaches; among equals, more self-collision clearance and less error win."""
        ik = self._ik(tuple(targets))
        idx = np.flatnonzero(frames)
        ik.reset(self.embodiment.home_vector(), T_world_base[idx[0]])
        ik.solver.enable_velocity_limits(False)  # sub-sampled frames are further apart than one step
        hits, errors, solved = [], [], []
        for i, k in enumerate(idx):
            ik.set_base(T_world_base[k])
            ik.step({s: targets[s][k] for s in targets}, 60 if i == 0 else self.config.placement.verify_iterations)
            hits.append(all(_reached(ik.tcp_pose(s), targets[s][k], self.config) for s in targets))
            errors.append(max(np.linalg.norm(ik.tcp_pose(s)[:3, 3] - targets[s][k][:3, 3]) for s in targets))
            solved.append(ik.joints())
        solved = np.array(solved)
        clearance = min_distances(self.robot, solved, cap=0.05).mean() / 0.05
        at_limit = self.embodiment.time_at_limit(solved)[self.embodiment.joint_limits()[2]].max(initial=0.0)
        # 1 mm mean error costs 1 % reach; among stances that reach alike, clearance and joints off their limits win
        score = np.mean(hits) + 0.01 * clearance - 0.05 * at_limit - 10.0 * np.mean(errors)
        return float(score), float(np.mean(hits))

    def robot_targets(self, trajectory: BimanualTrajectory) -> tuple[dict[str, np.ndarray], np.ndarray]:
        """UMI TCP → robot TCP through the embodiment's fixed transform, for the recorded hands;
        invalid frames held."""
        valid = np.logical_and.reduce([trajectory.hands[s].valid for s in trajectory.sides])
        targets = {s: _held(trajectory.hands[s].T_world_tcp, valid) @ self.T_umi_robot_tcp for s in trajectory.sides}
        return targets, valid

    def solve(self, targets, trajectory: BimanualTrajectory, placement: Placement) -> SolvedFrames:
        emb = self.embodiment
        sides = tuple(targets)
        n = len(trajectory)
        # the QP's velocity budget per frame is the trajectory's own frame interval, not a fixed 1/30 s
        dt = frame_interval(trajectory.t, self.config.solver.dt)
        solver = dataclasses.replace(self.config.solver, dt=dt)
        ik = WholeBodyIK(emb, solver, sides, self.held_joints(sides))
        lower, upper = self.robot.lower_upper()
        gripper_index = {s: emb.joints.index(emb.spec.grippers[s].joint) for s in sides}
        gripper_targets = {}
        for s in sides:
            j = gripper_index[s]
            aperture = trajectory.hands[s].aperture.astype(float)
            finite = np.isfinite(aperture)
            aperture = np.interp(np.arange(n), np.flatnonzero(finite), aperture[finite]) if finite.any() else np.zeros(n)
            wanted = emb.joint_for_aperture(s, aperture, (lower[j], upper[j]))
            step = self.robot.velocity_limits()[j] * dt
            gripper_targets[s] = _rate_limited(wanted, step)
        joints = np.empty((n, len(emb.joints)))
        reached = {s: np.empty((n, 4, 4)) for s in sides}
        failures = 0
        start = time.perf_counter()
        ik.reset(emb.home_vector(), placement.T_world_base[0])
        failures += ik.converge({s: targets[s][0] for s in sides})
        for k in range(n):
            ik.set_base(placement.T_world_base[k])
            failures += ik.step({s: targets[s][k] for s in sides})
            q = ik.joints()
            for s in sides:
                q[gripper_index[s]] = gripper_targets[s][k]
                ik.robot.set_joint(emb.spec.grippers[s].joint, float(gripper_targets[s][k]))
            if emb.mimics:
                ik.follow_mimics()  # the fingers that follow the gripper joints
            for s in sides:
                reached[s][k] = ik.tcp_pose(s)
            joints[k] = q
        return SolvedFrames(joints, reached, failures, time.perf_counter() - start)


def _reached(T: np.ndarray, target: np.ndarray, config: RetargetConfig) -> bool:
    position = np.linalg.norm(T[:3, 3] - target[:3, 3])
    angle = np.degrees(rotation_angle(T[:3, :3].T @ target[:3, :3]))
    return bool(position < config.feasibility.reach_position and angle < config.feasibility.reach_orientation_deg)


def _rate_limited(x: np.ndarray, max_step: float) -> np.ndarray:
    out = np.empty_like(x)
    out[0] = x[0]
    for k in range(1, len(x)):
        out[k] = out[k - 1] + np.clip(x[k] - out[k - 1], -max_step, max_step)
    return out


def write_result(result: RetargetResult, out: str | Path, trajectory_dir: str | Path | None = None,
                 overwrite: bool = False) -> Path:
    """episode.parquet (timestamp, action, observation.state, flags), base.tum, meta.json, report.json,
    summary.txt, into `out`: new, empty or an earlier retarget output (umi2robot.outputs)."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    out = claim_output(out, "retarget", overwrite=overwrite)
    emb, ep = result.embodiment, result.episode
    bad = ~result.feasible
    table = pa.table({
        "timestamp": pa.array(result.t - result.t[0], pa.float64()),
        "frame_index": pa.array(np.arange(len(result.t)), pa.int64()),
        "action": pa.FixedSizeListArray.from_arrays(pa.array(ep.action.ravel(), pa.float32()), emb.action.dim),
        "observation.state": pa.FixedSizeListArray.from_arrays(pa.array(ep.state.ravel(), pa.float32()), emb.state.dim),
        "valid": pa.array(result.valid),
        "feasible": pa.array(~bad),
    })
    pq.write_table(table, out / "episode.parquet")
    write_tum(out / "base.tum", result.t, result.T_world_base)
    for s in result.targets:
        write_tum(out / f"{s}_target.tum", result.t, result.targets[s])
        write_tum(out / f"{s}_reached.tum", result.t, result.reached[s])
    meta = {"robot": emb.name, "embodiment": str(emb.path), "session_clock_start": float(result.t[0]),
            "trajectory_dir": str(Path(trajectory_dir).resolve()) if trajectory_dir else None,
            "action_names": list(emb.action.names), "state_names": list(emb.state.names),
            "action_mask": ep.action_mask.tolist(), "state_mask": ep.state_mask.tolist(),
            "hands": list(result.targets), "held_at_home": result.report["held_at_home"],
            "estimated": {"joint_position": "whole-body IK", "joint_velocity": "finite differences",
                          "joint_effort": "inverse dynamics (RNEA, fixed base)", "ee_pose": "forward kinematics",
                          "wheel_position": "integrated base kinematics", "wheel_velocity": "base kinematics",
                          "wheel_effort": "not available (masked)"}}
    (out / "meta.json").write_text(json.dumps(meta, indent=1))
    (out / "report.json").write_text(json.dumps(result.report, indent=1))
    (out / "summary.txt").write_text(summary_text(result.report))
    return out
