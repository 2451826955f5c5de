"""The shipped robot models: generated URDFs, pinocchio/placo loading, home pose, reach."""

from __future__ import annotations

import numpy as np
import pytest

from umi2robot.assets.build_robots import ROBOTS, urdf_path
from umi2robot.collision import min_collision_distance
from umi2robot.embodiment import load_embodiment
from umi2robot.robot_model import frame_poses, load_robot_model


@pytest.mark.parametrize("name", sorted(ROBOTS))
def test_shipped_urdf_is_what_the_builder_writes(name):
    assert urdf_path(name).read_text() == ROBOTS[name]().to_xml(), "run python -m umi2robot.assets.build_robots"


def test_x2w_has_22_joints_and_3_wheels_in_pinocchio():
    robot = load_robot_model(load_embodiment("x2w"))
    kinds = [robot.model.joints[i].shortname() for i in range(1, robot.model.njoints)]
    assert len(kinds) == 25
    assert sum(k.startswith(("JointModelR", "JointModelP")) and "UB" not in k for k in kinds) == 22
    assert sum("UB" in k for k in kinds) == 3  # continuous (unbounded) wheels
    assert robot.model.nv == 25


def test_x2w_loads_in_placo_with_all_joints():
    import placo

    emb = load_embodiment("x2w")
    wrapper = placo.RobotWrapper(str(emb.urdf_path), placo.Flags.ignore_collisions)
    names = set(wrapper.joint_names())
    assert set(emb.joints) | set(emb.wheels) <= names
    assert wrapper.model.nv == 6 + 25  # placo adds a free-flyer


def test_masses_and_inertias_are_physical():
    robot = load_robot_model(load_embodiment("x2w"))
    masses = [inertia.mass for inertia in robot.model.inertias[1:]]
    assert all(m > 0 for m in masses)
    assert 50 < sum(m for m in masses) + robot.model.inertias[0].mass < 150
    for inertia in robot.model.inertias[1:]:
        assert np.all(np.linalg.eigvalsh(inertia.inertia) > 0)


@pytest.mark.parametrize("name", ["x2w", "dualarm"])
def test_home_pose_is_in_front_above_the_table_and_collision_free(name):
    emb = load_embodiment(name)
    robot = load_robot_model(emb)
    q = robot.q_from_joints(emb.home_vector())
    poses = frame_poses(robot, q, [emb.spec.tcp_frames["left"], emb.spec.tcp_frames["right"]])
    left, right = (poses[emb.spec.tcp_frames[s]][:3, 3] for s in ("left", "right"))
    for p in (left, right):
        assert p[0] > 0.3 and p[2] > 0.75, p
    assert left[1] > 0.1 and right[1] < -0.1
    distance, pair = min_collision_distance(robot, q)
    assert distance > 0.01, pair


def _reach(emb, frame: str, target: np.ndarray) -> tuple[float, float]:
    """placo IK of one TCP position from home; returns (position error m, min collision distance m)."""
    import placo

    wrapper = placo.RobotWrapper(str(emb.urdf_path), placo.Flags.ignore_collisions)
    for name, value in emb.spec.home.items():
        wrapper.set_joint(name, value)
    wrapper.update_kinematics()
    solver = placo.KinematicsSolver(wrapper)
    solver.mask_fbase(True)
    solver.enable_joint_limits(True)
    task = solver.add_position_task(frame, target)
    task.configure(frame, "soft", 1.0)
    posture = solver.add_joints_task()
    posture.set_joints({j: emb.spec.home.get(j, 0.0) for j in emb.joints})
    posture.configure("posture", "soft", 1e-4)
    for _ in range(300):
        solver.solve(True)
        wrapper.update_kinematics()
    error = np.linalg.norm(wrapper.get_T_world_frame(frame)[:3, 3] - target)
    robot = load_robot_model(emb)
    joints = np.array([wrapper.get_joint(j) for j in emb.joints])
    return float(error), min_collision_distance(robot, robot.q_from_joints(joints))[0]


def test_x2w_reaches_the_table_top_and_the_floor_basket():
    emb = load_embodiment("x2w")
    table_error, _ = _reach(emb, "left_tcp", np.array([0.55, 0.25, 0.78]))
    basket_error, basket_clearance = _reach(emb, "left_tcp", np.array([0.55, 0.25, 0.30]))  # inside a basket on the floor
    assert table_error < 0.005
    assert basket_error < 0.005
    assert basket_clearance > 0.0
