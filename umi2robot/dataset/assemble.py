"""Shards → one LeRobot v3.0 dataset, committed atomically.

The dataset is built next to its final place and swapped in by rename, so a reader never sees a
half-written dataset and a killed run leaves the previous one intact. Shards keep their order
(the order of the sessions asked for), so the same shards always give the same dataset.
Each shard becomes one data file and one video file per camera (LeRobot v3.0 packs many
episodes per file and addresses them by index range and time range).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from umi2robot.dataset.features import INDEX_COLUMNS, FeatureSet
from umi2robot.dataset.shard import SHARD_FILE
from umi2robot.dataset.stats import aggregate, array_stats, from_json, time_at_limit, to_json
from umi2robot.outputs import check_output, link_or_copy, mark, remove_own

CHUNKS_SIZE = 1000
DATA_PATH = "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
VIDEO_PATH = "videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4"
EPISODES_PATH = "meta/episodes/chunk-000/file-000.parquet"
CODEC_NAMES = {"av1": "av1", "h264": "h264"}


def write_tasks(path: Path, tasks: list[str]) -> None:
    """tasks.parquet with the task string as the pandas index (LeRobot looks tasks up by it)."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    pandas_meta = {
        "index_columns": ["task"], "column_indexes": [{"name": None, "field_name": None, "pandas_type": "unicode",
                                                       "numpy_type": "object", "metadata": {"encoding": "UTF-8"}}],
        "columns": [{"name": "task_index", "field_name": "task_index", "pandas_type": "int64", "numpy_type": "int64", "metadata": None},
                    {"name": "task", "field_name": "task", "pandas_type": "unicode", "numpy_type": "object", "metadata": None}],
        "creator": {"library": "pyarrow", "version": pa.__version__}, "pandas_version": "2.2.3"}
    table = pa.table({"task_index": pa.array(np.arange(len(tasks)), pa.int64()), "task": pa.array(tasks, pa.string())})
    table = table.replace_schema_metadata({b"pandas": json.dumps(pandas_meta).encode()})
    pq.write_table(table, path)


def video_feature(shape: tuple[int, int], codec: str, fps: int) -> dict:
    h, w = shape
    return {"dtype": "video", "shape": [h, w, 3], "names": ["height", "width", "channels"],
            "info": {"video.height": h, "video.width": w, "video.codec": CODEC_NAMES[codec], "video.pix_fmt": "yuv420p",
                     "video.is_depth_map": False, "video.fps": fps, "video.channels": 3, "has_audio": False}}


def assemble(shards: list[str | Path], out: str | Path, features: FeatureSet, extra_meta: dict | None = None,
             kind: str = "convert", overwrite: bool = False) -> dict:
    """Write the dataset at `out` from complete shards; returns its info.json content. `out` must be
    new, empty or an earlier `kind` output of the toolkit (umi2robot.outputs)."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    out = Path(out)
    check_output(out, kind, overwrite)
    staging = staging_folder(out, "assembling", kind)
    (staging / "meta").mkdir()
    metas = [json.loads((Path(s) / SHARD_FILE).read_text()) for s in shards]
    if not metas:
        raise ValueError("no shards to assemble")
    tasks = list(dict.fromkeys(ep["task"] for meta in metas for ep in meta["episodes"]))  # first-seen order
    task_index = {t: i for i, t in enumerate(tasks)}
    video_shape, episode_rows, episode_stats, tables = {}, [], [], []
    next_episode = next_index = file_number = 0
    for shard, meta in zip(shards, metas):
        _copy_reports(Path(shard), staging)
        if not meta["episodes"]:
            continue
        chunk, file_index = divmod(file_number, CHUNKS_SIZE)
        file_number += 1
        tables.append(_write_data_file(Path(shard), staging / DATA_PATH.format(chunk_index=chunk, file_index=file_index),
                                       task_index, next_episode, next_index))
        _copy_videos(Path(shard), meta, staging, chunk, file_index, video_shape)
        offset = next_index
        for ep in meta["episodes"]:
            row, stats = _episode_row(ep, next_episode, offset, chunk, file_index, task_index[ep["task"]])
            episode_rows.append(row)
            episode_stats.append(stats)
            offset += ep["length"]
            next_episode += 1
        next_index += tables[-1].num_rows
    if not episode_rows:
        remove_own(staging)
        raise ValueError("the shards hold no episodes")
    episodes_path = staging / EPISODES_PATH
    episodes_path.parent.mkdir(parents=True)
    pq.write_table(pa.Table.from_pylist(episode_rows), episodes_path)
    write_tasks(staging / "meta" / "tasks.parquet", tasks)
    stats = _global_stats(pa.concat_tables(tables), features, episode_stats)
    (staging / "meta" / "stats.json").write_text(json.dumps({k: to_json(v) for k, v in stats.items()}, indent=1))
    info = _info(features, video_shape, metas[0]["codec"], next_episode, next_index, len(tasks))
    (staging / "meta" / "info.json").write_text(json.dumps(info, indent=2))
    if extra_meta:
        (staging / "meta" / "umi2robot.json").write_text(json.dumps(extra_meta, indent=1))
    swap_in(staging, out)
    return info


def _copy_reports(shard: Path, staging: Path) -> None:
    reports = shard / "reports"
    if reports.is_dir():
        for f in sorted(reports.iterdir()):
            if (staging / "meta" / "reports" / f.name).exists():  # two sessions' reports under one name
                raise ValueError(f"{shard}: its report {f.name} has the name of another shard's report")
            link_or_copy(f, staging / "meta" / "reports" / f.name)


def _write_data_file(shard: Path, path: Path, task_index: dict[str, int], first_episode: int, first_index: int):
    """The shard's rows as one data file: episode and frame indices made global, tasks as indices."""
    import pyarrow as pa
    import pyarrow.compute as pc
    import pyarrow.parquet as pq

    table = pq.read_table(shard / "data.parquet")
    task_ids = pa.array([task_index[t] for t in table.column("task").to_pylist()], pa.int64())
    table = table.drop(["task"])
    local = table.column("episode_index")
    table = table.set_column(table.schema.get_field_index("episode_index"), "episode_index", pc.add(local, first_episode))
    table = table.append_column("index", pa.array(np.arange(first_index, first_index + table.num_rows), pa.int64()))
    table = table.append_column("task_index", task_ids)
    path.parent.mkdir(parents=True, exist_ok=True)
    pq.write_table(table, path)
    return table


def _copy_videos(shard: Path, meta: dict, staging: Path, chunk: int, file_index: int, video_shape: dict) -> None:
    """Each camera's video file of the shard into the dataset; every shard's must have one shape per camera."""
    for key, shape in meta["video_shape"].items():
        video_shape.setdefault(key, tuple(shape))
        if tuple(shape) != video_shape[key]:
            raise ValueError(f"{shard}: {key} is {shape}, other shards {list(video_shape[key])}")
        link_or_copy(shard / f"{key}.mp4", staging / VIDEO_PATH.format(video_key=key, chunk_index=chunk,
                                                                        file_index=file_index))


def _episode_row(ep: dict, episode: int, offset: int, chunk: int, file_index: int, task: int) -> tuple[dict, dict]:
    """(the episode's row in meta/episodes, its per-feature statistics)."""
    row = {"episode_index": episode, "tasks": [ep["task"]], "length": ep["length"],
           "data/chunk_index": chunk, "data/file_index": file_index,
           "dataset_from_index": offset, "dataset_to_index": offset + ep["length"]}
    for key, v in ep["videos"].items():
        row.update({f"videos/{key}/chunk_index": chunk, f"videos/{key}/file_index": file_index,
                    f"videos/{key}/from_timestamp": v["from_timestamp"], f"videos/{key}/to_timestamp": v["to_timestamp"]})
    row.update({"meta/episodes/chunk_index": 0, "meta/episodes/file_index": 0})
    stats = dict(ep["stats"])
    stats["episode_index"] = to_json(array_stats(np.full((ep["length"], 1), episode)))
    stats["index"] = to_json(array_stats(np.arange(offset, offset + ep["length"]).reshape(-1, 1)))
    stats["task_index"] = to_json(array_stats(np.full((ep["length"], 1), task)))
    for feature, s in stats.items():
        for stat, value in s.items():
            row[f"stats/{feature}/{stat}"] = np.asarray(value, dtype=np.float64).ravel().tolist()
    for k, v in ep.get("extra", {}).items():
        row[f"umi2robot/{k}"] = v if isinstance(v, (int, float, str, bool)) else json.dumps(v)
    return row, stats


def _info(features: FeatureSet, video_shape: dict, codec: str, episodes: int, frames: int, tasks: int) -> dict:
    all_features = dict(features.data)
    all_features.update({key: video_feature(video_shape[key], codec, features.fps) for key in features.cameras})
    all_features.update(INDEX_COLUMNS)
    return {"codebase_version": "v3.0", "robot_type": features.robot_type, "total_episodes": episodes,
            "total_frames": frames, "total_tasks": tasks, "chunks_size": CHUNKS_SIZE,
            "data_files_size_in_mb": 100, "video_files_size_in_mb": 500, "fps": features.fps,
            "splits": {"train": f"0:{episodes}"}, "data_path": DATA_PATH, "video_path": VIDEO_PATH,
            "features": all_features}


def _global_stats(table, features: FeatureSet, episode_stats: list[dict]) -> dict[str, dict]:
    """Exact statistics over all frames for data features; images aggregated from episode samples."""
    out = {}
    for name in list(features.data) + [k for k in INDEX_COLUMNS]:
        spec = features.data.get(name) or INDEX_COLUMNS[name]
        if spec["dtype"] == "string":
            continue
        column = table.column(name).combine_chunks()
        if spec["shape"] == [1]:
            values = column.to_numpy(zero_copy_only=False).reshape(-1, 1)
        else:
            values = column.flatten().to_numpy(zero_copy_only=False).reshape(len(column), -1)
        out[name] = array_stats(values)
        if name == "action" and features.action_limits:
            out[name]["time_at_limit"] = time_at_limit(values, features.action_limits)
    for key in features.cameras:
        out[key] = aggregate([from_json(s[key]) for s in episode_stats])
    return out


def staging_folder(out: Path, purpose: str, kind: str) -> Path:
    """`.<out>.<purpose>` beside `out`, empty and marked as the toolkit's (what a killed run left there is ours)."""
    staging = out.with_name(f".{out.name}.{purpose}")
    remove_own(staging)
    staging.mkdir(parents=True)
    mark(staging, kind)
    return staging


def swap_in(staging: Path, out: Path) -> None:
    """Replace `out` (absent, empty or the toolkit's) by the finished `staging` folder."""
    old = out.with_name(f".{out.name}.old")
    remove_own(old)
    if out.exists():
        out.rename(old)
    staging.rename(out)
    remove_own(old)
