"""A LeRobot dataset of end-effector poses (another layout than ours: one state vector in mm with
axis-angle rotations, at 15 fps) retargets through a small YAML that names its features."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest
import yaml
from scipy.spatial.transform import Rotation

from umi2robot.dataset import FeatureSet, LeRobotV3, ShardWriter, assemble


@pytest.fixture(scope="module")
def ee_dataset(tmp_path_factory):
    """The right hand of a synthetic ground truth as someone else's dataset: observation.state =
    [x, y, z (mm), rx, ry, rz (axis-angle), width (mm)] at 15 fps, in a frame 1 m behind the table's."""
    from umi2robot.geometry import read_tum
    from umi2robot.synth.generate import SynthConfig, synthesize

    root = tmp_path_factory.mktemp("ee")
    truth = synthesize(root / "s", SynthConfig(seed=1, seconds=6.0), render=False) / "ground_truth"
    t, pose7 = read_tum(truth / "right_tcp.tum")
    ap = np.loadtxt(truth / "right_aperture.csv", delimiter=",", skiprows=1)
    grid = np.arange(t[0], t[-1], 1 / 15)
    from scipy.spatial.transform import Slerp

    rot = Slerp(t, Rotation.from_quat(pose7[:, 3:]))(grid)
    pos = np.stack([np.interp(grid, t, pose7[:, i]) for i in range(3)], axis=1) + [0.0, 1.0, 0.0]  # their frame
    state = np.column_stack([1000 * pos, rot.as_rotvec(), 1000 * np.interp(grid, ap[:, 0], ap[:, 1])])
    features = FeatureSet({"observation.state": {"dtype": "float32", "shape": [7], "names": None}},
                          ["observation.images.wrist"], "someone's-gripper", fps=15)
    writer = ShardWriter(root / "shard", features, codec="h264")
    frames = [np.full((64, 64, 3), k % 250, np.uint8) for k in range(len(grid))]
    writer.add_episode("pick the cup", {"observation.state": state}, {"observation.images.wrist": frames})
    writer.close()
    assemble([root / "shard"], root / "theirs", features, kind="test")
    return root / "theirs", grid - grid[0], pos - [0.0, 1.0, 0.0], rot


def test_an_end_effector_dataset_retargets(ee_dataset, tmp_path):
    path, t, pos, rot = ee_dataset
    spec = {"hands": {"right": {"position": "observation.state[0:3]", "rotation": "observation.state[3:6]",
                                "rotation_format": "axis_angle", "width": "observation.state[6]",
                                "image": "observation.images.wrist"}},
            "units": "mm", "world_from_data": [0, -1.0, 0, 0, 0, 0, 1]}
    (tmp_path / "spec.yaml").write_text(yaml.safe_dump(spec))
    run = subprocess.run([sys.executable, "-m", "umi2robot.cli", "convert", str(path), "--ee-spec", str(tmp_path / "spec.yaml"),
                          "--out", str(tmp_path / "ds"), "--codec", "h264"], capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stderr
    ds = LeRobotV3(tmp_path / "ds")
    assert ds.video_keys == ["observation.images.right_wrist"] and ds.tasks == ["bimanual manipulation"]
    episode = ds.episode(0)
    expected = np.stack([np.interp(episode["timestamp"], t, pos[:, i]) for i in range(3)], axis=1)
    np.testing.assert_allclose(episode["umi.right.tcp_pose"][:, :3], expected, atol=1e-5)  # mm → m, their frame → ours
    names = ds.features["action"]["names"]
    assert all(m == (not n.startswith("left_")) for n, m in zip(names, episode["mask.action"][0]))
    report = json.loads(next((tmp_path / "ds" / "meta" / "reports").glob("*.json")).read_text())
    assert report["retarget"]["hands"]["right"]["position_error_mm"]["p95"] < 1.0


def test_a_spec_that_does_not_fit_is_one_sentence(ee_dataset, tmp_path):
    path, *_ = ee_dataset
    spec = {"hands": {"right": {"position": "observation.state[0:3]", "rotation": "observation.state[3:7]",
                                "rotation_format": "axis_angle", "width": "observation.state[6]"}}}
    (tmp_path / "spec.yaml").write_text(yaml.safe_dump(spec))
    run = subprocess.run([sys.executable, "-m", "umi2robot.cli", "convert", str(path), "--ee-spec", str(tmp_path / "spec.yaml"),
                          "--out", str(tmp_path / "ds")], capture_output=True, text=True, timeout=120)
    assert run.returncode == 1 and "hands.right.rotation: observation.state[3:7] must name 3 of the 7 items" in run.stderr
    assert not (tmp_path / "ds").exists()


def test_poses_without_images_make_a_pose_only_dataset(ee_dataset, tmp_path):
    from umi2robot.convert.pose_source import convert_pose_source
    from umi2robot.ee_dataset import EeSpec, open_ee_dataset
    from umi2robot.pipeline import PipelineConfig, VideoSettings

    path, *_ = ee_dataset
    spec = EeSpec(hands={"left": {"position": "observation.state[0:3]", "rotation": "observation.state[3:6]",
                                  "width": "observation.state[6]"}}, units="mm")
    source = open_ee_dataset(path, spec)
    result = convert_pose_source(source, tmp_path / "ds", PipelineConfig(video=VideoSettings(codec="h264")), {}, lambda k: f"episode {k}")
    assert result.info is not None and not result.failed
    ds = LeRobotV3(tmp_path / "ds")
    assert ds.video_keys == [] and "umi.left.tcp_pose" in ds.features and len(ds.episodes) == 1
