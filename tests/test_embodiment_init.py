"""`umi2robot embodiment init`: an embodiment YAML from a URDF alone, checked against the shipped ones."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from retarget.embodiment_init import init_embodiment, write_embodiment_yaml
from umi2robot.embodiment import ASSETS, load_embodiment

TCPS = {"left": "left_tcp", "right": "right_tcp"}


@pytest.fixture(scope="module")
def x2w_from_urdf(tmp_path_factory):
    spec, notes = init_embodiment(ASSETS / "x2w" / "x2w.urdf", TCPS, "x2w_init")
    out = write_embodiment_yaml(spec, notes, tmp_path_factory.mktemp("init") / "x2w_init.yaml", Path("x2w.urdf"))
    return out, spec, notes


def test_it_finds_what_the_shipped_x2w_yaml_says(x2w_from_urdf):
    out, spec, notes = x2w_from_urdf
    shipped = load_embodiment("x2w").spec
    made = load_embodiment(out).spec  # validates against the URDF
    assert made.joints == shipped.joints and made.wheels == shipped.wheels
    assert {g: v for g, v in made.groups.items() if g != "other"} == shipped.groups
    assert made.cameras == shipped.cameras and made.tcp_frames == shipped.tcp_frames
    assert made.base.type == "omni3" and made.base.base_radius == pytest.approx(shipped.base.base_radius, abs=1e-4)
    np.testing.assert_allclose(made.base.wheel_angles, shipped.base.wheel_angles, atol=1e-5)
    np.testing.assert_allclose(made.umi_tcp_to_robot_tcp, shipped.umi_tcp_to_robot_tcp, atol=1e-5)
    assert {g.joint for g in made.grippers.values()} == {"left_gripper", "right_gripper"}
    assert any(n.startswith("ASSUMED grippers") for n in notes)
    assert "# ASSUMED grippers" in out.read_text()  # marked in the file, not only said once
    shipped_pairs = {frozenset(p) for p in shipped.collision_pairs}
    made_pairs = {frozenset(p) for p in made.collision_pairs}
    assert len(shipped_pairs & made_pairs) >= 0.7 * len(shipped_pairs)  # the curated pairs, found by sampling


def test_its_home_pose_retargets_as_well_as_the_shipped_one(x2w_from_urdf):
    from retarget.pipeline import Retargeter
    from umi2robot.synth.generate import SynthConfig, synthesize
    from umi2robot.trajectory import load_trajectory

    out, _, _ = x2w_from_urdf
    truth = synthesize(out.parent / "session", SynthConfig(seed=1, seconds=6.0), render=False) / "ground_truth"
    report = Retargeter(load_embodiment(out)).run(load_trajectory(truth)).report
    assert report["feasible_fraction"] >= 0.95
    for hand in report["hands"].values():
        assert hand["position_error_mm"]["mean"] < 0.5
    assert report["collision"]["frames_in_collision"] == 0 and report["joint_limit_violations"] == 0


def test_mimic_fingers_follow_the_gripper_joint_they_mimic(dualarm_with_mimic_finger):
    urdf = dualarm_with_mimic_finger / "dualarm.urdf"
    spec, _ = init_embodiment(urdf, TCPS, samples=50)
    assert "left_finger_2_joint" not in spec["joints"] and spec["grippers"]["left"]["joint"] == "left_gripper"
    assert spec["base"] == {"type": "fixed"} and spec["action_dim"] == 14


def test_pairs_only_the_gripper_moves_are_left_to_the_gripper(dualarm_with_mimic_finger):
    """A second finger with collision geometry, a <mimic> of the gripper joint: the two fingers come
    close whenever the gripper closes, and only the gripper (set from the recorded aperture, not
    solved) moves them; the solver could only fail on them, so init leaves the pair out."""
    urdf = dualarm_with_mimic_finger / "dualarm.urdf"
    box = '<collision><origin xyz="0 0 -0.035"/><geometry><box size="0.01 0.01 0.06"/></geometry></collision>'
    urdf.write_text(urdf.read_text().replace('<link name="left_fingertip"/>', f'<link name="left_fingertip">{box}</link>'))
    spec, notes = init_embodiment(urdf, TCPS, samples=200)
    pairs = {frozenset(p) for p in spec["collision_pairs"]}
    assert frozenset(("left_finger", "left_fingertip")) not in pairs
    assert frozenset(("torso", "left_fingertip")) in pairs  # against links an arm moves it stays checked
    assert any("only a gripper joint moves" in n for n in notes)


def test_the_cli_writes_a_yaml_it_then_validates_and_never_overwrites(tmp_path):
    out = tmp_path / "robot.yaml"
    run = [sys.executable, "-m", "umi2robot.cli", "embodiment", "init", str(ASSETS / "dualarm" / "dualarm.urdf"),
           "--left-tcp", "left_tcp", "--right-tcp", "right_tcp", "--out", str(out), "--samples", "40"]
    made = subprocess.run(run, capture_output=True, text=True, timeout=300)
    assert made.returncode == 0, made.stderr
    assert yaml.safe_load(out.read_text())["urdf"] == os.path.relpath(ASSETS / "dualarm" / "dualarm.urdf", tmp_path)
    check = subprocess.run([sys.executable, "-m", "umi2robot.cli", "embodiment", "validate", str(out)],
                           capture_output=True, text=True, timeout=120)
    assert check.returncode == 0 and "valid (14 joints" in check.stdout
    before = out.read_text()
    again = subprocess.run(run, capture_output=True, text=True, timeout=300)
    assert again.returncode == 1 and "exists" in again.stderr and out.read_text() == before
    wrong = subprocess.run(run[:6] + ["--left-tcp", "no_such_link", "--out", str(tmp_path / "x.yaml")],
                           capture_output=True, text=True, timeout=120)
    assert wrong.returncode == 1 and "no link 'no_such_link'" in wrong.stderr and "Traceback" not in wrong.stderr
    (tmp_path / "bad.urdf").write_text("not a urdf")
    bad = subprocess.run(run[:5] + [str(tmp_path / "bad.urdf"), "--left-tcp", "a", "--out", str(tmp_path / "b.yaml")],
                         capture_output=True, text=True, timeout=120)
    assert bad.returncode == 1 and "bad.urdf: not a readable URDF" in bad.stderr and "Traceback" not in bad.stderr
    assert not (tmp_path / "b.yaml").exists()


@pytest.mark.robots
def test_tiago_pro_from_example_robot_data(tmp_path):
    """A real URDF from elsewhere, unchanged: TIAGo Pro (example-robot-data 6.0.0; marked: `pytest -m
    robots`, skipped unless installed). Its 10 finger joints are <mimic>s, its base 4 wheels, its
    collision geometry meshes."""
    from importlib import metadata

    try:  # a data-only package: its files under <site-packages>/cmeel.prefix/share
        share = Path(metadata.distribution("example-robot-data").locate_file("cmeel.prefix/share"))
    except metadata.PackageNotFoundError:
        pytest.skip("example-robot-data is not installed (pip install example-robot-data==6.0.0)")
    os.environ["ROS_PACKAGE_PATH"] = str(share)  # its meshes are package:// paths
    urdf = share / "example-robot-data" / "robots" / "tiago_pro_description" / "robots" / "tiago_pro.urdf"
    spec, notes = init_embodiment(urdf, {"left": "gripper_left_base_link", "right": "gripper_right_base_link"},
                                  "tiago_pro", samples=1000)
    out = write_embodiment_yaml(spec, notes, tmp_path / "tiago_pro.yaml", urdf)
    emb = load_embodiment(out)
    assert len(emb.mimics) == 10 and emb.spec.base.type == "mecanum" and len(emb.joints) == 19
    assert emb.spec.groups["waist"] == ["torso_lift_joint"] and emb.spec.cameras == {"head": "head_front_camera_link"}
    assert any("between the left fingertips" in n for n in notes)
    from retarget.pipeline import RetargetConfig, Retargeter
    from retarget.solver import SolverConfig
    from umi2robot.synth.generate import SynthConfig, synthesize
    from umi2robot.trajectory import load_trajectory

    # a session in TIAGo's workspace: as wide as X2W's, less deep (bench_retarget.py runs both)
    config = SynthConfig(seed=1, seconds=20.0, workspace_scale=(1.0, 0.7))
    truth = synthesize(tmp_path / "session", config, render=False) / "ground_truth"
    report = Retargeter(emb, RetargetConfig(solver=SolverConfig(self_collisions=True))).run(load_trajectory(truth)).report
    assert report["collision"]["frames_in_collision"] == 0 and report["joint_limit_violations"] == 0
    assert report["velocity_limit_violations"] == 0 and report["feasible_fraction"] >= 0.95, [(s["start_frame"], s["end_frame"], s["reasons"]) for s in report["infeasible_stretches"]] + [report["hands"]]
    for hand in report["hands"].values():
        assert hand["position_error_mm"]["mean"] < 1.0
