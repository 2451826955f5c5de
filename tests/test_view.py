"""`umi2robot view`: the saved .rrd read back holds the robot, TCPs, videos, plots and annotations."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from umi2robot.trajectory import from_ground_truth


@pytest.fixture(autouse=True)
def _rerun_dirs(tmp_path, monkeypatch):
    for var in ("XDG_CONFIG_HOME", "XDG_DATA_HOME", "XDG_CACHE_HOME"):
        monkeypatch.setenv(var, str(tmp_path / var.lower()))


@pytest.fixture(scope="module")
def retargeted(small_session, tmp_path_factory):
    """A perfect 'slam output' made from the ground truth, and its retargeting onto X2W."""
    import yaml

    from retarget.pipeline import Retargeter, write_result
    from umi2robot.embodiment import load_embodiment

    root = tmp_path_factory.mktemp("view")
    trajectory = from_ground_truth(small_session / "ground_truth")
    slam_dir = root / "slam"
    trajectory.save(slam_dir)
    truth = yaml.safe_load((small_session / "ground_truth" / "truth.yaml").read_text())
    offsets = {s: -truth["clock_offsets"][s]["camera_minus_session"] for s in ("left", "right")}
    (slam_dir / "report.json").write_text(json.dumps({"session_dir": str(small_session), "time_offset_s": offsets}))
    np.savetxt(slam_dir / "left_map_points.csv", np.random.default_rng(0).uniform(-0.3, 0.3, (50, 3)), delimiter=",",
               header="x,y,z", comments="")
    result = Retargeter(load_embodiment("x2w")).run(trajectory)
    out = write_result(result, root / "retarget", slam_dir)
    return out, result, trajectory


def _read(rrd: Path) -> dict[str, list]:
    from rerun.chunk import RrdReader

    chunks: dict[str, list] = {}
    for chunk in RrdReader(rrd).stream():
        chunks.setdefault(str(chunk.entity_path), []).append(chunk)
    return chunks


def _column(chunks, component: str) -> list:
    values = []
    for chunk in chunks:
        batch = chunk.to_record_batch()
        for name in batch.schema.names:
            if name.endswith(component):
                values.extend(batch.column(name).to_pylist())
    return values


def test_view_of_a_retargeting(retargeted, tmp_path):
    out, result, trajectory = retargeted
    rrd = tmp_path / "view.rrd"
    run = subprocess.run([sys.executable, "-m", "umi2robot.cli", "view", str(out), "--save", str(rrd)],
                         capture_output=True, text=True, timeout=120, env=os.environ)
    assert run.returncode == 0, run.stderr
    chunks = _read(rrd)
    n = len(result.t)
    assert any(p.startswith("/world/x2w/visual_geometries") for p in chunks)  # the URDF geometry
    for entity in ("/transforms/base", "/transforms/left_elbow", "/world/tcp/left/target", "/world/tcp/right/reached",
                   "/plots/tcp_error/left/position_mm", "/plots/aperture/right/measured_mm",
                   "/plots/aperture/right/gripper_joint_mm", "/plots/limits/joint_limit_margin_rad",
                   "/plots/limits/velocity_use", "/plots/tracking/left", "/cameras/left_wrist", "/cameras/right_wrist",
                   "/annotation/task", "/annotation/step", "/world/map/left"):
        assert entity in chunks, entity
    # values: the elbow transform rotates by the retargeted joint angle, the error plot is the report's error
    elbow = result.embodiment.joints.index("left_elbow")
    quats = np.array([q for row in _column(chunks["/transforms/left_elbow"], "quaternion") for q in row])
    assert len(quats) == n
    np.testing.assert_allclose(2 * np.arccos(np.clip(np.abs(quats[:, 3]), 0, 1)), np.abs(result.joints[:, elbow]), atol=1e-4)
    errors = np.array(_column(chunks["/plots/tcp_error/left/position_mm"], "scalars")).ravel()
    expected = 1000 * np.linalg.norm(result.reached["left"][:, :3, 3] - result.targets["left"][:, :3, 3], axis=1)
    np.testing.assert_allclose(errors, expected, atol=1e-3)
    assert len(_column(chunks["/cameras/left_wrist"], "timestamp")) == n  # one frame reference per frame
    tasks = [t for row in _column(chunks["/annotation/task"], "text") for t in (row if isinstance(row, list) else [row])]
    assert any(t.startswith("fold the") for t in tasks)
    verify = subprocess.run([str(Path(sys.executable).parent / "rerun"), "rrd", "verify", str(rrd)],
                            capture_output=True, text=True, timeout=120)
    assert verify.returncode == 0, verify.stdout + verify.stderr


def test_view_refuses_what_it_cannot_show(tmp_path):
    run = subprocess.run([sys.executable, "-m", "umi2robot.cli", "view", str(tmp_path), "--save", str(tmp_path / "x.rrd")],
                         capture_output=True, text=True, timeout=60)
    assert run.returncode == 1 and "not a retarget output" in run.stderr


def test_view_of_a_dataset_of_an_unknown_robot_says_so(tmp_path):
    sys.path.insert(0, str(Path(__file__).parent))
    from foreign_dataset import write_foreign_dataset

    dataset = write_foreign_dataset(tmp_path / "aloha", episodes=1, frames=10)
    run = subprocess.run([sys.executable, "-m", "umi2robot.cli", "view", str(dataset), "--save", str(tmp_path / "x.rrd")],
                         capture_output=True, text=True, timeout=60)
    assert run.returncode == 1 and "robot_type 'aloha' is not an embodiment umi2robot knows" in run.stderr
    assert "Traceback" not in run.stderr


def test_view_of_a_dataset_episode(tmp_path):
    """A robot-demo episode: the robot animated from observation.state, head + wrist videos, its step annotations."""
    from umi2robot.dataset.reader import LeRobotV3
    from umi2robot.synth.robot_demos import RobotDemoConfig, write_robot_demos

    dataset = tmp_path / "robot"
    write_robot_demos(dataset, RobotDemoConfig(episodes=1, seconds=3.0, resolution=32, codec="av1"))
    ds = LeRobotV3(dataset)
    states = ds.episode(0)["observation.state"]
    rrd = tmp_path / "episode.rrd"
    run = subprocess.run([sys.executable, "-m", "umi2robot.cli", "view", str(dataset), "--episode", "0", "--save", str(rrd)],
                         capture_output=True, text=True, timeout=120, env=os.environ)
    assert run.returncode == 0, run.stderr
    chunks = _read(rrd)
    for entity in ("/cameras/head", "/cameras/left_wrist", "/cameras/right_wrist", "/transforms/left_elbow",
                   "/annotation/step"):
        assert entity in chunks, entity
    assert len(_column(chunks["/cameras/head"], "timestamp")) == len(states)
    elbow = ds.info["features"]["observation.state"]["names"].index("left_elbow.pos")
    quats = np.array([q for row in _column(chunks["/transforms/left_elbow"], "quaternion") for q in row])
    # the angle from the vector part: arccos(qw) loses ~1e-3 rad near 0 in rerun's float32
    angle = 2 * np.arctan2(np.linalg.norm(quats[:, :3], axis=1), np.abs(quats[:, 3]))
    np.testing.assert_allclose(angle, np.abs(states[:, elbow]), atol=1e-4)
    steps = [t for row in _column(chunks["/annotation/step"], "text") for t in (row if isinstance(row, list) else [row])]
    assert "reach" in steps


def test_view_of_a_one_gripper_retargeting(tmp_path):
    """A one-gripper recording's slam output and retargeting show the hand there is, none made up."""
    from retarget.pipeline import Retargeter, write_result
    from umi2robot.embodiment import load_embodiment
    from umi2robot.synth.generate import SynthConfig, synthesize

    session = synthesize(tmp_path / "s", SynthConfig(seed=2, seconds=3.0, sides=("right",)), render=False)
    trajectory = from_ground_truth(session / "ground_truth")
    trajectory.save(tmp_path / "slam")
    out = write_result(Retargeter(load_embodiment("x2w")).run(trajectory), tmp_path / "retarget", tmp_path / "slam")
    for source in (tmp_path / "slam", out):
        rrd = tmp_path / f"{source.name}.rrd"
        run = subprocess.run([sys.executable, "-m", "umi2robot.cli", "view", str(source), "--save", str(rrd)],
                             capture_output=True, text=True, timeout=120, env=os.environ)
        assert run.returncode == 0, run.stderr
        chunks = _read(rrd)
        assert "/world/tcp/right/target" in chunks and "/world/tcp/left/target" not in chunks
        assert "/plots/tracking/right" in chunks and "/plots/tracking/left" not in chunks
