"""Robot states and actions from solved joint trajectories (embodiment layouts, by block name).

q̇ by central differences (pinocchio `difference`, so continuous joints wrap correctly), q̈ from a
smoothed q̇, τ by RNEA (fixed base: the base's own acceleration is neglected and the mask says
τ is estimated), EE poses in the base frame, wheels from the omnidirectional base kinematics.
The action at frame k is the joint target reached at frame k+1 and the wheel speed that gets there.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from umi2robot.geometry import continuous_pose7, invert
from umi2robot.robot_model import RobotModel


@dataclass
class EpisodeArrays:
    state: np.ndarray  # (N, state_dim)
    state_mask: np.ndarray  # (state_dim,) True where the value is supplied
    action: np.ndarray  # (N, action_dim)
    action_mask: np.ndarray
    joint_velocity: np.ndarray  # (N, J), for the report
    joint_acceleration: np.ndarray
    wheel_velocity: np.ndarray  # (N, W)
    base_twist: np.ndarray  # (N, 3): vx, vy (base frame), wz


def _smooth(x: np.ndarray, width: int = 5) -> np.ndarray:
    kernel = np.hanning(width + 2)[1:-1]
    kernel /= kernel.sum()
    padded = np.pad(x, ((width, width), (0, 0)), mode="edge")
    return np.stack([np.convolve(padded[:, i], kernel, mode="same") for i in range(x.shape[1])], axis=1)[width:-width]


def base_twists(T_world_base: np.ndarray, dt: float) -> np.ndarray:
    """Planar twist (vx, vy in the base frame, wz) of the base between consecutive frames (N, 3)."""
    n = len(T_world_base)
    twist = np.zeros((n, 3))
    if n < 2:
        return twist
    delta = invert(T_world_base[:-1]) @ T_world_base[1:]
    twist[:-1, 0] = delta[:, 0, 3] / dt
    twist[:-1, 1] = delta[:, 1, 3] / dt
    twist[:-1, 2] = np.arctan2(delta[:, 1, 0], delta[:, 0, 0]) / dt
    # a base that did not move has exactly zero twist (inverting its pose leaves ~1e-16 residues)
    twist[:-1][np.all(T_world_base[:-1] == T_world_base[1:], axis=(1, 2))] = 0.0
    twist[-1] = twist[-2]
    return twist


def integrate_base(T_start: np.ndarray, twists: np.ndarray, dt: float) -> np.ndarray:
    """The inverse of `base_twists`: poses (N + 1, 4, 4) from a start pose and N planar twists."""
    poses = [np.asarray(T_start, dtype=float)]
    for vx, vy, wz in np.asarray(twists, dtype=float).reshape(-1, 3):
        delta = np.eye(4)
        c, s = np.cos(wz * dt), np.sin(wz * dt)
        delta[:2, :2] = [[c, -s], [s, c]]
        delta[:2, 3] = vx * dt, vy * dt
        poses.append(poses[-1] @ delta)
    return np.array(poses)


def build_episode(robot: RobotModel, joints: np.ndarray, T_world_base: np.ndarray, dt: float,
                  held: tuple[str, ...] = (), unrecorded: tuple[str, ...] = ()) -> EpisodeArrays:
    """held: joints kept at home because their hand was not recorded, and unrecorded: those hands'
    sides. Their values stay in the vectors (home is what the robot is told to hold) but are masked:
    no recording says what that arm would have done."""
    import pinocchio as pin

    emb = robot.embodiment
    model, data = robot.model, robot.model.createData()
    n = len(joints)
    qs = robot.q_from_joints(joints)
    qd = np.zeros((n, model.nv))
    for k in range(n):
        a, b = max(0, k - 1), min(n - 1, k + 1)
        if b > a:
            qd[k] = pin.difference(model, qs[a], qs[b]) / ((b - a) * dt)
    qdd = np.gradient(_smooth(qd), dt, axis=0) if n > 2 else np.zeros_like(qd)
    tau = np.zeros((n, model.nv))
    tcp = [emb.spec.tcp_frames[s] for s in ("left", "right")]
    ee_matrices = np.zeros((2, n, 4, 4))
    frame_ids = [model.getFrameId(f) for f in tcp]
    for k in range(n):
        tau[k] = pin.rnea(model, data, qs[k], qd[k], qdd[k])
        pin.framesForwardKinematics(model, data, qs[k])
        for i, fid in enumerate(frame_ids):
            ee_matrices[i, k] = data.oMf[fid].homogeneous
    ee = {"left": continuous_pose7(ee_matrices[0]), "right": continuous_pose7(ee_matrices[1])}
    twist = base_twists(T_world_base, dt)
    wheels = emb.wheels
    wheel_vel = emb.wheel_velocities(twist) if wheels else np.zeros((n, 0))
    wheel_pos = np.vstack([np.zeros((1, len(wheels))), np.cumsum(wheel_vel[:-1] * dt, axis=0)]) if wheels else wheel_vel
    joint_vel = qd[:, robot.v_index]
    blocks = {
        "joint_position": joints, "joint_velocity": joint_vel, "joint_effort": tau[:, robot.v_index],
        "left_ee_pose": ee["left"], "right_ee_pose": ee["right"],
        "wheel_position": wheel_pos, "wheel_velocity": wheel_vel,
        # wheel_effort: nothing in a UMI recording says how hard the wheels push, so it stays masked
    }
    names = {b.name for b in emb.state.blocks}
    state, state_mask = emb.state.pack({k: v for k, v in blocks.items() if k in names})
    next_joints = np.vstack([joints[1:], joints[-1:]])
    action_blocks = {"joint_position": next_joints, "wheel_velocity": wheel_vel}
    action_names = {b.name for b in emb.action.blocks}
    action, action_mask = emb.action.pack({k: v for k, v in action_blocks.items() if k in action_names})
    unmeasured = {*held, *(f"{s}_ee" for s in unrecorded)}  # item names are "<joint>.<kind>" and "<side>_ee.<x>"
    for layout, mask in ((emb.state, state_mask), (emb.action, action_mask)):
        mask &= np.array([name.rsplit(".", 1)[0] not in unmeasured for name in layout.names])
    return EpisodeArrays(state, state_mask, action, action_mask, joint_vel, qdd[:, robot.v_index], wheel_vel, twist)
