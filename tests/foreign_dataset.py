"""A LeRobot v3.0 dataset of a robot umi2robot does not ship, written the way LeRobot writes one
with `use_videos=False` (images as PNG bytes in the parquet; the marked LeRobot test reads
LeRobot's own such dataset with the same reader): 14-D actions and states, 50 fps, robot_type
'aloha', one head camera. Its actions are learnable from its states and images: every joint
follows a sine whose phase the image brightness shows.
"""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq


def write_foreign_dataset(root: Path, episodes: int = 4, frames: int = 75, fps: int = 50, dim: int = 14,
                          size: int = 32, robot_type: str = "aloha", camera: str = "observation.images.cam_high") -> Path:
    root = Path(root)
    (root / "meta" / "episodes" / "chunk-000").mkdir(parents=True)
    (root / "data" / "chunk-000").mkdir(parents=True)
    rows: dict[str, list] = {k: [] for k in ("action", "observation.state", camera, "timestamp", "frame_index",
                                             "episode_index", "index", "task_index")}
    meta = []
    for e in range(episodes):
        t = np.arange(frames + 1) / fps
        phase = 2 * np.pi * 0.5 * t + e
        joints = 0.4 * np.sin(phase[:, None] + np.linspace(0, 1, dim)[None]).astype(np.float32)
        for k in range(frames):
            img = np.full((size, size, 3), int(127 + 120 * np.sin(phase[k])), np.uint8)
            img[: size // 2, :, 1] = int(127 + 120 * np.cos(phase[k]))
            rows[camera].append({"bytes": cv2.imencode(".png", img)[1].tobytes(), "path": None})
            rows["observation.state"].append(joints[k].tolist())
            rows["action"].append(joints[k + 1].tolist())
            rows["timestamp"].append(k / fps)
            rows["frame_index"].append(k)
            rows["episode_index"].append(e)
            rows["index"].append(e * frames + k)
            rows["task_index"].append(0)
        meta.append({"episode_index": e, "tasks": ["wave"], "length": frames, "data/chunk_index": 0,
                     "data/file_index": 0, "dataset_from_index": e * frames, "dataset_to_index": (e + 1) * frames})
    vector = pa.list_(pa.float32(), dim)
    image = pa.struct([("bytes", pa.binary()), ("path", pa.string())])
    schema = pa.schema([("action", vector), ("observation.state", vector), (camera, image), ("timestamp", pa.float32()),
                        ("frame_index", pa.int64()), ("episode_index", pa.int64()), ("index", pa.int64()),
                        ("task_index", pa.int64())])
    pq.write_table(pa.table(rows, schema=schema), root / "data" / "chunk-000" / "file-000.parquet")
    pq.write_table(pa.Table.from_pylist(meta), root / "meta" / "episodes" / "chunk-000" / "file-000.parquet")
    pq.write_table(pa.table({"task_index": [0], "task": ["wave"]}), root / "meta" / "tasks.parquet")
    names = [f"joint_{i}" for i in range(dim)]
    features = {
        "action": {"dtype": "float32", "shape": [dim], "names": names},
        "observation.state": {"dtype": "float32", "shape": [dim], "names": names},
        camera: {"dtype": "image", "shape": [size, size, 3], "names": ["height", "width", "channels"]},
        **{k: {"dtype": d, "shape": [1], "names": None} for k, d in (("timestamp", "float32"), ("frame_index", "int64"),
                                                                     ("episode_index", "int64"), ("index", "int64"),
                                                                     ("task_index", "int64"))},
    }
    info = {"codebase_version": "v3.0", "robot_type": robot_type, "fps": fps, "total_episodes": episodes,
            "total_frames": episodes * frames, "total_tasks": 1, "chunks_size": 1000,
            "data_path": "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet", "video_path": None,
            "features": features}
    (root / "meta" / "info.json").write_text(json.dumps(info, indent=1))
    return root
