"""retarget/: synthetic ground-truth trajectories through whole-body IK onto X2W (and another robot)."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pyarrow.parquet as pq
import pytest

from retarget.pipeline import Retargeter, write_result
from umi2robot.embodiment import EmbodimentError, load_embodiment
from umi2robot.geometry import invert
from umi2robot.synth.generate import SynthConfig, synthesize
from umi2robot.trajectory import LOST, load_trajectory


@pytest.fixture(scope="module")
def truth_dir(tmp_path_factory):
    out = synthesize(tmp_path_factory.mktemp("traj") / "s", SynthConfig(seed=1, seconds=8.0), render=False)
    return out / "ground_truth"


@pytest.fixture(scope="module")
def x2w_result(truth_dir):
    return Retargeter(load_embodiment("x2w")).run(load_trajectory(truth_dir))


def test_x2w_tracks_the_grippers_within_limits(x2w_result):
    report = x2w_result.report
    assert report["reach_rate_both"] > 0.97
    for hand in report["hands"].values():
        assert hand["position_error_mm"]["mean"] < 1.0
        assert hand["orientation_error_deg"]["p95"] < 0.5
    assert report["joint_limit_violations"] == 0
    assert report["velocity_limit_violations"] == 0
    assert report["collision"]["frames_within_margin"] == 0
    assert report["qp_failures"] == 0
    assert report["inter_gripper"]["position_error_mm"]["p95"] < 5.0


def test_reached_poses_are_forward_kinematics_of_the_joints(x2w_result):
    from umi2robot.robot_model import frame_poses, load_robot_model

    emb = x2w_result.embodiment
    robot = load_robot_model(emb)
    for k in (10, 100, 200):
        pose = frame_poses(robot, robot.q_from_joints(x2w_result.joints[k]), ["left_tcp"])["left_tcp"]
        world = x2w_result.T_world_base[k] @ pose
        np.testing.assert_allclose(world, x2w_result.reached["left"][k], atol=1e-6)


def test_actions_and_states_follow_the_embodiment_layout(x2w_result):
    emb, ep = x2w_result.embodiment, x2w_result.episode
    n = len(x2w_result.t)
    assert ep.action.shape == (n, 25) and ep.state.shape == (n, 89)
    q = emb.state.unpack(ep.state)["joint_position"]
    target = emb.action.unpack(ep.action)["joint_position"]
    np.testing.assert_allclose(target[:-1], q[1:])  # the action is the next frame's joint target
    mask = ep.state_mask
    assert not mask[emb.state.block("wheel_effort").slice].any()
    assert mask[emb.state.block("joint_effort").slice].all()
    # EE pose in the state is the reached TCP in the base frame
    ee = emb.state.unpack(ep.state)["left_ee_pose"][50]
    local = invert(x2w_result.T_world_base[50]) @ x2w_result.reached["left"][50]
    np.testing.assert_allclose(ee[:3], local[:3, 3], atol=1e-9)
    # the EE quaternions are one continuous series (q and -q are one rotation; no sign jumps)
    for side in ("left", "right"):
        quats = emb.state.unpack(ep.state)[f"{side}_ee_pose"][:, 3:]
        assert np.abs(np.diff(quats, axis=0)).max() < 0.1
    # gravity makes the shoulders work: torques are not zero
    tau = emb.state.unpack(ep.state)["joint_effort"]
    assert np.abs(tau[:, emb.joints.index("left_shoulder_pitch")]).mean() > 1.0


def test_gripper_joint_follows_the_aperture(x2w_result, truth_dir):
    emb = x2w_result.embodiment
    trajectory = load_trajectory(truth_dir)
    q = x2w_result.joints[:, emb.joints.index("left_gripper")]
    aperture = trajectory.hands["left"].aperture
    valid = np.isfinite(aperture)
    np.testing.assert_allclose(q[valid], np.clip(aperture[valid], 0, 0.09) / 2, atol=2e-3)


def test_lost_frames_are_held_and_flagged(truth_dir):
    trajectory = load_trajectory(truth_dir)
    hand = trajectory.hands["right"]
    hand.T_world_tcp[60:75] = np.nan
    hand.state[60:75] = LOST
    far = trajectory.hands["left"]
    far.T_world_tcp[120:130, 0, 3] += 3.0  # metres beyond reach
    result = Retargeter(load_embodiment("x2w")).run(trajectory)
    assert np.isfinite(result.joints).all()
    assert result.report["qp_failures"] == 0
    stretches = result.report["infeasible_stretches"]
    assert any(s["start_frame"] <= 60 and s["end_frame"] >= 75 and "lost tracking" in s["reasons"] for s in stretches)
    assert any(s["start_frame"] <= 121 and s["end_frame"] >= 129 and "out of reach" in s["reasons"] for s in stretches)
    assert not result.valid[60:75].any()


def test_any_robot_from_its_own_yaml(truth_dir):
    emb = load_embodiment("dualarm")
    result = Retargeter(emb).run(load_trajectory(truth_dir))
    assert result.episode.action.shape[1] == 14 and result.episode.state.shape[1] == 42
    assert not result.report["base"]["moving"]
    assert np.allclose(result.T_world_base, result.T_world_base[0])
    assert result.report["joint_limit_violations"] == 0


def test_cli_writes_a_readable_episode(truth_dir, tmp_path):
    out = tmp_path / "rt"
    done = subprocess.run([sys.executable, "-m", "umi2robot.cli", "retarget", str(truth_dir), "--out", str(out),
                           "--no-self-collisions"], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    table = pq.read_table(out / "episode.parquet")
    assert table.num_rows == len(load_trajectory(truth_dir))
    assert len(table.column("action")[0]) == 25
    report = json.loads((out / "report.json").read_text())
    assert "infeasible_stretches" in report and (out / "summary.txt").read_text().startswith(str(report["frames"]))


def test_head_looks_at_the_hands(x2w_result):
    from umi2robot.robot_model import frame_poses, load_robot_model

    robot = load_robot_model(x2w_result.embodiment)
    angles = []
    for k in range(0, len(x2w_result.t), 10):
        camera = x2w_result.T_world_base[k] @ frame_poses(robot, robot.q_from_joints(x2w_result.joints[k]),
                                                          ["head_camera"])["head_camera"]
        mid = (x2w_result.reached["left"][k][:3, 3] + x2w_result.reached["right"][k][:3, 3]) / 2
        direction = (mid - camera[:3, 3]) / np.linalg.norm(mid - camera[:3, 3])
        angles.append(np.degrees(np.arccos(np.clip(camera[:3, 2] @ direction, -1, 1))))
    assert np.median(angles) < 3.0 and np.percentile(angles, 90) < 10.0


def test_the_solver_leaves_no_temporary_file_behind(monkeypatch, tmp_path):
    import tempfile

    from retarget.solver import SolverConfig, WholeBodyIK

    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))  # a temp dir of its own: nothing else writes there
    WholeBodyIK(load_embodiment("x2w"), SolverConfig(self_collisions=True))
    assert list(tmp_path.iterdir()) == []


def test_a_one_gripper_recording_moves_one_arm_and_masks_the_other(tmp_path):
    """UMI's single-arm data: the right hand's trajectory is tracked, the left arm holds its home
    pose, and every dimension that arm's values fill is masked (home is a command, not a measurement)."""
    out = synthesize(tmp_path / "one", SynthConfig(seed=1, seconds=5.0, sides=("right",)), render=False)
    trajectory = load_trajectory(out / "ground_truth")
    assert trajectory.sides == ("right",)
    emb = load_embodiment("x2w")
    result = Retargeter(emb).run(trajectory)
    report = result.report
    assert list(report["hands"]) == ["right"] and report["inter_gripper"] is None
    assert report["hands"]["right"]["position_error_mm"]["p95"] < 2.0 and report["reach_rate_both"] > 0.97
    left = [emb.joints.index(j) for j in report["held_at_home"]]
    assert {emb.joints[i] for i in left} == set(emb.spec.groups["left_arm"]) | {"left_gripper"}
    np.testing.assert_allclose(result.joints[:, left], np.tile(emb.home_vector()[left], (len(result.t), 1)), atol=1e-9)
    right = emb.joints.index("right_elbow")
    assert np.ptp(result.joints[:, right]) > 0.05  # the recorded arm does move
    masked_action = {n for n, m in zip(emb.action.names, result.episode.action_mask) if not m}
    assert masked_action == {f"{emb.joints[i]}.pos" for i in left}
    masked_state = {n for n, m in zip(emb.state.names, result.episode.state_mask) if not m}
    assert {f"{emb.joints[i]}.{k}" for i in left for k in ("pos", "vel", "effort")} | {"left_ee.qw"} <= masked_state
    assert not any(n.startswith("right_") and n in masked_state for n in emb.state.names)
    write_result(result, tmp_path / "rt")
    assert not (tmp_path / "rt" / "left_target.tum").exists() and "left_elbow" in (tmp_path / "rt" / "summary.txt").read_text()


def test_quaternion_series_stay_continuous():
    """A rotation turning past 180° about z: qw ≥ 0 (matrix_to_pose7) jumps where qw crosses 0,
    continuous_pose7 does not, and both describe the same rotations."""
    from scipy.spatial.transform import Rotation

    from umi2robot.geometry import continuous_pose7, matrix_to_pose7

    T = np.tile(np.eye(4), (200, 1, 1))
    T[:, :3, :3] = Rotation.from_euler("z", np.linspace(0, 3 * np.pi, 200)[:, None]).as_matrix()
    plain, smooth = matrix_to_pose7(T), continuous_pose7(T)
    assert np.abs(np.diff(plain[:, 3:], axis=0)).max() > 1.5 and np.abs(np.diff(smooth[:, 3:], axis=0)).max() < 0.05
    assert smooth[0, 6] >= 0
    np.testing.assert_allclose(Rotation.from_quat(smooth[:, 3:]).as_matrix(), T[:, :3, :3], atol=1e-12)


def test_joints_keep_off_their_limits_where_the_task_allows(truth_dir, x2w_result):
    """The limit-margin cost: on a default session no revolute joint spends over 20 % of the frames
    within 0.02 rad of a limit (without the cost the shoulders ride theirs most of the time), and the
    report's figure is what the joints say."""
    import dataclasses

    from retarget.pipeline import RetargetConfig
    emb = x2w_result.embodiment
    at_limit = x2w_result.report["time_at_limit"]
    assert set(at_limit["revolute"]) | set(at_limit["prismatic"]) == set(emb.joints)
    assert max(at_limit["revolute"].values()) <= 0.20
    robot = Retargeter(emb).robot
    lower, upper = robot.lower_upper()
    i = emb.joints.index("right_shoulder_roll")
    near = (x2w_result.joints[:, i] < lower[i] + 0.02) | (x2w_result.joints[:, i] > upper[i] - 0.02)
    assert at_limit["revolute"]["right_shoulder_roll"] == pytest.approx(near.mean(), abs=1e-4)
    config = RetargetConfig()
    riding = Retargeter(emb, dataclasses.replace(config, solver=dataclasses.replace(config.solver, limit_zone=0.0)))
    without = riding.run(load_trajectory(truth_dir))
    assert emb.time_at_limit(without.joints)[emb.joint_limits()[2]].max() > 0.4
    for side, hand in x2w_result.report["hands"].items():
        assert hand["position_error_mm"]["mean"] < without.report["hands"][side]["position_error_mm"]["mean"] + 0.1


def test_a_fixed_base_has_exactly_zero_wheel_commands(x2w_result):
    assert not x2w_result.report["base"]["moving"]
    wheels = x2w_result.embodiment.action.unpack(x2w_result.episode.action)["wheel_velocity"]
    assert np.all(wheels == 0.0)


def _rewrite_left(truth_dir, tmp_path, edit):
    import shutil

    folder = tmp_path / "truth"
    shutil.copytree(truth_dir, folder)
    lines = (folder / "left_tcp.tum").read_text().splitlines()
    (folder / "left_tcp.tum").write_text("\n".join(edit(lines)) + "\n")
    return folder


@pytest.mark.parametrize("edit,message", [
    (lambda ls: ls[:4] + ["1.0 nan 0 0 0 0 0 1"] + ls[5:], r"left_tcp.tum line 5: NaN or inf"),
    (lambda ls: ls[:6] + [" ".join(ls[6].split()[:4] + ["0", "0", "0", "0"])] + ls[7:], r"line 7: quaternion norm 0,"),
    (lambda ls: ls[:2] + [" ".join(ls[2].split()[:4] + [str(2 * float(x)) for x in ls[2].split()[4:]])] + ls[3:],
     r"line 3: quaternion norm 2,"),
    (lambda ls: ls[:3] + [ls[3].split(maxsplit=1)[0] + " 1 2 3"] + ls[4:], r"line 4: a TUM row has 8 numbers"),
    (lambda ls: ls[:3] + [ls[2]] + ls[3:], r"line 4: time .* does not increase"),
    (lambda ls: [], r"left_tcp.tum: no poses"),
])
def test_a_bad_trajectory_file_is_one_sentence_naming_file_and_line(truth_dir, tmp_path, edit, message):
    folder = _rewrite_left(truth_dir, tmp_path, edit)
    with pytest.raises(ValueError, match=message):
        load_trajectory(folder)
    run = subprocess.run([sys.executable, "-m", "umi2robot.cli", "retarget", str(folder), "--out", str(tmp_path / "out")],
                         capture_output=True, text=True, timeout=120)
    assert run.returncode == 1 and "Traceback" not in run.stderr and "left_tcp.tum" in run.stderr


def test_quaternions_within_rounding_are_normalised_and_an_empty_aperture_file_is_named(truth_dir, tmp_path):
    def nudge(lines):
        fields = lines[3].split()
        return lines[:3] + [" ".join(fields[:4] + [f"{float(x) * (1 + 4e-4):.9f}" for x in fields[4:]])] + lines[4:]

    folder = _rewrite_left(truth_dir, tmp_path, nudge)
    trajectory = load_trajectory(folder)
    R = trajectory.hands["left"].T_world_tcp[np.isfinite(trajectory.hands["left"].T_world_tcp[:, 0, 0])][:, :3, :3]
    np.testing.assert_allclose(R @ np.swapaxes(R, 1, 2), np.broadcast_to(np.eye(3), R.shape), atol=1e-9)
    (folder / "right_aperture.csv").write_text("t,aperture\n")
    with pytest.raises(ValueError, match="right_aperture.csv: no rows of t,aperture"):
        load_trajectory(folder)


def test_velocity_limits_hold_at_the_trajectorys_own_rate(truth_dir):
    """Frames 1/60 s apart (the recorded motion played twice as fast): the QP's per-frame velocity
    budget is the trajectory's interval, so no joint exceeds its limit (with a 1/30 s budget they
    ran at up to 2x)."""
    from umi2robot.trajectory import BimanualTrajectory

    truth = load_trajectory(truth_dir)
    fast = BimanualTrajectory(truth.t[0] + (truth.t - truth.t[0]) / 2, truth.hands)
    result = Retargeter(load_embodiment("x2w")).run(fast)
    limits = Retargeter(load_embodiment("x2w")).robot.velocity_limits()
    ratio = np.abs(result.episode.joint_velocity) / limits
    assert result.report["velocity_limit_violations"] == 0 and ratio.max() <= 1 + 1e-4
    assert ratio.max() > 0.9  # the fast motion does push some joint to its limit


def _walked(trajectory, metres: float):
    """The same hand motion while the demonstrator walks `metres` along world x at constant speed."""
    from umi2robot.trajectory import BimanualTrajectory, HandTrack

    shift = metres * (trajectory.t - trajectory.t[0]) / (trajectory.t[-1] - trajectory.t[0])
    hands = {}
    for side, hand in trajectory.hands.items():
        T = hand.T_world_tcp.copy()
        T[:, 0, 3] += shift
        hands[side] = HandTrack(T, hand.aperture, hand.state, hand.aperture_confidence)
    return BimanualTrajectory(trajectory.t, hands)


def test_the_base_walks_with_a_demonstrator_who_walks(truth_dir):
    """Hands drifting 1 m over 8 s (no single stance reaches it all): the base follows, ≥ 95 % of
    the frames feasible, wheels within their speed limits; a stance-only answer reaches far less."""
    result = Retargeter(load_embodiment("x2w")).run(_walked(load_trajectory(truth_dir), 1.0))
    report = result.report
    assert report["base"]["moving"] and report["base"]["travel_m"] > 0.8
    assert report["feasible_fraction"] >= 0.95, report["infeasible_stretches"]
    assert report["base"]["wheel_speed_saturated_frames"] == 0
    assert "one base placement reaches only" in report["base"]["placement"]


def test_placement_is_a_function_of_its_inputs_only(truth_dir, tmp_path):
    """The same trajectory after another one, in the same Retargeter, gets the same base and joints."""
    other = load_trajectory(synthesize(tmp_path / "other", SynthConfig(seed=7, seconds=4.0), render=False) / "ground_truth")
    trajectory = _walked(load_trajectory(truth_dir), 1.0)
    alone = Retargeter(load_embodiment("x2w")).run(trajectory)
    retargeter = Retargeter(load_embodiment("x2w"))
    retargeter.run(other)
    after = retargeter.run(trajectory)
    np.testing.assert_array_equal(after.T_world_base, alone.T_world_base)
    np.testing.assert_array_equal(after.joints, alone.joints)


def test_one_hands_spike_does_not_drag_the_other(truth_dir):
    """A 3 m tracking spike on the right hand for 10 frames: the right task's pull stops growing
    with distance, so the left hand stays within millimetres through the shared waist (it was
    dragged 145 mm before)."""
    from umi2robot.trajectory import BimanualTrajectory, HandTrack

    truth = load_trajectory(truth_dir)
    right = truth.hands["right"]
    T = right.T_world_tcp.copy()
    T[100:110, 2, 3] += 3.0
    spiked = BimanualTrajectory(truth.t, {**truth.hands, "right": HandTrack(T, right.aperture, right.state,
                                                                            right.aperture_confidence)})
    result = Retargeter(load_embodiment("x2w")).run(spiked)
    left = np.linalg.norm(result.reached["left"][:, :3, 3] - result.targets["left"][:, :3, 3], axis=1)
    assert left[95:140].max() < 0.010


def test_mimic_joints_follow_their_leader_and_are_not_actuated(truth_dir, dualarm_with_mimic_finger):
    """A second finger as a URDF <mimic> of the gripper joint (multiplier -1): not in the vectors,
    placed by its leader in the solver and in the model the states and collisions use."""
    from umi2robot.robot_model import load_robot_model

    folder = dualarm_with_mimic_finger
    emb = load_embodiment(folder / "dualarm.yaml")
    assert emb.mimics == {"left_finger_2_joint": ("left_gripper", -1.0, 0.0)}
    assert emb.action.dim == load_embodiment("dualarm").action.dim  # followed, not actuated
    result = Retargeter(emb).run(load_trajectory(truth_dir))
    assert result.report["joint_limit_violations"] == 0
    robot = load_robot_model(emb)
    i = emb.joints.index("left_gripper")
    q = robot.q_from_joints(result.joints[50])
    follower = robot.model.joints[robot.model.getJointId("left_finger_2_joint")].idx_q
    assert q[follower] == pytest.approx(-result.joints[50, i]) and result.joints[50, i] > 0.001
    listed = yaml_with(folder / "dualarm.yaml", lambda d: d["joints"].append("left_finger_2_joint"))
    with pytest.raises(EmbodimentError, match="'left_finger_2_joint' is a <mimic> of 'left_gripper'"):
        load_embodiment(listed)


def yaml_with(path, edit):
    import yaml

    data = yaml.safe_load(path.read_text())
    edit(data)
    out = path.with_name("edited.yaml")
    out.write_text(yaml.safe_dump(data))
    return out


def test_the_collision_broad_phase_changes_no_joint(truth_dir):
    """placo measures every pair its collision model holds at every QP step; the broad phase hands
    it only those whose bounding spheres are within reach of the trigger. The joints must be those
    of the solver that measures every pair (a slack no pair exceeds)."""
    from retarget.pipeline import RetargetConfig
    from retarget.solver import SolverConfig

    trajectory = load_trajectory(truth_dir)
    runs = [Retargeter(load_embodiment("x2w"), RetargetConfig(solver=SolverConfig(  # X2W's 23 pairs: forced on
        self_collisions=True, collision_slack=slack, broad_phase_pairs=0))).run(trajectory)
        for slack in (SolverConfig.collision_slack, 100.0)]
    np.testing.assert_array_equal(runs[0].joints, runs[1].joints)
    assert runs[0].report["collision"]["frames_in_collision"] == 0


def test_the_broad_phase_keeps_every_pair_within_the_trigger():
    """Whatever configurations came before, every curated pair closer than the trigger is in the
    model placo measures (pairs once far must come back: the curated list is never lost)."""
    import pinocchio as pin

    from retarget.solver import SolverConfig, WholeBodyIK
    from umi2robot.robot_model import load_robot_model

    emb = load_embodiment("x2w")
    ik, robot = WholeBodyIK(emb, SolverConfig(self_collisions=True)), load_robot_model(emb)
    names = robot.collision_model.geometryObjects
    lower, upper = robot.lower_upper()
    data, geometry_data = robot.model.createData(), pin.GeometryData(robot.collision_model)
    rng, checked = np.random.default_rng(0), 0
    for joints in rng.uniform(lower, upper, (40, len(lower))):
        ik.reset(joints, np.eye(4))
        ik._select_near_pairs()
        pin.computeDistances(robot.model, data, robot.collision_model, geometry_data, robot.q_from_joints(joints))
        close = {(names[p.first].name, names[p.second].name) for p, r in
                 zip(robot.collision_model.collisionPairs, geometry_data.distanceResults) if r.min_distance < 0.05}
        model = ik.robot.collision_model
        handed = {(model.geometryObjects[p.first].name, model.geometryObjects[p.second].name) for p in model.collisionPairs}
        assert close <= handed
        checked += len(close)
    assert checked > 0


def test_a_differential_base_walks_without_moving_sideways(truth_dir, tmp_path):
    """X2W with two of its wheels on one axle as a differential drive (the third a caster): a
    demonstrator who walks mostly along the robot's heading is followed along it only (an omni
    base would follow the sideways part too), so no frame asks the wheels to slide."""
    import shutil

    from umi2robot.geometry import invert

    folder = tmp_path / "x2w"
    shutil.copytree(load_embodiment("x2w").path.parent, folder)
    urdf = folder / "x2w.urdf"  # wheels 0 and 1 on one axle
    urdf.write_text(urdf.read_text().replace('<origin xyz="1.34711e-17 0.22 0.06" rpy="0 0 1.5708" />',
                                             '<origin xyz="0 0.19 0.06" rpy="0 0 1.5708" />')
                    .replace('<origin xyz="-0.190526 -0.11 0.06" rpy="0 0 3.66519" />',
                             '<origin xyz="0 -0.19 0.06" rpy="0 0 1.5708" />'))

    def differential(data):
        data["base"] = {"type": "differential", "wheel_radius": 0.06, "track_width": 0.38}
        data["wheels"], data["passive"] = ["wheel_0", "wheel_1"], ["wheel_2"]
        data["groups"]["wheels"] = ["wheel_0", "wheel_1"]
        data["action_dim"], data["state_dim"] = 24, 86

    emb = load_embodiment(yaml_with(folder / "x2w.yaml", differential))
    trajectory = load_trajectory(truth_dir)
    plain = Retargeter(emb).run(trajectory)
    forward, left = plain.T_world_base[0][:2, 0], plain.T_world_base[0][:2, 1]
    hands = {}
    from umi2robot.trajectory import BimanualTrajectory, HandTrack

    # 1 m along the robot's heading and 10 cm to its side: the sideways part is for the arms
    shift = np.linspace(0, 1.0, len(trajectory))[:, None] * (forward + 0.1 * left)
    for side, hand in trajectory.hands.items():
        T = hand.T_world_tcp.copy()
        T[:, :2, 3] += shift
        hands[side] = HandTrack(T, hand.aperture, hand.state, hand.aperture_confidence)
    result = Retargeter(emb).run(BimanualTrajectory(trajectory.t, hands))
    report = result.report
    assert report["base"]["moving"] and report["base"]["travel_m"] > 0.8
    lateral = [(invert(a) @ b)[1, 3] for a, b in zip(result.T_world_base[:-1], result.T_world_base[1:])]
    assert np.abs(lateral).max() < 1e-9  # base-frame y of each step: none
    assert all("sideways base motion" not in s["reasons"] for s in report["infeasible_stretches"])
    assert report["feasible_fraction"] >= 0.9, report["infeasible_stretches"]


def test_feasibility_is_one_array_from_report_to_episode(truth_dir, tmp_path):
    """Two lost frames, one tracked, one lost: the report's stretches merge them for reading, but
    the per-frame flags, feasible_fraction and the written episode's `feasible` column agree."""
    trajectory = load_trajectory(truth_dir)
    hand = trajectory.hands["right"]
    for k in (60, 61, 63):
        hand.T_world_tcp[k] = np.nan
        hand.state[k] = LOST
    result = Retargeter(load_embodiment("x2w")).run(trajectory)
    assert any(s["start_frame"] <= 60 and s["end_frame"] >= 64 for s in result.report["infeasible_stretches"])
    assert result.feasible[62] and not result.feasible[[60, 61, 63]].any()
    assert result.feasible.mean() == pytest.approx(result.report["feasible_fraction"])
    write_result(result, tmp_path / "out")
    column = pq.read_table(tmp_path / "out" / "episode.parquet").column("feasible").to_numpy()
    np.testing.assert_array_equal(column, result.feasible)
