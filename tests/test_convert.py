"""`umi2robot convert`: episodes against ground truth, failures isolated, resume after a kill, Ray = local."""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from umi2robot.convert.batch import convert_batch
from umi2robot.convert.job import ConvertOptions
from umi2robot.dataset import LeRobotV3

OPTIONS = ConvertOptions(from_ground_truth=True, codec="h264", resolution=96)


@pytest.fixture(scope="module")
def sessions(tmp_path_factory):
    from umi2robot.synth.generate import SynthConfig, synthesize

    root = tmp_path_factory.mktemp("convert")
    made = [synthesize(root / f"seed{seed}", SynthConfig(seed=seed, seconds=5.0, resolution=160)) for seed in (0, 1)]
    corrupt = root / "corrupt"
    shutil.copytree(made[0], corrupt)
    video = corrupt / "cameras" / "right" / "video.mp4"
    video.write_bytes(video.read_bytes()[: video.stat().st_size // 3])
    return [Path(m) for m in made], corrupt


def _dataset_files(root: Path) -> dict[str, bytes]:
    """Everything that defines the dataset (reports and the run summary carry timings, so not those)."""
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*"))
            if p.is_file() and "reports" not in p.parts and p.name != "umi2robot.json"}


@pytest.fixture(scope="module")
def local_run(sessions, tmp_path_factory):
    good, corrupt = sessions
    out = tmp_path_factory.mktemp("local") / "dataset"
    result = convert_batch([good[0], corrupt, good[1]], out, OPTIONS, workers=2)
    return out, result


def test_corrupt_session_is_reported_and_the_others_convert(local_run, sessions):
    out, result = local_run
    good, corrupt = sessions
    assert list(result.failed) == [str(corrupt)]
    assert "video" in result.failed[str(corrupt)]
    ds = LeRobotV3(out)
    assert {e["umi2robot/session"] for e in ds.episodes} == {"synth-default-0", "synth-default-1"}
    assert len(list((out / "meta" / "reports").glob("*.json"))) == 2


def test_episodes_match_the_ground_truth(local_run, sessions):
    from umi2robot.embodiment import load_embodiment
    from umi2robot.geometry import pose7_to_matrix
    from umi2robot.trajectory import from_ground_truth
    from umi2robot.video import read_frames

    out, _ = local_run
    ds = LeRobotV3(out)
    emb = load_embodiment("x2w")
    first = next(i for i, e in enumerate(ds.episodes) if e["umi2robot/session"] == "synth-default-0")
    meta, ep = ds.episodes[first], ds.episode(first)
    truth = from_ground_truth(sessions[0][0] / "ground_truth")
    k0 = int(np.argmin(np.abs(truth.t - meta["umi2robot/session_start_s"])))
    n = meta["length"]
    assert n >= OPTIONS.min_frames
    # the UMI-native TCP poses are the ground truth on the grid
    np.testing.assert_allclose(pose7_to_matrix(ep["umi.left.tcp_pose"])[:, :3, 3],
                               truth.hands["left"].T_world_tcp[k0:k0 + n, :3, 3], atol=1e-5)
    np.testing.assert_allclose(ep["umi.right.aperture"], truth.hands["right"].aperture[k0:k0 + n], atol=1e-6)
    # the gripper joint target follows the measured aperture (the embodiment's mapping)
    j = emb.action.names.index(f"{emb.spec.grippers['left'].joint}.pos") if f"{emb.spec.grippers['left'].joint}.pos" in emb.action.names else None
    if j is not None:
        assert np.corrcoef(ep["action"][:, j], ep["umi.left.aperture"])[0, 1] > 0.9
    # masks: everything the retargeting supplies is True, wheel effort is not measured
    state_mask = ep["observation.state_mask"][0]
    missing = [name for name, ok in zip(emb.state.names, state_mask) if not ok]
    assert missing and all("effort" in m or "torque" in m or "tau" in m for m in missing)
    assert ep["observation.state_mask"].all(axis=0).tolist() == state_mask.tolist()
    assert ep["source"] == ["umi"] * n and set(ep["annotation.step"]) - {""}
    # the wrist image is the session's frame nearest in time, downscaled
    import cv2

    left_times = np.loadtxt(sessions[0][0] / "cameras" / "left" / "frames.csv", delimiter=",", skiprows=1)[:, 1]
    speed = np.linalg.norm(np.diff(ep["umi.left.tcp_pose"][:, :3], axis=0), axis=1)
    k = int(np.clip(np.argmax(speed), 3, n - 4))  # where neighbouring frames differ most
    wanted = int(np.argmin(np.abs(left_times - truth.t[k0 + k])))  # left clock = session clock
    source = [cv2.resize(f, (96, 96), interpolation=cv2.INTER_AREA)
              for i, f in enumerate(read_frames(sessions[0][0] / "cameras" / "left" / "video.mp4")) if abs(i - wanted) <= 3]
    stored = ds.video_frames("observation.images.left_wrist", first)[k].astype(int)
    errors = [np.abs(stored - f).mean() for f in source]
    assert int(np.argmin(errors)) == min(3, wanted) and min(errors) < 10, errors


def _wait_for(path: Path, timeout: float) -> bool:
    end = time.time() + timeout
    while time.time() < end:
        if path.exists():
            return True
        time.sleep(0.1)
    return False


def test_resume_after_a_kill_gives_the_same_dataset(sessions, tmp_path):
    good, _ = sessions
    command = [sys.executable, "-m", "umi2robot.cli", "convert", *map(str, good), "--workers", "1",
               "--from-ground-truth", "--codec", "h264", "--resolution", "96"]
    killed = tmp_path / "killed"
    process = subprocess.Popen(command + ["--out", str(killed)], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                               start_new_session=True)
    try:
        assert _wait_for(killed.with_name("killed.work") / "shards" / "seed0" / "shard.json", 120)
    finally:
        os.killpg(process.pid, signal.SIGKILL)
        process.wait()
    assert not (killed / "meta" / "info.json").exists()  # nothing half-written where the dataset goes
    resumed = subprocess.run(command + ["--out", str(killed)], capture_output=True, text=True, timeout=300)
    assert resumed.returncode == 0, resumed.stderr
    assert "resumed" in resumed.stderr
    straight = tmp_path / "straight"
    assert subprocess.run(command + ["--out", str(straight)], capture_output=True, timeout=300).returncode == 0
    assert _dataset_files(killed) == _dataset_files(straight)


def test_ray_executor_gives_the_local_dataset(local_run, sessions, tmp_path):
    pytest.importorskip("ray")
    good, _ = sessions
    local = tmp_path / "local"
    assert not convert_batch(good, local, OPTIONS, workers=2).failed
    on_ray = tmp_path / "ray"
    result = convert_batch(good, on_ray, OPTIONS, executor="ray", workers=2)
    assert not result.failed
    assert _dataset_files(on_ray) == _dataset_files(local)
