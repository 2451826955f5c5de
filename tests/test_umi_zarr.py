"""UMI's replay buffers in: a buffer built here with the zarr library in UMI's layout (what UMI's
07_generate_replay_buffer.py writes) converts into our dataset through retargeting; bad buffers are
refused in one sentence naming the key, with nothing written."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

zarr = pytest.importorskip("zarr")
imagecodecs_numcodecs = pytest.importorskip("imagecodecs.numcodecs")

UMI_FPS = 60000 / 1001


def _image(k: int, robot: int) -> np.ndarray:
    """A 224 px picture that changes with the row: its mean grey level says which row it is."""
    img = np.zeros((224, 224, 3), np.uint8)
    img[:] = (20 + 2 * (k % 100), 60 + 40 * robot, 120)
    img[40:80, 40 + k % 100:80 + k % 100] = 250
    return img


def write_umi_buffer(path, truth_dir, robots=("right", "left"), episodes=2, corrupt_row=None):
    """UMI's layout, key for key: robot0 is the right hand. Rows at 59.94 fps from the ground truth."""
    from umi2robot.geometry import read_tum

    imagecodecs_numcodecs.register_codecs()
    data = {f"robot{i}_{k}": [] for i in range(len(robots)) for k in ("eef_pos", "eef_rot_axis_angle", "gripper_width")}
    ends, total = [], 0
    for e in range(episodes):
        t = np.arange(e * 1.0, e * 1.0 + 1.6, 1 / UMI_FPS)
        for i, side in enumerate(robots):
            tt, pose7 = read_tum(truth_dir / f"{side}_tcp.tum")
            tt = tt - tt[0]
            pos = np.stack([np.interp(t, tt, pose7[:, j]) for j in range(3)], axis=1)
            quats = Rotation.from_quat(pose7[:, 3:])
            from scipy.spatial.transform import Slerp

            rot = Slerp(tt, quats)(t)
            ap = np.loadtxt(truth_dir / f"{side}_aperture.csv", delimiter=",", skiprows=1)
            data[f"robot{i}_eef_pos"].append(pos.astype(np.float32))
            data[f"robot{i}_eef_rot_axis_angle"].append(rot.as_rotvec().astype(np.float32))
            data[f"robot{i}_gripper_width"].append(np.interp(t, ap[:, 0] - ap[0, 0], ap[:, 1])[:, None].astype(np.float32))
        total += len(t)
        ends.append(total)
    store = zarr.ZipStore(str(path), mode="w")
    root = zarr.group(store=store)
    group = root.create_group("data")
    for key, parts in data.items():
        group.array(key, np.concatenate(parts), chunks=(total, parts[0].shape[1]), compressor=None)
        if key.endswith("eef_pos"):  # UMI's start/end poses: kept beside, unused here
            i = key[5]
            pose6 = np.zeros((total, 6))
            group.array(f"robot{i}_demo_start_pose", pose6)
            group.array(f"robot{i}_demo_end_pose", pose6)
    for i in range(len(robots)):
        images = group.zeros(f"camera{i}_rgb", shape=(total, 224, 224, 3), chunks=(1, 224, 224, 3), dtype=np.uint8,
                              compressor=imagecodecs_numcodecs.Jpegxl(level=99, effort=1, numthreads=1))  # UMI's codec; a fast encoder setting
        for k in range(total):
            images[k] = _image(k, i)
    root.create_group("meta").array("episode_ends", np.array(ends, np.int64))
    store.close()
    if corrupt_row is not None:  # overwrite one image chunk's bytes inside the zip
        import zipfile

        with zipfile.ZipFile(path) as z:
            members = {n: z.read(n) for n in z.namelist()}
        members[f"data/camera0_rgb/{corrupt_row}.0.0.0"] = b"not a jpeg-xl stream"
        with zipfile.ZipFile(path, "w") as z:
            for n, b in members.items():
                z.writestr(n, b)
    return path, total, ends


@pytest.fixture(scope="module")
def truth_dir(tmp_path_factory):
    from umi2robot.synth.generate import SynthConfig, synthesize

    return synthesize(tmp_path_factory.mktemp("umi-zarr") / "s", SynthConfig(seed=1, seconds=6.0), render=False) / "ground_truth"


def test_a_umi_replay_buffer_converts_through_retargeting(truth_dir, tmp_path):
    from umi2robot.dataset import LeRobotV3
    from umi2robot.umi_zarr import open_replay_buffer

    path, total, ends = write_umi_buffer(tmp_path / "dataset.zarr.zip", truth_dir)
    buffer = open_replay_buffer(path)
    assert buffer.sides == {0: "right", 1: "left"} and buffer.episodes == [(0, ends[0]), (ends[0], ends[1])]
    run = subprocess.run([sys.executable, "-m", "umi2robot.cli", "convert", str(path), "--out", str(tmp_path / "ds"),
                          "--codec", "h264", "--task", "fold the towel"], capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stderr
    ds = LeRobotV3(tmp_path / "ds")
    assert len(ds.episodes) == 2 and ds.tasks == ["fold the towel"]
    assert sorted(ds.video_keys) == ["observation.images.left_wrist", "observation.images.right_wrist"]
    raw = zarr.open_group(zarr.ZipStore(str(path), mode="r"), mode="r")["data"]
    for e, (start, end) in enumerate(buffer.episodes):
        episode = ds.episode(e)
        rows = start + np.rint(episode["timestamp"] * UMI_FPS).astype(int)  # the grid lands between rows
        t_rows = np.arange(start, end)
        for robot, side in buffer.sides.items():
            pos = raw[f"robot{robot}_eef_pos"][start:end]
            expected = np.stack([np.interp(episode["timestamp"] * UMI_FPS + start, t_rows, pos[:, j]) for j in range(3)], 1)
            np.testing.assert_allclose(episode[f"umi.{side}.tcp_pose"][:, :3], expected, atol=2e-6)  # float32
        frames = ds.video_frames("observation.images.right_wrist", e)
        truth = np.stack([_image(r, 0) for r in rows])
        assert np.abs(frames.astype(int) - truth).mean() < 4.0  # JPEG-XL then H.264: the same pictures
    report = ds.episodes[0]
    assert report["umi2robot/session"].startswith("dataset-ep00000")
    import json

    retarget = json.loads((tmp_path / "ds" / "meta" / "reports" / "dataset-ep00000.json").read_text())["retarget"]
    for hand in retarget["hands"].values():  # where reachable, the robot's TCP follows UMI's to under a mm
        assert hand["position_error_mm"]["p95"] < 1.0 and hand["reach_rate"] > 0.97


def test_a_one_gripper_buffer_drives_one_arm(truth_dir, tmp_path):
    from umi2robot.dataset import LeRobotV3

    path, _, _ = write_umi_buffer(tmp_path / "one.zarr.zip", truth_dir, robots=("right",), episodes=1)
    run = subprocess.run([sys.executable, "-m", "umi2robot.cli", "convert", str(path), "--out", str(tmp_path / "ds"),
                          "--codec", "h264", "--resolution", "64", "--umi-side", "left"], capture_output=True, text=True,
                         timeout=300)
    assert run.returncode == 0, run.stderr
    ds = LeRobotV3(tmp_path / "ds")
    assert ds.video_keys == ["observation.images.left_wrist"] and "umi.left.tcp_pose" in ds.features
    names = ds.features["action"]["names"]
    mask = ds.episode(0)["mask.action"][0]
    assert all(m == (not n.startswith("right_")) for n, m in zip(names, mask))


@pytest.mark.parametrize("case, said", [
    ("missing key", "data/robot1_gripper_width is missing"),
    ("episode ends", "meta/episode_ends must increase and end at the data's"),
    ("corrupt chunk", "data/camera0_rgb row 4 does not decode"),  # row 4: on the 30 Hz grid (rows 0, 2, 4, ...)
])
def test_bad_buffers_are_one_sentence_and_write_nothing(truth_dir, tmp_path, case, said):
    path, total, _ = write_umi_buffer(tmp_path / "bad.zarr.zip", truth_dir, episodes=1,
                                      corrupt_row=4 if case == "corrupt chunk" else None)
    if case != "corrupt chunk":
        import zipfile

        with zipfile.ZipFile(path) as z:
            members = {n: z.read(n) for n in z.namelist()}
        if case == "missing key":
            members = {n: b for n, b in members.items() if not n.startswith("data/robot1_gripper_width/")}
        else:
            g = zarr.group(store=zarr.MemoryStore())
            g.array("e", np.array([total - 5], np.int64))
            members = {n: b for n, b in members.items() if not n.startswith("meta/episode_ends/")}
            members.update({f"meta/episode_ends/{k[2:]}": v for k, v in g.store.items() if k.startswith("e/")})
        with zipfile.ZipFile(path, "w") as z:
            for n, b in members.items():
                z.writestr(n, b)
    out = tmp_path / "ds"
    run = subprocess.run([sys.executable, "-m", "umi2robot.cli", "convert", str(path), "--out", str(out), "--codec", "h264"],
                         capture_output=True, text=True, timeout=300)
    assert run.returncode == 1 and said in run.stderr and "Traceback" not in run.stderr, run.stderr
    assert not out.exists() or not any(out.iterdir())


def test_export_writes_what_umi_reads_and_reads_back(truth_dir, tmp_path):
    """A converted dataset's UMI episodes as UMI's replay buffer: UMI's keys and dtypes, poses equal
    to float32 precision, images within JPEG-XL's loss; the buffer imports again."""
    from umi2robot.dataset import LeRobotV3
    from umi2robot.geometry import pose7_to_matrix
    from umi2robot.umi_zarr import open_replay_buffer

    path, _, _ = write_umi_buffer(tmp_path / "dataset.zarr.zip", truth_dir, episodes=1)
    cli = [sys.executable, "-m", "umi2robot.cli"]
    run = subprocess.run(cli + ["convert", str(path), "--out", str(tmp_path / "ds"), "--codec", "h264"],
                         capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stderr
    exported = tmp_path / "ours.zarr.zip"
    run = subprocess.run(cli + ["export-umi", str(tmp_path / "ds"), "--out", str(exported)], capture_output=True,
                         text=True, timeout=300)
    assert run.returncode == 0, run.stderr
    data = zarr.open_group(zarr.ZipStore(str(exported), mode="r"), mode="r")["data"]
    original = zarr.open_group(zarr.ZipStore(str(path), mode="r"), mode="r")["data"]
    for key in original.array_keys():  # key for key, dtype for dtype, per-row shape for shape
        assert data[key].dtype == original[key].dtype and data[key].shape[1:] == original[key].shape[1:], key
    assert data["camera0_rgb"].compressor.codec_id == "imagecodecs_jpegxl"
    ds = LeRobotV3(tmp_path / "ds")
    episode = ds.episode(0)
    back = open_replay_buffer(exported, fps=ds.fps)
    trajectory = back.trajectory(0)
    for side in ("left", "right"):
        expected = pose7_to_matrix(np.asarray(episode[f"umi.{side}.tcp_pose"], float))
        np.testing.assert_allclose(trajectory.hands[side].T_world_tcp[:, :3, 3], expected[:, :3, 3], atol=1e-6)
        np.testing.assert_allclose(trajectory.hands[side].T_world_tcp[:, :3, :3], expected[:, :3, :3], atol=1e-5)
    video = ds.video_frames("observation.images.right_wrist", 0)
    images = np.stack(list(back.frames(0, "right", trajectory.t)))
    assert np.abs(images.astype(int) - video.astype(int)).mean() < 2.0  # 224 px both: JPEG-XL's loss only
    again = subprocess.run(cli + ["export-umi", str(tmp_path / "ds"), "--out", str(exported)], capture_output=True,
                           text=True, timeout=300)
    assert again.returncode == 1 and "give --overwrite" in again.stderr
    (tmp_path / "theirs.zarr.zip").write_bytes(b"someone's file")
    theirs = subprocess.run(cli + ["export-umi", str(tmp_path / "ds"), "--out", str(tmp_path / "theirs.zarr.zip"),
                                   "--overwrite"], capture_output=True, text=True, timeout=300)
    assert theirs.returncode == 1 and "was not written by umi2robot export-umi" in theirs.stderr
    assert (tmp_path / "theirs.zarr.zip").read_bytes() == b"someone's file"
