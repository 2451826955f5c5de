"""Per-episode feasibility report: tracking error, limits, collisions, smoothness, base motion."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from retarget.placement import Placement
from umi2robot.collision import min_distances
from umi2robot.embodiment import LIMIT_MARGIN_M, LIMIT_MARGIN_RAD, Embodiment
from umi2robot.geometry import invert, rotation_angle
from umi2robot.robot_model import RobotModel
from umi2robot.trajectory import frame_interval


def _stats(x: np.ndarray, scale: float = 1.0) -> dict:
    if len(x) == 0:
        return {"mean": None, "p95": None, "max": None}
    x = np.asarray(x) * scale
    return {"mean": float(x.mean()), "p95": float(np.percentile(x, 95)), "max": float(x.max())}


def stretches(bad: np.ndarray, reasons: dict[str, np.ndarray], t: np.ndarray, merge_gap: int = 2) -> list[dict]:
    """Contiguous runs of bad frames (gaps of ≤ merge_gap good frames merged), each with its reasons."""
    runs, k, n = [], 0, len(bad)
    while k < n:
        if not bad[k]:
            k += 1
            continue
        start = end = k
        while end + 1 < n and (bad[end + 1] or (end + 1 + merge_gap < n and bad[end + 1:end + 2 + merge_gap].any())):
            end += 1
        while not bad[end]:
            end -= 1
        why = sorted(name for name, flags in reasons.items() if flags[start:end + 1].any())
        runs.append({"start_frame": int(start), "end_frame": int(end + 1), "start_time": float(t[start]),
                     "end_time": float(t[end]), "reasons": why})
        k = end + 1
    return runs


def _time_at_limit_entry(emb: Embodiment, joints: np.ndarray) -> dict:
    fraction, revolute = emb.time_at_limit(joints).round(4).tolist(), emb.joint_limits()[2]
    by_kind = {kind: {j: f for j, f, r in zip(emb.joints, fraction, revolute) if r == want}
               for kind, want in (("revolute", True), ("prismatic", False))}
    return {"margin_rad": LIMIT_MARGIN_RAD, "margin_m": LIMIT_MARGIN_M, **by_kind}


@dataclass(frozen=True)
class FeasibilityConfig:
    """When a frame counts as feasible (report.json and the dataset's mask)."""

    reach_position: float = 0.01  # m: a frame is reached below this position error ...
    reach_orientation_deg: float = 5.0  # ... and below this orientation error
    collision_check_margin: float = 0.01  # m: closer than this counts as a self-collision violation


@dataclass
class SolvedFrames:
    """What the whole-body IK gave, frame by frame (retarget.pipeline.Retargeter.solve)."""

    joints: np.ndarray  # (N, J) in embodiment order
    reached: dict[str, np.ndarray]  # side → (N, 4, 4) TCP poses the robot reached, world
    qp_failures: int
    seconds: float


def build_report(robot: RobotModel, t: np.ndarray, targets: dict, valid: np.ndarray, solved: SolvedFrames, episode,
                 placement: Placement, feasibility: FeasibilityConfig) -> tuple[dict, np.ndarray]:
    """(report.json's content, the per-frame feasible flags it counts): the flags are what the
    dataset marks, so its mask and `feasible_fraction` are one array; the stretches merge short
    gaps for reading only."""
    hands, reached_all = _hand_errors(targets, solved.reached, valid, feasibility)
    reasons, numbers = _violations(robot, t, solved.joints, episode, feasibility.collision_check_margin)
    reasons = {"lost tracking": ~valid, "out of reach": valid & ~reached_all, **reasons}
    bad = np.any(np.stack(list(reasons.values())), axis=0)
    base = placement.T_world_base
    base_travel = float(np.linalg.norm(np.diff(base[:, :2, 3], axis=0), axis=1).sum()) if len(t) > 1 else 0.0
    report = {
        "frames": int(len(t)),
        "valid_frames": int(valid.sum()),
        "duration_s": float(t[-1] - t[0]) if len(t) else 0.0,
        "hands": hands,
        "reach_rate_both": float(reached_all[valid].mean()) if valid.any() else 0.0,  # every recorded hand reached
        "inter_gripper": _inter_gripper(targets, solved.reached, valid),
        "joint_limit_violations": int(reasons["joint limit"].sum()),
        "time_at_limit": _time_at_limit_entry(robot.embodiment, solved.joints),
        "velocity_limit_violations": int(reasons["velocity limit"].sum()),
        "collision": numbers["collision"],
        "jerk_rms_rad_s3": numbers["jerk_rms_rad_s3"],
        "base": {"moving": placement.moving, "travel_m": base_travel, "placement": placement.reason,
                 "wheel_speed_saturated_frames": int(reasons["wheel speed"].sum())},
        "qp_failures": int(solved.qp_failures),
        "solve_time_s": float(solved.seconds),
        "solve_ms_per_frame": float(1000 * solved.seconds / max(1, len(t))),
        "feasible_fraction": float(1 - bad.mean()) if len(t) else 0.0,
        "infeasible_stretches": stretches(bad, reasons, t),
    }
    return report, ~bad


def _hand_errors(targets: dict, reached: dict, valid: np.ndarray, feasibility: FeasibilityConfig) -> tuple[dict, np.ndarray]:
    """(per hand: position and orientation error statistics and reach rate; frames every hand reached)."""
    hands, reached_all = {}, valid.copy()
    for side in targets:
        pos = np.linalg.norm(reached[side][:, :3, 3] - targets[side][:, :3, 3], axis=1)
        rel = np.swapaxes(reached[side][:, :3, :3], 1, 2) @ targets[side][:, :3, :3]
        ori = np.degrees(rotation_angle(rel))
        hit = (pos < feasibility.reach_position) & (ori < feasibility.reach_orientation_deg)
        reached_all &= hit
        hands[side] = {"position_error_mm": _stats(pos[valid], 1000), "orientation_error_deg": _stats(ori[valid]),
                       "reach_rate": float(hit[valid].mean()) if valid.any() else 0.0}
    return hands, reached_all


def _inter_gripper(targets: dict, reached: dict, valid: np.ndarray) -> dict | None:
    """The two hands' relative pose: what a bimanual task needs kept (None with one hand)."""
    if len(targets) != 2:
        return None
    rel_target = invert(targets["left"]) @ targets["right"]
    rel_reached = invert(reached["left"]) @ reached["right"]
    rel_pos = np.linalg.norm(rel_target[:, :3, 3] - rel_reached[:, :3, 3], axis=1)
    rel_ori = np.degrees(rotation_angle(np.swapaxes(rel_reached[:, :3, :3], 1, 2) @ rel_target[:, :3, :3]))
    return {"position_error_mm": _stats(rel_pos[valid], 1000), "orientation_error_deg": _stats(rel_ori[valid])}


def _violations(robot: RobotModel, t: np.ndarray, joints: np.ndarray, episode, margin: float) -> tuple[dict, dict]:
    """(reason → per-frame flags for the robot's own limits; the collision and smoothness numbers)."""
    dt = frame_interval(t)
    lower, upper = robot.lower_upper()
    limit_bad = ((joints < lower - 1e-6) | (joints > upper + 1e-6)).any(axis=1)
    # timestamps written to the µs make finite-difference velocities off by up to 1 µs / dt: that is no violation
    resolution = 1e-6 / dt
    vel_bad = (np.abs(episode.joint_velocity) > robot.velocity_limits() * (1 + resolution + 1e-6) + 1e-9).any(axis=1)
    distance = min_distances(robot, joints)
    jerk = np.gradient(episode.joint_acceleration, dt, axis=0) if len(t) > 2 else np.zeros_like(joints)
    model, wheels = robot.model, robot.embodiment.wheels
    wheel_limit = model.velocityLimit[[model.joints[model.getJointId(w)].idx_v for w in wheels]] if wheels else np.zeros(0)
    wheel_bad = (np.abs(episode.wheel_velocity) > wheel_limit).any(axis=1) if len(wheel_limit) else np.zeros(len(t), bool)
    reasons = {"joint limit": limit_bad, "velocity limit": vel_bad, "self-collision": distance <= 0.0,
               "wheel speed": wheel_bad}
    if robot.embodiment.spec.base.type == "differential":  # its wheels cannot move it sideways
        reasons["sideways base motion"] = np.abs(episode.base_twist[:, 1]) > 1e-3
    numbers = {"collision": {"frames_in_collision": int((distance <= 0).sum()),
                             "frames_within_margin": int((distance < margin).sum()),
                             "margin_m": margin, "min_distance_m": float(distance.min()) if len(t) else None},
               "jerk_rms_rad_s3": float(np.sqrt(np.mean(jerk**2))) if len(t) else 0.0}
    return reasons, numbers


def summary_text(report: dict) -> str:
    hands = "both hands" if len(report["hands"]) == 2 else f"the {next(iter(report['hands']))} hand"
    lines = [f"{report['frames']} frames ({report['duration_s']:.1f} s), {report['valid_frames']} with {hands} tracked",
             f"feasible: {report['feasible_fraction']:.1%} of frames; reach (<1 cm, <5 deg) {hands}: {report['reach_rate_both']:.1%}"]
    if report.get("held_at_home"):
        lines.append(f"one-gripper recording: {', '.join(report['held_at_home'])} held at home (masked in the dataset)")
    for side, h in report["hands"].items():
        p, o = h["position_error_mm"], h["orientation_error_deg"]
        if p["mean"] is not None:
            lines.append(f"  {side:5s}: position mean {p['mean']:.2f} / p95 {p['p95']:.2f} / max {p['max']:.1f} mm, "
                         f"orientation p95 {o['p95']:.3f} deg, reach {h['reach_rate']:.1%}")
    c = report["collision"]
    lines.append(f"limits: {report['joint_limit_violations']} joint, {report['velocity_limit_violations']} velocity; "
                 f"collision: {c['frames_in_collision']} frames in contact, {c['frames_within_margin']} within "
                 f"{c['margin_m'] * 100:.0f} cm (min {c['min_distance_m'] * 100:.1f} cm)")
    at_limit = report.get("time_at_limit")
    if at_limit:
        revolute = at_limit["revolute"]
        worst = max(revolute, key=revolute.get, default=None)
        if worst is not None:
            lines.append(f"time at limits (within {at_limit['margin_rad']} rad): most {worst} {revolute[worst]:.1%} of frames")
    b = report["base"]
    lines.append(f"base: {'moving' if b['moving'] else 'fixed'} ({b['placement']}), travel {b['travel_m']:.2f} m, "
                 f"{b['wheel_speed_saturated_frames']} frames at wheel-speed limit")
    lines.append(f"QP failures: {report['qp_failures']}; solve {report['solve_ms_per_frame']:.2f} ms/frame")
    for s in report["infeasible_stretches"][:10]:
        lines.append(f"  infeasible frames {s['start_frame']}-{s['end_frame']} ({s['start_time']:.2f}-{s['end_time']:.2f} s): "
                     f"{', '.join(s['reasons'])}")
    if len(report["infeasible_stretches"]) > 10:
        lines.append(f"  ... {len(report['infeasible_stretches']) - 10} more stretches in report.json")
    return "\n".join(lines) + "\n"
