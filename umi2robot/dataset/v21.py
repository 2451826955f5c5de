"""Export a v3.0 dataset to LeRobot v2.1 (one parquet and one video per episode; openpi reads this).

Videos are re-encoded per episode from the v3.0 files (same codec and quality settings).
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np

from umi2robot.dataset.assemble import staging_folder, swap_in
from umi2robot.dataset.reader import LeRobotV3
from umi2robot.outputs import check_output
from umi2robot.video import VideoWriter

DATA_PATH = "data/chunk-{episode_chunk:03d}/episode_{episode_index:06d}.parquet"
VIDEO_PATH = "videos/chunk-{episode_chunk:03d}/{video_key}/episode_{episode_index:06d}.mp4"


def _jsonl(path: Path, rows: list[dict]) -> None:
    path.write_text("".join(json.dumps(r) + "\n" for r in rows))


def export_v21(source: str | Path, out: str | Path, progress=None, kind: str = "convert", overwrite: bool = False) -> dict:
    import pyarrow.compute as pc
    import pyarrow.parquet as pq

    ds = LeRobotV3(source)
    out = Path(out)
    check_output(out, kind, overwrite)
    staging = staging_folder(out, "exporting", kind)
    (staging / "meta").mkdir()
    chunks_size = int(ds.info["chunks_size"])
    episodes_rows, stats_rows = [], []
    for ep in ds.episodes:
        index = int(ep["episode_index"])
        chunk = index // chunks_size
        table = pq.read_table(ds._data_file(ep))
        table = table.filter(pc.equal(table.column("episode_index"), index))
        path = staging / DATA_PATH.format(episode_chunk=chunk, episode_index=index)
        path.parent.mkdir(parents=True, exist_ok=True)
        pq.write_table(table, path)
        for key in ds.video_keys:
            codec = ds.features[key]["info"]["video.codec"]
            video = staging / VIDEO_PATH.format(episode_chunk=chunk, video_key=key, episode_index=index)
            video.parent.mkdir(parents=True, exist_ok=True)
            with VideoWriter.for_dataset(video, ds.fps, codec) as writer:
                for frame in ds.video_frames(key, index):
                    writer.write(frame)
        episodes_rows.append({"episode_index": index, "tasks": list(ep["tasks"]), "length": int(ep["length"])})
        stats = {}
        for column, value in ep.items():
            if column.startswith("stats/"):
                _, feature, stat = column.split("/", 2)
                shape = [3, 1, 1] if feature in ds.video_keys and stat != "count" else None
                v = np.asarray(value)
                stats.setdefault(feature, {})[stat] = (v.reshape(shape) if shape else v).tolist()
        stats_rows.append({"episode_index": index, "stats": stats})
        if progress:
            progress()
    _jsonl(staging / "meta" / "episodes.jsonl", episodes_rows)
    _jsonl(staging / "meta" / "episodes_stats.jsonl", stats_rows)
    _jsonl(staging / "meta" / "tasks.jsonl", [{"task_index": i, "task": t} for i, t in enumerate(ds.tasks)])
    shutil.copy2(ds.root / "meta" / "stats.json", staging / "meta" / "stats.json")
    info = {k: v for k, v in ds.info.items() if k not in ("data_files_size_in_mb", "video_files_size_in_mb")}
    total = int(ds.info["total_episodes"])
    info.update({"codebase_version": "v2.1", "data_path": DATA_PATH, "video_path": VIDEO_PATH,
                 "total_chunks": max(1, -(-total // chunks_size)), "total_videos": total * len(ds.video_keys)})
    (staging / "meta" / "info.json").write_text(json.dumps(info, indent=2))
    for extra in ("reports", "umi2robot.json"):
        if (ds.root / "meta" / extra).exists():
            src = ds.root / "meta" / extra
            (shutil.copytree if src.is_dir() else shutil.copy2)(src, staging / "meta" / extra)
    swap_in(staging, out)
    return info
