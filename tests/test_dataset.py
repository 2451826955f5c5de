"""LeRobot dataset I/O: round trip of every feature, statistics against numpy, real readers, v2.1."""

from __future__ import annotations

import json

import numpy as np
import pytest

from umi2robot.dataset import LeRobotV3, ShardWriter, assemble, umi_features
from umi2robot.dataset.stats import QUANTILES, quantile_name
from umi2robot.embodiment import load_embodiment

FPS = 30


def _episode(rng, features, n):
    columns = {}
    for name, spec in features.data.items():
        shape = (n,) if spec["shape"] == [1] else (n, *spec["shape"])
        if spec["dtype"] == "float32":
            columns[name] = rng.normal(size=shape).astype(np.float32)
        elif spec["dtype"] == "bool":
            columns[name] = rng.random(shape) > 0.5
        else:
            columns[name] = [f"{name}-{rng.integers(3)}" for _ in range(n)]
    # frame k of camera c has the value 8k + 40c, so the reader's frame picking is checkable
    videos = {key: [np.full((48, 48, 3), (8 * k + 40 * c) % 250, np.uint8) for k in range(n)]
              for c, key in enumerate(features.cameras)}
    return columns, videos


@pytest.fixture(scope="module")
def written(tmp_path_factory):
    root = tmp_path_factory.mktemp("ds")
    features = umi_features(load_embodiment("x2w"))
    rng = np.random.default_rng(0)
    truth, shards = [], []
    for s, lengths in enumerate([(30, 25), (28,)]):
        writer = ShardWriter(root / "work" / f"shard{s}", features, codec="av1")  # what LeRobot writes
        for e, n in enumerate(lengths):
            columns, videos = _episode(rng, features, n)
            task = f"fold item {s + e}"
            writer.add_episode(task, columns, videos)
            truth.append((task, columns))
        shards.append(writer.close())
    (root / "dataset").mkdir()  # an empty folder the user made for it
    info = assemble(shards, root / "dataset", features)
    return root / "dataset", truth, info, features


def test_round_trip_of_every_feature(written):
    path, truth, info, features = written
    ds = LeRobotV3(path)
    assert info["total_episodes"] == 3 and info["total_frames"] == 83 and len(ds.episodes) == 3
    assert ds.tasks == ["fold item 0", "fold item 1"]
    offset = 0
    for index, (task, columns) in enumerate(truth):
        ep = ds.episode(index)
        n = len(columns["action"])
        assert ds.episodes[index]["tasks"] == [task]
        assert ds.episodes[index]["dataset_from_index"] == offset
        np.testing.assert_array_equal(ep["index"], np.arange(offset, offset + n))
        np.testing.assert_array_equal(ep["frame_index"], np.arange(n))
        np.testing.assert_allclose(ep["timestamp"], np.arange(n) / FPS, atol=1e-6)
        assert (ep["episode_index"] == index).all()
        assert [ds.tasks[i] for i in ep["task_index"]] == [task] * n
        for name, value in columns.items():
            if features.data[name]["dtype"] == "string":
                assert ep[name] == value, name
            else:
                np.testing.assert_array_equal(ep[name], value, err_msg=name)
        for c, key in enumerate(features.cameras):
            frames = ds.video_frames(key, index)
            assert frames.shape == (n, 48, 48, 3)
            np.testing.assert_allclose(frames[:, 24, 24].mean(axis=1), (8 * np.arange(n) + 40 * c) % 250, atol=3)
        offset += n


def test_statistics_match_numpy(written):
    path, truth, _, _ = written
    ds = LeRobotV3(path)
    action = np.concatenate([columns["action"] for _, columns in truth]).astype(np.float64)
    stats = ds.stats["action"]
    np.testing.assert_allclose(stats["mean"], action.mean(axis=0), rtol=1e-6)
    np.testing.assert_allclose(stats["std"], action.std(axis=0), rtol=1e-6)
    np.testing.assert_allclose(stats["min"], action.min(axis=0))
    for q in QUANTILES:
        np.testing.assert_allclose(stats[quantile_name(q)], np.quantile(action, q, axis=0), rtol=1e-6)
    assert int(stats["count"][0]) == len(action)
    # time at a URDF limit per action dim: joint targets within 0.02 rad (1 mm for the fingers); wheels none
    emb = load_embodiment("x2w")
    lower, upper, revolute = emb.joint_limits()
    j = emb.joints.index("left_elbow")
    d = list(emb.action.names).index("left_elbow.pos")
    near = (action[:, d] < lower[j] + 0.02) | (action[:, d] > upper[j] - 0.02)
    assert stats["time_at_limit"][d] == pytest.approx(near.mean()) and 0 < near.mean() < 1
    g = list(emb.action.names).index("left_gripper.pos")
    jg = emb.joints.index("left_gripper")
    assert stats["time_at_limit"][g] == pytest.approx(((action[:, g] < lower[jg] + 0.001) | (action[:, g] > upper[jg] - 0.001)).mean())
    assert not np.any(stats["time_at_limit"][emb.action.block("wheel_velocity").slice])
    first = truth[0][1]["observation.state"].astype(np.float64)
    episode_mean = np.asarray(ds.episodes[0]["stats/observation.state/mean"])
    np.testing.assert_allclose(episode_mean, first.mean(axis=0), rtol=1e-6)
    image = ds.stats["observation.images.left_wrist"]
    assert np.asarray(image["mean"]).shape == (3, 1, 1) and 0 < float(np.asarray(image["mean"]).mean()) < 1


def test_rerun_reads_it_as_lerobot(written):
    rerun_experimental = pytest.importorskip("rerun.experimental")
    path, truth, _, _ = written
    reader = rerun_experimental.LeRobotReader(path)
    assert reader.version == "v3" and reader.episodes() == [0, 1, 2]
    entities = {str(c.entity_path) for c in reader.stream(1)}
    assert {"/action", "/observation.state", "/observation.images.left_wrist"} <= entities


def test_tasks_are_the_pandas_index(written):
    import pyarrow.parquet as pq

    schema = pq.read_schema(written[0] / "meta" / "tasks.parquet")
    assert json.loads(schema.metadata[b"pandas"])["index_columns"] == ["task"]


def test_v21_export(written, tmp_path):
    from umi2robot.dataset.v21 import export_v21

    path, truth, _, features = written
    info = export_v21(path, tmp_path / "v21")
    assert info["codebase_version"] == "v2.1" and info["total_videos"] == 3 * len(features.cameras)
    episodes = [json.loads(line) for line in (tmp_path / "v21" / "meta" / "episodes.jsonl").read_text().splitlines()]
    assert [e["length"] for e in episodes] == [30, 25, 28]
    import pyarrow.parquet as pq

    table = pq.read_table(tmp_path / "v21" / "data" / "chunk-000" / "episode_000002.parquet")
    np.testing.assert_array_equal(np.stack(table.column("action").to_pylist()), truth[2][1]["action"])
    from umi2robot.video import probe_video

    video = tmp_path / "v21" / "videos" / "chunk-000" / "observation.images.right_wrist" / "episode_000001.mp4"
    assert probe_video(video).frames == 25
    rerun_experimental = pytest.importorskip("rerun.experimental")
    assert rerun_experimental.LeRobotReader(tmp_path / "v21").version == "v2"


def test_writer_rejects_inconsistent_episodes(tmp_path):
    from umi2robot.dataset.shard import ShardError

    features = umi_features(load_embodiment("x2w"))
    columns, videos = _episode(np.random.default_rng(1), features, 10)
    writer = ShardWriter(tmp_path / "s", features, codec="h264")
    with pytest.raises(ShardError, match="lacks the features"):
        writer.add_episode("t", {k: v for k, v in columns.items() if k != "action"}, videos)
    videos["observation.images.left_wrist"] = videos["observation.images.left_wrist"][:7]
    with pytest.raises(ShardError, match="7 video frames"):
        writer.add_episode("t", columns, videos)
    writer.abort()
    assert not (tmp_path / "s").exists() and not (tmp_path / "s.tmp").exists()


def test_an_empty_folder_becomes_the_dataset(tmp_path):
    from umi2robot.outputs import remove_own

    (tmp_path / "empty").mkdir()
    remove_own(tmp_path / "empty")  # an empty folder holds nobody's work
    assert not (tmp_path / "empty").exists()
    (tmp_path / "full").mkdir()
    (tmp_path / "full" / "x").write_text("y")
    with pytest.raises(ValueError, match="will not delete it"):
        remove_own(tmp_path / "full")
    assert (tmp_path / "full" / "x").read_text() == "y"


def test_outputs_of_earlier_versions_are_still_known_as_ours(tmp_path):
    from umi2robot.outputs import check_output, output_kind

    old_session = tmp_path / "demo_out" / "session"  # what `make demo` left before folders were marked
    (old_session / "ground_truth").mkdir(parents=True)
    (old_session / "ground_truth" / "truth.yaml").write_text(
        "note: Ground truth of a synthetic session. No pipeline stage reads this folder.\n")
    assert output_kind(old_session) == "synth" and check_output(old_session, "synth")
    lookalike = tmp_path / "mine"
    (lookalike / "ground_truth").mkdir(parents=True)
    (lookalike / "ground_truth" / "truth.yaml").write_text("my own notes\n")
    assert output_kind(lookalike) is None
