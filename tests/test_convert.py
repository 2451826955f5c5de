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
from umi2robot.dataset import LeRobotV3
from umi2robot.pipeline import EpisodeSettings, PipelineConfig, VideoSettings

OPTIONS = PipelineConfig(trajectory="ground_truth", video=VideoSettings(codec="h264", resolution=96))
LONGER_EPISODES = OPTIONS.model_copy(update={"episodes": EpisodeSettings(min_frames=30)})


@pytest.fixture(scope="module")
def sessions(tmp_path_factory):
    from umi2robot.synth.generate import SynthConfig, synthesize

    root = tmp_path_factory.mktemp("convert")
    made = [synthesize(root / f"seed{seed}", SynthConfig(seed=seed, seconds=5.0, resolution=160)) for seed in (0, 1)]
    corrupt = root / "corrupt"
    shutil.copytree(made[0], corrupt)
    meta = corrupt / "session.yaml"
    meta.write_text(meta.read_text().replace("session_id: synth-default-0", "session_id: corrupt-copy"))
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


def test_the_dataset_marks_what_slam_marked(small_session, tmp_path):
    """Interpolated and uncertain frames reach the dataset as flags, frame for frame."""
    import time

    import pyarrow.parquet as pq

    from umi2robot.convert.job import write_shard
    from umi2robot.pipeline import retarget_trajectory
    from umi2robot.trajectory import INTERPOLATED, UNCERTAIN, BimanualTrajectory, HandTrack, from_ground_truth

    truth = from_ground_truth(small_session / "ground_truth")
    hands = dict(truth.hands)
    left = hands["left"]
    state = left.state.copy()
    state[10:20], state[30:34] = UNCERTAIN, INTERPOLATED
    hands["left"] = HandTrack(left.T_world_tcp, left.aperture, state, left.aperture_confidence)
    trajectory = BimanualTrajectory(truth.t, hands)
    result = retarget_trajectory(trajectory, OPTIONS)
    config = OPTIONS.model_copy(update={"episodes": EpisodeSettings(min_frames=2)})
    summary = write_shard(tmp_path / "shard", trajectory, result, None, None, config, "marked", "test", {},
                          time.perf_counter(), {})
    kept = result.valid & result.feasible  # the episodes' frames, in order (no annotations: no other cut)
    assert summary["episode_frames"] == kept.sum() > 0.9 * len(trajectory) and kept[10:34].all()
    table = pq.read_table(tmp_path / "shard" / "data.parquet")
    for side in ("left", "right"):
        expected = trajectory.hands[side].state[kept]
        np.testing.assert_array_equal(table.column(f"umi.{side}.uncertain").to_numpy(), expected == UNCERTAIN)
        np.testing.assert_array_equal(table.column(f"umi.{side}.interpolated").to_numpy(), expected == INTERPOLATED)
    assert table.column("umi.left.uncertain").to_numpy().sum() == 10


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
    assert n >= OPTIONS.episodes.min_frames
    # the UMI-native TCP poses are the ground truth on the grid
    np.testing.assert_allclose(pose7_to_matrix(ep["umi.left.tcp_pose"])[:, :3, 3],
                               truth.hands["left"].T_world_tcp[k0:k0 + n, :3, 3], atol=1e-5)
    np.testing.assert_allclose(ep["umi.right.aperture"], truth.hands["right"].aperture[k0:k0 + n], atol=1e-6)
    # the gripper joint target follows the measured aperture (the embodiment's mapping)
    j = emb.action.names.index(f"{emb.spec.grippers['left'].joint}.pos") if f"{emb.spec.grippers['left'].joint}.pos" in emb.action.names else None
    if j is not None:
        assert np.corrcoef(ep["action"][:, j], ep["umi.left.aperture"])[0, 1] > 0.9
    # masks: everything the retargeting supplies is True, wheel effort is not measured
    state_mask = ep["mask.observation.state"][0]
    missing = [name for name, ok in zip(emb.state.names, state_mask) if not ok]
    assert missing and all("effort" in m or "torque" in m or "tau" in m for m in missing)
    assert ep["mask.observation.state"].all(axis=0).tolist() == state_mask.tolist()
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


@pytest.mark.slow  # starts a Ray instance (CI runs it: make test-slow)
def test_ray_executor_gives_the_local_dataset(local_run, sessions, tmp_path):
    pytest.importorskip("ray")
    good, _ = sessions
    local = tmp_path / "local"
    assert not convert_batch(good, local, OPTIONS, workers=2).failed
    on_ray = tmp_path / "ray"
    result = convert_batch(good, on_ray, OPTIONS, executor="ray", workers=2)
    assert not result.failed
    assert _dataset_files(on_ray) == _dataset_files(local)


def test_folders_the_toolkit_did_not_write_are_never_touched(sessions, tmp_path):
    from umi2robot.outputs import OutputError, claim_output

    good, _ = sessions
    mine = tmp_path / "thesis"
    mine.mkdir()
    (mine / "chapter1.tex").write_text("years of work")
    with pytest.raises(OutputError, match="umi2robot did not write it"):
        convert_batch([good[0]], mine, OPTIONS)
    (tmp_path / "ds.work").mkdir()
    (tmp_path / "ds.work" / "notes.txt").write_text("mine")
    with pytest.raises(OutputError, match="ds.work: the folder is not empty"):
        convert_batch([good[0]], tmp_path / "ds", OPTIONS)
    for args in (["synth", str(mine), "--seconds", "1", "--resolution", "64"],
                 ["synth", ".", "--seconds", "1", "--resolution", "64"]):
        run = subprocess.run([sys.executable, "-m", "umi2robot.cli", *args], cwd=mine, capture_output=True, text=True, timeout=60)
        assert run.returncode == 1 and "did not write it" in run.stderr and "Traceback" not in run.stderr
    assert sorted(p.name for p in mine.iterdir()) == ["chapter1.tex"]
    assert (mine / "chapter1.tex").read_text() == "years of work"
    assert (tmp_path / "ds.work" / "notes.txt").read_text() == "mine" and not (tmp_path / "ds").exists()
    # the toolkit's own output of another kind is replaced only when asked
    slam_out = claim_output(tmp_path / "slam_out", "slam")
    with pytest.raises(OutputError, match="--overwrite"):
        claim_output(slam_out, "synth")
    claim_output(slam_out, "synth", overwrite=True, fresh=True)


def _convert_one(session, out, options=OPTIONS):
    events = []
    result = convert_batch([session], out, options, workers=1, on_event=lambda *e: events.append(e))
    return result, [e for e in events if e[1] in ("skipped", "changed", "failed")]


def test_resume_reuses_a_shard_only_for_the_same_files_settings_and_version(sessions, tmp_path, monkeypatch):

    from umi2robot.convert import identity

    good, _ = sessions
    a, b = tmp_path / "a" / "sess", tmp_path / "b" / "sess"  # one folder name, two recordings
    shutil.copytree(good[0], a)
    shutil.copytree(good[1], b)
    out = tmp_path / "ds"
    _convert_one(a, out)
    result, said = _convert_one(b, out)
    assert said and said[0][1] == "changed" and "files changed" in said[0][2]
    assert {e["umi2robot/session"] for e in LeRobotV3(out).episodes} == {"synth-default-1"}  # b's episodes, not a's
    _, said = _convert_one(b, out, LONGER_EPISODES)
    assert said[0][1] == "changed" and "settings changed" in said[0][2] and "min_frames" in said[0][2]
    monkeypatch.setattr(identity, "toolkit_version", lambda: "99.0")
    _, said = _convert_one(b, out, LONGER_EPISODES)
    assert said[0][1] == "changed" and "changed version" in said[0][2] and "umi2robot" in said[0][2]
    _, said = _convert_one(b, out, LONGER_EPISODES)
    assert [e[1] for e in said] == ["skipped"]


def test_a_damaged_shard_is_converted_again_never_assembled(sessions, tmp_path):
    good, _ = sessions
    out = tmp_path / "ds"
    _convert_one(good[0], out)
    shard = out.with_name("ds.work") / "shards" / "seed0"
    (shard / "observation.images.left_wrist.mp4").unlink()  # what a concurrent writer once left behind
    result, said = _convert_one(good[0], out)
    assert not result.failed and not said  # not "skipped": converted again
    ds = LeRobotV3(out)
    assert len(ds.video_frames("observation.images.left_wrist", 0)) == ds.episodes[0]["length"]


def test_duplicate_session_ids_are_refused_not_overwritten(sessions, tmp_path):
    good, _ = sessions
    twin = tmp_path / "twin"
    shutil.copytree(good[0], twin)
    out = tmp_path / "ds"
    result = convert_batch([good[0], twin], out, OPTIONS, workers=1)
    assert list(result.failed) == [str(twin)] and "session_id 'synth-default-0' is also the id of" in result.failed[str(twin)]
    assert [p.name for p in (out / "meta" / "reports").iterdir()] == ["synth-default-0.json"]


def test_one_gripper_sessions_make_their_own_dataset(sessions, tmp_path):
    """A one-gripper session has its camera and hand only; a batch that mixes it with bimanual ones
    converts the first kind and refuses the other in one sentence (one dataset, one set of features)."""
    from umi2robot.synth.generate import SynthConfig, synthesize

    good, _ = sessions
    one = synthesize(tmp_path / "right-only", SynthConfig(seed=4, seconds=4.0, resolution=96, sides=("right",)))
    out = tmp_path / "ds"
    result = convert_batch([one, good[0]], out, OPTIONS, workers=1)
    assert list(result.failed) == [str(good[0])]
    assert "records the left and right gripper(s) but" in result.failed[str(good[0])] and "another dataset" in result.failed[str(good[0])]
    ds = LeRobotV3(out)
    features = ds.info["features"]
    assert "observation.images.right_wrist" in features and "observation.images.left_wrist" not in features
    assert "umi.right.tcp_pose" in features and "umi.left.tcp_pose" not in features
    names = features["action"]["names"]
    mask = ds.episode(0)["mask.action"]
    left = [i for i, n in enumerate(names) if n.startswith("left_")]
    assert not mask[:, left].any() and mask[:, [i for i in range(len(names)) if i not in left]].all()


def test_one_writer_per_dataset_and_a_killed_writer_leaves_no_lock(sessions, tmp_path):
    from umi2robot.outputs import OutputError

    good, _ = sessions
    out = tmp_path / "ds"
    holder = subprocess.Popen([sys.executable, "-c", (
        "import sys, time; from umi2robot.outputs import claim_output, writer_lock\n"
        f"w = claim_output({str(out.with_name('ds.work'))!r}, 'convert-work')\n"
        "with writer_lock(w, 'umi2robot convert (test)'):\n    print('held', flush=True); time.sleep(600)")],
        stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "held"
        with pytest.raises(OutputError, match=f"pid {holder.pid} on .* is writing here"):
            convert_batch([good[0]], out, OPTIONS)
    finally:
        holder.kill()
        holder.wait()
    assert (out.with_name("ds.work") / "lock").exists()  # the file stays; the lock went with its process
    assert not convert_batch([good[0]], out, OPTIONS).failed


def test_workers_die_with_the_main_process(sessions, tmp_path):
    psutil = pytest.importorskip("psutil")
    good, _ = sessions
    process = subprocess.Popen([sys.executable, "-m", "umi2robot.cli", "convert", *map(str, good), "--workers", "2",
                                "--from-ground-truth", "--codec", "h264", "--resolution", "96", "--out", str(tmp_path / "ds")],
                               stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    try:
        end = time.time() + 60
        workers = []
        while time.time() < end and len(workers) < 2:
            workers = [c for c in psutil.Process(process.pid).children(recursive=True)
                       if "spawn_main" in " ".join(c.cmdline()) and "resource_tracker" not in " ".join(c.cmdline())]
            time.sleep(0.2)
        assert len(workers) >= 2, "the pool never started"
        process.kill()  # SIGKILL: the main process runs no cleanup at all
        process.wait()
        gone, alive = psutil.wait_procs(workers, timeout=10)
        assert not alive, f"{len(alive)} worker(s) outlived the main process"
    finally:
        try:
            os.killpg(process.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass


def test_a_busy_child_ends_with_its_killed_parent(tmp_path):
    psutil = pytest.importorskip("psutil")
    script = tmp_path / "parent.py"
    script.write_text(
        "import multiprocessing as mp, time\n"
        "from umi2robot.processes import exit_with_parent\n"
        "def busy():\n    exit_with_parent()\n    time.sleep(120)\n"
        "if __name__ == '__main__':\n"
        "    child = mp.get_context('spawn').Process(target=busy); child.start()\n"
        "    print(child.pid, flush=True); time.sleep(120)\n")
    parent = subprocess.Popen([sys.executable, str(script)], stdout=subprocess.PIPE, text=True)
    child = psutil.Process(int(parent.stdout.readline()))
    time.sleep(1.5)  # the child is past its start-up, sleeping in its job
    parent.kill()
    parent.wait()
    try:
        child.wait(timeout=2)
    except psutil.TimeoutExpired:
        child.kill()
        pytest.fail("the child outlived its parent")


def test_with_slam_both_hands_land_on_the_truth_and_two_runs_write_the_same_dataset(tmp_path):
    """The default path, session → slam → retarget → dataset, in memory from one stage to the next."""
    from umi2robot.synth.generate import SynthConfig, synthesize
    from umi2robot.trajectory import from_ground_truth

    session = synthesize(tmp_path / "s", SynthConfig(seed=2, seconds=3.0, resolution=320))
    with_slam = OPTIONS.model_copy(update={"trajectory": "slam"})
    first = convert_batch([session], tmp_path / "first", with_slam, workers=1)
    assert not first.failed, first.failed
    ds = LeRobotV3(tmp_path / "first")
    truth = from_ground_truth(session / "ground_truth")
    for k, meta in enumerate(ds.episodes):
        ep = ds.episode(k)
        times = meta["umi2robot/session_start_s"] + ep["timestamp"]
        for side in ("left", "right"):
            true = np.stack([np.interp(times, truth.t, truth.hands[side].T_world_tcp[:, i, 3]) for i in range(3)], axis=1)
            error = np.linalg.norm(ep[f"umi.{side}.tcp_pose"][:, :3] - true, axis=1)
            assert np.sqrt(np.mean(error ** 2)) < 0.015, (side, error.max())  # the one-gripper recording's 320 px bound
    assert sum(len(ds.episode(k)["timestamp"]) for k in range(len(ds.episodes))) > 0.7 * len(truth.t)
    assert not convert_batch([session], tmp_path / "second", with_slam, workers=1).failed
    assert _dataset_files(tmp_path / "first") == _dataset_files(tmp_path / "second")
