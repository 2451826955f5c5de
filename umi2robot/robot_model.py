"""Pinocchio models of an embodiment: kinematics, dynamics and the curated collision pairs.

Plain functional calls in pinocchio's style: build once (`load_robot_model`), then pass
(model, data, q) around. pinocchio is imported here only, so the CLI stays fast.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from umi2robot.embodiment import Embodiment, EmbodimentError


@dataclass(frozen=True)
class RobotModel:
    embodiment: Embodiment
    model: "pinocchio.Model"  # noqa: F821 - fixed base; placo adds its own free-flyer
    collision_model: "pinocchio.GeometryModel"  # noqa: F821 - only the curated pairs are active
    q_index: np.ndarray  # embodiment joint i -> index into pinocchio q (revolute/prismatic: nq 1)
    v_index: np.ndarray  # embodiment joint i -> index into pinocchio v

    neutral: np.ndarray  # pinocchio's neutral configuration (continuous joints as cos/sin)
    # URDF <mimic> followers: their q index, their leader's embodiment index, multiplier, offset
    mimic: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray] = (np.zeros(0, int), np.zeros(0, int), np.zeros(0), np.zeros(0))

    def q_from_joints(self, joints: np.ndarray) -> np.ndarray:
        """Embodiment-ordered joint positions (J,) or (N, J) → pinocchio configuration(s), wheels at 0."""
        joints = np.asarray(joints)
        q = np.array(np.broadcast_to(self.neutral, (*joints.shape[:-1], len(self.neutral))))
        q[..., self.q_index] = joints
        follower, leader, multiplier, offset = self.mimic
        if len(follower):
            q[..., follower] = multiplier * joints[..., leader] + offset
        return q

    def lower_upper(self) -> tuple[np.ndarray, np.ndarray]:
        return self.model.lowerPositionLimit[self.q_index], self.model.upperPositionLimit[self.q_index]

    def velocity_limits(self) -> np.ndarray:
        return self.model.velocityLimit[self.v_index]


def meshes_as_convex_hulls(geometry: "pinocchio.GeometryModel") -> None:  # noqa: F821
    """Replace every mesh of a collision model by its convex hull, in place: GJK on hulls instead of
    mesh-mesh distances (seconds per configuration on a robot of meshes), and signed inside.
    qhull's hull, not coal's buildConvexRepresentation: that one keeps the mesh as it is, and GJK's
    hill-climbing support search on a non-convex mesh stops at local maxima (distances found 18 cm
    off on TIAGo Pro, depending on the previous query's cached guess)."""
    for g in geometry.geometryObjects:
        if hasattr(g.geometry, "buildConvexHull"):
            g.geometry.buildConvexHull(False, "Qt")  # Qt: triangulated facets
            g.geometry = g.geometry.convex


def load_robot_model(embodiment: Embodiment) -> RobotModel:
    import pinocchio as pin

    urdf = str(embodiment.urdf_path)
    model = pin.buildModelFromUrdf(urdf)
    collision = pin.buildGeomFromUrdf(model, urdf, pin.GeometryType.COLLISION)
    meshes_as_convex_hulls(collision)
    geoms_of_link: dict[str, list[int]] = {}  # every geometry of a link (a URDF link may have several)
    for i, g in enumerate(collision.geometryObjects):
        geoms_of_link.setdefault(model.frames[g.parentFrame].name, []).append(i)
    for a, b in embodiment.spec.collision_pairs:
        if a not in geoms_of_link or b not in geoms_of_link:
            raise EmbodimentError(f"{embodiment.path}: collision pair ({a}, {b}) names a link without collision geometry")
        for ga in geoms_of_link[a]:
            for gb in geoms_of_link[b]:
                collision.addCollisionPair(pin.CollisionPair(ga, gb))
    ids = [model.getJointId(name) for name in embodiment.joints]
    q_index = np.array([model.joints[i].idx_q for i in ids])
    v_index = np.array([model.joints[i].idx_v for i in ids])
    names = list(embodiment.mimics)
    mimic = (np.array([model.joints[model.getJointId(n)].idx_q for n in names], int),
             np.array([embodiment.joints.index(embodiment.mimics[n][0]) for n in names], int),
             np.array([embodiment.mimics[n][1] for n in names]), np.array([embodiment.mimics[n][2] for n in names]))
    return RobotModel(embodiment, model, collision, q_index, v_index, pin.neutral(model), mimic)


def frame_poses(robot: RobotModel, q: np.ndarray, frames: list[str]) -> dict[str, np.ndarray]:
    """4x4 poses of the named frames in the robot base frame at configuration q."""
    import pinocchio as pin

    data = robot.model.createData()
    pin.framesForwardKinematics(robot.model, data, q)
    return {f: data.oMf[robot.model.getFrameId(f)].homogeneous.copy() for f in frames}


def arm_joints(robot: RobotModel, side: str) -> list[str]:
    """The joints that move only this side's TCP (its kinematic chain less what the other side's
    shares, e.g. the waist), and its gripper: what holds still when that hand was not recorded."""
    model, spec = robot.model, robot.embodiment.spec

    def chain(s: str) -> set[int]:
        return set(model.supports[model.frames[model.getFrameId(spec.tcp_frames[s])].parentJoint])

    others = set().union(*(chain(s) for s in spec.tcp_frames if s != side))
    own = chain(side) - others
    return [j for j in robot.embodiment.joints if model.getJointId(j) in own or j == spec.grippers[side].joint]
