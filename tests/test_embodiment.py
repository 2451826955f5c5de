"""Embodiment specs: layouts by name, validation against the URDF, base and gripper mappings."""

from __future__ import annotations

import shutil

import numpy as np
import pytest
import yaml

from umi2robot.embodiment import ASSETS, EmbodimentError, load_embodiment


def test_x2w_layouts_match_the_paper():
    emb = load_embodiment("x2w")
    assert emb.action.dim == 25 and emb.state.dim == 89
    assert [b.name for b in emb.action.blocks] == ["joint_position", "wheel_velocity"]
    assert emb.state.block("left_ee_pose").items[-1] == "left_ee.qw"
    assert len(emb.joints) == 22 and len(emb.wheels) == 3
    assert emb.action.index("wheel_0.vel") == 22


def test_pack_unpack_round_trip_and_masks():
    emb = load_embodiment("x2w")
    rng = np.random.default_rng(0)
    q, qd = rng.normal(size=(5, 22)), rng.normal(size=(5, 22))
    vec, mask = emb.state.pack({"joint_position": q, "joint_velocity": qd})
    assert vec.shape == (5, 89)
    parts = emb.state.unpack(vec)
    np.testing.assert_array_equal(parts["joint_position"], q)
    np.testing.assert_array_equal(parts["joint_velocity"], qd)
    effort = emb.state.block("joint_effort").slice
    assert not mask[effort].any() and mask[emb.state.block("joint_position").slice].all()
    with pytest.raises(ValueError, match="22 items"):
        emb.state.pack({"joint_position": q[:, :5]})
    with pytest.raises(KeyError, match="unknown blocks"):
        emb.state.pack({"torque": q})


def test_second_robot_has_its_own_layout():
    x2w, dual = load_embodiment("x2w"), load_embodiment("dualarm")
    assert (dual.action.dim, dual.state.dim) == (14, 42)
    # the same joint sits at different indices: only names connect the two
    assert dual.action.index("left_gripper.pos") != x2w.action.index("left_gripper.pos")
    with pytest.raises(EmbodimentError, match="fixed base"):
        dual.wheel_velocities(np.zeros(3))


def test_omni_base_kinematics():
    emb = load_embodiment("x2w")
    base = emb.spec.base
    spin = emb.wheel_velocities(np.array([0.0, 0.0, 1.0]))
    np.testing.assert_allclose(spin, base.base_radius / base.wheel_radius)
    forward = emb.wheel_velocities(np.array([0.5, 0.0, 0.0]))
    assert abs(forward.sum()) < 1e-9  # symmetric 3-wheel base: translation does not spin it
    # the map is invertible: three wheels determine the planar twist
    twist = np.array([0.3, -0.2, 0.4])
    rows = np.stack([emb.wheel_velocities(e) for e in np.eye(3)], axis=1)
    np.testing.assert_allclose(np.linalg.solve(rows, emb.wheel_velocities(twist)), twist, atol=1e-12)


def test_aperture_to_gripper_joint():
    emb = load_embodiment("x2w")
    limits = (0.0, 0.045)
    np.testing.assert_allclose(emb.joint_for_aperture("left", np.array([0.0, 0.045, 0.09, 0.2]), limits),
                               [0.0, 0.0225, 0.045, 0.045])


def _broken_copy(tmp_path, edit) -> str:
    src = ASSETS / "x2w"
    shutil.copy(src / "x2w.urdf", tmp_path / "x2w.urdf")
    spec = yaml.safe_load((src / "x2w.yaml").read_text())
    edit(spec)
    path = tmp_path / "robot.yaml"
    path.write_text(yaml.safe_dump(spec))
    return str(path)


def test_validation_reports_every_mismatch_with_the_file(tmp_path):
    def edit(spec):
        spec["joints"][0] = "waist_twist"
        spec["tcp_frames"]["left"] = "left_palm"
        spec["state_dim"] = 90

    path = _broken_copy(tmp_path, edit)
    with pytest.raises(EmbodimentError) as err:
        load_embodiment(path)
    message = str(err.value)
    assert path in message
    assert "'waist_twist' is not in the URDF" in message
    assert "'left_palm'" in message
    assert "89 dimensions but state_dim says 90" in message
    assert "['waist_yaw'] are neither in `joints`, `wheels` nor `passive`" in message


def test_validation_rejects_unknown_keys_and_home_outside_limits(tmp_path):
    path = _broken_copy(tmp_path, lambda s: s.update(colour="red"))
    with pytest.raises(EmbodimentError, match="colour"):
        load_embodiment(path)
    path = _broken_copy(tmp_path, lambda s: s["home"].update(left_elbow=1.0))
    with pytest.raises(EmbodimentError, match="outside its limits"):
        load_embodiment(path)


def test_unknown_robot_name_lists_the_shipped_ones():
    with pytest.raises(EmbodimentError, match="dualarm, x2w"):
        load_embodiment("r2d2")


def test_wheel_geometry_must_match_the_urdf(tmp_path):
    path = _broken_copy(tmp_path, lambda s: s["base"].update(base_radius=0.3))
    with pytest.raises(EmbodimentError, match="wheel 'wheel_0' sits at"):
        load_embodiment(path)


def test_base_twist_inverts_the_wheel_kinematics_and_odometry_the_twists():
    from retarget.states import base_twists, integrate_base

    emb = load_embodiment("x2w")
    twist = np.random.default_rng(0).normal(size=(20, 3))
    np.testing.assert_allclose(emb.base_twist(emb.wheel_velocities(twist)), twist, atol=1e-12)
    poses = integrate_base(np.eye(4), twist, 1 / 30)
    np.testing.assert_allclose(base_twists(poses, 1 / 30)[:-1], twist, atol=1e-9)


def test_a_urdf_with_ros2_control_and_links_of_several_geometries(tmp_path):
    """<ros2_control> and <transmission> blocks have <joint> children that are not the robot's joints;
    a link with two collision geometries is checked with both."""
    from umi2robot.robot_model import load_robot_model

    folder = tmp_path / "x2w"
    shutil.copytree(ASSETS / "x2w", folder)
    urdf = folder / "x2w.urdf"
    text = urdf.read_text()
    extra = ('<ros2_control name="arms" type="system"><hardware><plugin>mock</plugin></hardware>'
             '<joint name="left_elbow"><command_interface name="position"/></joint></ros2_control>'
             '<transmission name="t"><type>SimpleTransmission</type><joint name="left_elbow">'
             '<hardwareInterface>PositionJointInterface</hardwareInterface></joint></transmission>')
    head_link = text.index('<link name="head">')
    collision = text.index("<collision>", head_link)
    end = text.index("</collision>", collision) + len("</collision>")
    second = ('<collision><origin xyz="0.3 0 0" rpy="0 0 0"/><geometry><sphere radius="0.05"/></geometry>'
              "</collision>")
    text = text[:end] + second + text[end:]
    urdf.write_text(text.replace("</robot>", extra + "</robot>"))
    emb = load_embodiment(folder / "x2w.yaml")  # validates against the URDF
    robot = load_robot_model(emb)
    shipped = load_robot_model(load_embodiment("x2w"))
    head_pairs = sum("head" in p for p in emb.spec.collision_pairs)
    assert head_pairs and len(robot.collision_model.collisionPairs) == len(shipped.collision_model.collisionPairs) + head_pairs


def test_base_kinds_wheel_kinematics():
    """omni with any number of wheels, mecanum, differential: wheel speeds from a twist and back."""
    from umi2robot.embodiment import DifferentialBase, MecanumBase, OmniBase

    twist = np.array([0.3, -0.2, 0.5])
    omni4 = OmniBase(type="omni", wheel_radius=0.05, base_radius=0.2, wheel_angles=[0.785, 2.356, 3.927, 5.498])
    mecanum = MecanumBase(type="mecanum", wheel_radius=0.05, half_length=0.2, half_width=0.15)
    for base in (omni4, mecanum):
        M = base.wheel_matrix()
        np.testing.assert_allclose(np.linalg.pinv(M) @ (M @ twist), twist, atol=1e-12)
    fl, fr, rl, rr = mecanum.wheel_matrix() @ [0.0, 0.1, 0.0]  # straight left: an X of rollers
    assert fl < 0 < fr and rl > 0 > rr and fl == pytest.approx(rr) and fr == pytest.approx(rl)
    assert np.allclose(mecanum.wheel_matrix() @ [0.1, 0, 0], 0.1 / 0.05)  # straight ahead: all wheels alike
    diff = DifferentialBase(type="differential", wheel_radius=0.1, track_width=0.5)
    left, right = diff.wheel_matrix() @ [0.2, 0.0, 1.0]  # forward while turning left: the right wheel faster
    assert left == pytest.approx((0.2 - 0.25) / 0.1) and right == pytest.approx((0.2 + 0.25) / 0.1)
    np.testing.assert_allclose(np.linalg.pinv(diff.wheel_matrix()) @ (diff.wheel_matrix() @ twist), [0.3, 0.0, 0.5])


def test_a_base_needs_its_number_of_wheels(tmp_path):
    folder = tmp_path / "x2w"
    shutil.copytree(ASSETS / "x2w", folder)
    spec = yaml.safe_load((folder / "x2w.yaml").read_text())
    spec["base"] = {"type": "mecanum", "wheel_radius": 0.06, "half_length": 0.2, "half_width": 0.2}
    (folder / "x2w.yaml").write_text(yaml.safe_dump(spec))
    with pytest.raises(EmbodimentError, match="a mecanum base needs 4 wheels in `wheels`, it lists 3"):
        load_embodiment(folder / "x2w.yaml")
    spec["base"] = {"type": "omni", "wheel_radius": 0.06, "base_radius": 0.25,
                    "wheel_angles": [1.5707963267948966, 3.6651914291880923, 5.759586531581287]}
    (folder / "x2w.yaml").write_text(yaml.safe_dump(spec))
    with pytest.raises(EmbodimentError, match=r"wheel 'wheel_0' sits at \(0.000, 0.220\) in the URDF"):
        load_embodiment(folder / "x2w.yaml")
