"""Read a LeRobot v3.0 dataset (ours or anyone's) without `lerobot`: metadata, frames, video."""

from __future__ import annotations

import json
from functools import cached_property
from pathlib import Path

import numpy as np


class DatasetError(ValueError):
    pass


class LeRobotV3:
    def __init__(self, root: str | Path):
        self.root = Path(root)
        info = self.root / "meta" / "info.json"
        if not info.exists():
            raise DatasetError(f"{self.root}: not a LeRobot dataset (no meta/info.json)")
        self.info = json.loads(info.read_text())
        if self.info.get("codebase_version") != "v3.0":
            raise DatasetError(f"{self.root}: codebase_version {self.info.get('codebase_version')!r}, expected 'v3.0'")
        self.fps = int(self.info["fps"])
        self.features = self.info["features"]
        self.video_keys = [k for k, f in self.features.items() if f["dtype"] == "video"]
        self.image_keys = [k for k, f in self.features.items() if f["dtype"] == "image"]  # use_videos=False: PNGs in the parquet
        self.camera_keys = self.video_keys + self.image_keys

    @cached_property
    def tasks(self) -> list[str]:
        import pyarrow.parquet as pq

        table = pq.read_table(self.root / "meta" / "tasks.parquet")
        order = np.argsort(table.column("task_index").to_numpy())
        names = table.column("task" if "task" in table.column_names else "__index_level_0__").to_pylist()
        return [names[i] for i in order]

    @cached_property
    def episodes(self) -> list[dict]:
        import pyarrow as pa
        import pyarrow.parquet as pq

        files = sorted((self.root / "meta" / "episodes").glob("chunk-*/file-*.parquet"))
        rows = pa.concat_tables([pq.read_table(f) for f in files]).to_pylist()
        return sorted(rows, key=lambda r: r["episode_index"])

    @cached_property
    def stats(self) -> dict[str, dict[str, np.ndarray]]:
        raw = json.loads((self.root / "meta" / "stats.json").read_text())
        return {k: {s: np.asarray(v) for s, v in d.items()} for k, d in raw.items()}

    def __len__(self) -> int:
        return int(self.info["total_frames"])

    def _data_file(self, episode: dict) -> Path:
        return self.root / self.info["data_path"].format(chunk_index=episode["data/chunk_index"],
                                                         file_index=episode["data/file_index"])

    def episode(self, index: int) -> dict[str, np.ndarray]:
        """All data columns of one episode but images: vectors as (N, D) arrays, scalars as (N,), strings as lists."""
        ep = self.episodes[index]
        table = self._episode_table(ep, exclude=self.image_keys)  # images: camera_frames decodes them on request
        out = {}
        for name in table.column_names:
            column = table.column(name).combine_chunks()
            spec = self.features.get(name, {"dtype": None, "shape": [1]})
            if spec["dtype"] == "string":
                out[name] = column.to_pylist()
            elif list(spec["shape"]) != [1]:
                out[name] = column.flatten().to_numpy(zero_copy_only=False).reshape(len(column), *spec["shape"])
            else:
                out[name] = column.to_numpy(zero_copy_only=False)
        return out

    def _episode_table(self, ep: dict, columns: list[str] | None = None, exclude: list[str] = ()):
        import pyarrow.compute as pc
        import pyarrow.parquet as pq

        path = self._data_file(ep)
        if columns is None:
            columns = [c for c in pq.read_schema(path).names if c not in exclude]
        table = pq.read_table(path, columns=sorted({*columns, "episode_index"}))
        return table.filter(pc.equal(table.column("episode_index"), ep["episode_index"]))

    def camera_frames(self, key: str, index: int) -> np.ndarray:
        """(N, H, W, 3) RGB frames of one episode's camera, stored as video or as images."""
        if key in self.image_keys:
            return self.image_frames(key, index)
        return self.video_frames(key, index)

    def image_frames(self, key: str, index: int) -> np.ndarray:
        """An image-stored camera (LeRobot's use_videos=False): each row {bytes, path}, PNG/JPEG bytes
        in the parquet or a file path relative to the dataset."""
        import cv2

        frames = []
        for row in self._episode_table(self.episodes[index], [key]).column(key).to_pylist():
            data = row.get("bytes") if row else None
            if data is None and row and row.get("path"):
                data = (self.root / row["path"]).read_bytes()
            if data is None:
                raise DatasetError(f"{key} episode {index}: a frame with neither image bytes nor a path")
            image = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR)
            if image is None:
                raise DatasetError(f"{key} episode {index}: an image that does not decode")
            frames.append(cv2.cvtColor(image, cv2.COLOR_BGR2RGB))
        return np.stack(frames)

    def video_path(self, key: str, index: int) -> Path:
        ep = self.episodes[index]
        return self.root / self.info["video_path"].format(video_key=key, chunk_index=ep[f"videos/{key}/chunk_index"],
                                                          file_index=ep[f"videos/{key}/file_index"])

    def video_frames(self, key: str, index: int) -> np.ndarray:
        """(N, H, W, 3) RGB frames of one episode, picked by presentation time as LeRobot does."""
        import av

        ep = self.episodes[index]
        t0, t1 = ep[f"videos/{key}/from_timestamp"], ep[f"videos/{key}/to_timestamp"]
        frames = []
        with av.open(str(self.video_path(key, index))) as container:
            stream = container.streams.video[0]
            if t0 > 0:  # jump to the keyframe before the episode instead of decoding the file from its start
                container.seek(int(max(0.0, t0 - 1.0) / stream.time_base), stream=stream, backward=True)
            for frame in container.decode(stream):
                t = float(frame.pts * stream.time_base)
                if t < t0 - 0.5 / self.fps:
                    continue
                if t >= t1 - 0.5 / self.fps:
                    break
                frames.append(frame.to_ndarray(format="rgb24"))
        if len(frames) != ep["length"]:
            raise DatasetError(f"{key} episode {index}: {len(frames)} video frames for {ep['length']} data frames")
        return np.stack(frames)
