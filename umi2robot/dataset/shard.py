"""One job's episodes (one session, one batch of robot demos) written to a shard folder.

A shard is the unit of work and of resumption: `data.parquet` (its episodes' frames, episode
indices local to the shard), one video file per camera holding all its episodes back to back,
and `shard.json` (per-episode lengths, tasks, video time ranges, statistics, and the size of
every other file in the shard). It becomes visible only when complete: everything is written under
`<folder>.tmp`, `shard.json` last, and renamed at `close()`; `is_complete` also checks that every
file `shard.json` lists is there at its size, so a damaged shard is converted again, never assembled.
`assemble` turns shards into one LeRobot v3.0 dataset.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path
from typing import Iterable

import numpy as np

from umi2robot.dataset.features import FeatureSet
from umi2robot.dataset.stats import array_stats, image_stats, to_json
from umi2robot.video import VideoWriter

SHARD_FILE = "shard.json"
IMAGE_STATS_FRAMES = 16  # frames per episode sampled for image statistics


class ShardError(ValueError):
    pass


def columns_to_table(features: dict[str, dict], columns: dict[str, np.ndarray]):
    """numpy columns → an arrow table; vectors as fixed-size lists, shape-[1] features as scalars."""
    import pyarrow as pa

    arrays = {}
    for name, column in columns.items():
        spec = features.get(name)
        if spec is None:
            raise ShardError(f"column {name!r} is not a declared feature")
        if spec["dtype"] == "string":
            arrays[name] = pa.array([str(v) for v in column], pa.string())
            continue
        value_type = {"float32": pa.float32(), "float64": pa.float64(), "int64": pa.int64(), "bool": pa.bool_()}[spec["dtype"]]
        column = np.asarray(column)
        if spec["shape"] == [1]:
            arrays[name] = pa.array(column.reshape(-1), value_type)
        else:
            flat = pa.array(column.reshape(-1), value_type)
            arrays[name] = pa.FixedSizeListArray.from_arrays(flat, int(np.prod(spec["shape"])))
    return pa.table(arrays)


class ShardWriter:
    def __init__(self, folder: str | Path, features: FeatureSet, codec: str = "av1", resolution: int | None = None,
                 crf: int | None = None):
        self.folder = Path(folder)
        self.tmp = self.folder.with_name(self.folder.name + ".tmp")
        shutil.rmtree(self.tmp, ignore_errors=True)
        self.tmp.mkdir(parents=True)
        self.features, self.codec, self.resolution = features, codec, resolution
        self.crf = crf
        self._writers: dict[str, VideoWriter] = {}
        self._video_frames = {key: 0 for key in features.cameras}
        self._video_shape: dict[str, tuple[int, int]] = {}
        self._tables, self._episodes = [], []

    def _writer(self, key: str) -> VideoWriter:
        if key not in self._writers:
            self._writers[key] = VideoWriter.for_dataset(self.tmp / f"{key}.mp4", self.features.fps, self.codec, self.crf)
        return self._writers[key]

    def add_episode(self, task: str, columns: dict[str, np.ndarray], videos: dict[str, Iterable[np.ndarray]],
                    extra: dict | None = None) -> None:
        """columns: per-frame arrays keyed by feature name (all declared data features);
        videos: per camera key, the episode's frames (H, W, 3) RGB uint8, as many as its length."""
        import cv2

        lengths = {name: len(c) for name, c in columns.items()}
        n = next(iter(lengths.values()))
        if any(v != n for v in lengths.values()):
            raise ShardError(f"episode columns differ in length: {lengths}")
        missing = set(self.features.data) - set(columns)
        if missing:
            raise ShardError(f"episode lacks the features {sorted(missing)}")
        if set(videos) != set(self.features.cameras):
            raise ShardError(f"episode videos {sorted(videos)} do not match the cameras {self.features.cameras}")
        episode = len(self._episodes)
        frame_index = np.arange(n)
        table = columns_to_table(self.features.data, columns)
        table = table.append_column("timestamp", _arrow_float32(frame_index / self.features.fps))
        table = table.append_column("frame_index", _arrow_int64(frame_index))
        table = table.append_column("episode_index", _arrow_int64(np.full(n, episode)))
        import pyarrow as pa

        table = table.append_column("task", pa.array([task] * n, pa.string()))
        self._tables.append(table)
        stats = {name: to_json(array_stats(np.asarray(c, dtype=np.float64).reshape(n, -1) if self.features.data[name]["shape"] != [1]
                                           else np.asarray(c, dtype=np.float64).reshape(n, 1)))
                 for name, c in columns.items() if self.features.data[name]["dtype"] != "string"}
        stats["timestamp"] = to_json(array_stats((frame_index / self.features.fps).reshape(n, 1)))
        stats["frame_index"] = to_json(array_stats(frame_index.reshape(n, 1)))
        videos_meta = {}
        sample = set(np.linspace(0, n - 1, min(n, IMAGE_STATS_FRAMES)).astype(int).tolist())
        for key, frames in videos.items():
            start = self._video_frames[key]
            sampled, count = [], 0
            writer = self._writer(key)
            for k, frame in enumerate(frames):
                if self.resolution and frame.shape[:2] != (self.resolution, self.resolution):
                    frame = cv2.resize(frame, (self.resolution, self.resolution), interpolation=cv2.INTER_AREA)
                shape = self._video_shape.setdefault(key, frame.shape[:2])
                if frame.shape[:2] != shape:
                    raise ShardError(f"{key}: frame {k} is {frame.shape[:2]}, earlier frames {shape}")
                writer.write(frame)
                if k in sample:
                    sampled.append(frame)
                count += 1
            if count != n:
                raise ShardError(f"{key}: {count} video frames for an episode of {n} frames")
            self._video_frames[key] += n
            videos_meta[key] = {"from_timestamp": start / self.features.fps, "to_timestamp": (start + n) / self.features.fps}
            stats[key] = to_json(image_stats(np.stack(sampled)))
        self._episodes.append({"episode": episode, "task": task, "length": n, "videos": videos_meta, "stats": stats,
                               "extra": extra or {}})

    def add_file(self, relative: str, text: str) -> None:
        """A side file (e.g. reports/<session>.json) that travels with the shard into the dataset's meta/."""
        path = self.tmp / relative
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text)

    def close(self) -> Path:
        """Commit the shard (a shard may hold no episodes: the session was converted, nothing was usable)."""
        import pyarrow as pa
        import pyarrow.parquet as pq

        for w in self._writers.values():
            w.close()
        if self._tables:
            pq.write_table(pa.concat_tables(self._tables), self.tmp / "data.parquet")
        files = {str(p.relative_to(self.tmp)): p.stat().st_size for p in sorted(self.tmp.rglob("*")) if p.is_file()}
        meta = {"fps": self.features.fps, "robot_type": self.features.robot_type, "codec": self.codec,
                "video_shape": {k: list(v) for k, v in self._video_shape.items()}, "episodes": self._episodes,
                "files": files}
        (self.tmp / SHARD_FILE).write_text(json.dumps(meta))
        shutil.rmtree(self.folder, ignore_errors=True)
        self.tmp.rename(self.folder)
        return self.folder

    def abort(self) -> None:
        for w in self._writers.values():
            try:
                w.close()
            except Exception:
                pass
        shutil.rmtree(self.tmp, ignore_errors=True)


def _arrow_float32(x):
    import pyarrow as pa

    return pa.array(np.asarray(x, np.float32), pa.float32())


def _arrow_int64(x):
    import pyarrow as pa

    return pa.array(np.asarray(x, np.int64), pa.int64())


def is_complete(folder: str | Path) -> bool:
    """The shard was committed and nothing it lists is missing or of another size."""
    folder = Path(folder)
    try:
        files = json.loads((folder / SHARD_FILE).read_text())["files"]
        return all((folder / name).stat().st_size == size for name, size in files.items())
    except (OSError, ValueError, KeyError, TypeError, AttributeError):
        return False
