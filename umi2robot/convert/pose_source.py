"""Episodes whose gripper poses were measured elsewhere → one dataset: UMI's replay buffers
(`dataset.zarr.zip`, umi2robot.umi_zarr) and LeRobot datasets of end-effector poses
(umi2robot.ee_dataset). Each episode is retargeted like a session's trajectory; no slam runs.

    OUT.work/shards/<source>-ep<k>/   one shard per episode (identity: the source's bytes, how it
                                      was read, the settings and versions), reused by a re-run
    OUT/                              assembled at the end, as `convert` does for sessions

A source has `episodes`, `trajectory(k)` (on our 30 Hz grid, from the episode's first frame),
`frames(k, side, times)` and `image_sides` (the hands it has images of).
"""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Callable

from umi2robot.convert.batch import BatchResult, _earlier_identity, _write_dataset, work_dir
from umi2robot.convert.identity import file_sha256, pipeline_identity, session_digests, stale_reason
from umi2robot.convert.job import write_shard
from umi2robot.dataset.shard import is_complete
from umi2robot.outputs import check_output, claim_output, writer_lock
from umi2robot.pipeline import PipelineConfig, retarget_trajectory, retargeter_for


def is_replay_buffer(path: Path) -> bool:
    return path.name.endswith(".zarr.zip") or (path.is_dir() and (path / "data").is_dir() and (path / "meta").is_dir()
                                              and (path / "meta" / ".zgroup").exists())


def convert_pose_source(source, out: str | Path, config: PipelineConfig, reading: dict, describe: Callable[[int], str],
                        on_event: Callable[[str, str, str], None] = lambda *a: None) -> BatchResult:
    """reading: how the source was read (part of each shard's identity); describe(k): where episode
    k came from, for its report. on_event(key, kind, detail) as convert_batch's. Raises OutputError
    for an output that is not ours to write."""
    path, out = Path(source.path), Path(out)
    check_output(out, "convert")
    work = claim_output(work_dir(out), "convert-work")
    result = BatchResult()
    with writer_lock(work, f"umi2robot convert {path} --out {out}"):
        (work / "shards").mkdir(exist_ok=True)
        content = {path.name: file_sha256(path)} if path.is_file() else session_digests(path, True)
        identity = json.loads(json.dumps({"files": content, "reading": reading, **pipeline_identity(config)}))
        retargeter = retargeter_for(config)
        stem = path.name.removesuffix(".zip").removesuffix(".zarr")
        done = []
        for k in range(len(source.episodes)):
            key = f"{stem}-ep{k:05d}"
            shard = work / "shards" / key
            if is_complete(shard) and stale_reason(_earlier_identity(shard), identity) is None:
                done.append(shard)
                result.skipped.append(key)
                on_event(key, "skipped", "converted in an earlier run")
                continue
            start = time.perf_counter()
            on_event(key, "stage", "retarget")
            trajectory = source.trajectory(k)
            timing = {"read": time.perf_counter() - start}
            if len(trajectory) < 2:
                result.failed[key] = f"{describe(k)}: too short to retarget ({len(trajectory)} frame on the 30 Hz grid)"
                on_event(key, "failed", result.failed[key])
                continue
            t0 = time.perf_counter()
            retargeted = retarget_trajectory(trajectory, config, retargeter)
            timing["retarget"] = time.perf_counter() - t0
            on_event(key, "stage", "write")
            frames = (lambda side, times, k=k: source.frames(k, side, times)) if source.image_sides else None
            write_shard(shard, trajectory, retargeted, None, frames, config, key, describe(k), timing, start,
                        {"trajectory_source": describe(k), "reading": reading}, identity)
            done.append(shard)
            on_event(key, "done", "")
        result.converted = [json.loads((d / "summary.json").read_text()) for d in done]
        _write_dataset([d for d, s in zip(done, result.converted) if s["episodes"] > 0], out, work, config, result,
                       cameras=bool(source.image_sides))
    return result
