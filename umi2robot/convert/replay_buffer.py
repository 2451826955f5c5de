"""UMI's replay buffer (`dataset.zarr.zip`) → one dataset: each UMI episode retargeted like a
session's trajectory, its wrist images as the wrist cameras.

    OUT.work/shards/<buffer>-ep<k>/   one shard per UMI episode (identity: the buffer's bytes,
                                      the settings and versions), reused by a re-run
    OUT/                              assembled at the end, as `convert` does for sessions

No slam runs: UMI's pipeline already measured the poses. The episode's clock starts at its first
row, and the rows are taken to be frames at `fps` (the buffer stores no times).
"""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Callable

from umi2robot.convert.batch import BatchResult, _earlier_identity, _write_dataset, work_dir
from umi2robot.convert.identity import file_sha256, pipeline_identity, session_digests, stale_reason
from umi2robot.convert.job import ConvertOptions, retarget_config, write_shard
from umi2robot.dataset.shard import is_complete
from umi2robot.outputs import check_output, claim_output, writer_lock
from umi2robot.umi_zarr import UMI_FPS, UmiZarrError, open_replay_buffer


def is_replay_buffer(path: Path) -> bool:
    return path.name.endswith(".zarr.zip") or (path.is_dir() and (path / "data").is_dir() and (path / "meta").is_dir())


def convert_replay_buffer(path: str | Path, out: str | Path, options: ConvertOptions, one_arm_side: str = "right",
                          fps: float = UMI_FPS, dataset_format: str = "v3",
                          on_event: Callable[[str, str, str], None] = lambda *a: None) -> BatchResult:
    """on_event(key, kind, detail) as convert_batch's. Raises UmiZarrError for a buffer that cannot
    be read (before anything is written) and OutputError for an output that is not ours to write."""
    path, out = Path(path), Path(out)
    buffer = open_replay_buffer(path, one_arm_side, fps)
    check_output(out, "convert")
    work = claim_output(work_dir(out), "convert-work")
    result = BatchResult()
    with writer_lock(work, f"umi2robot convert {path} --out {out}"):
        (work / "shards").mkdir(exist_ok=True)
        content = {"replay_buffer": file_sha256(path)} if path.is_file() else session_digests(path, True)
        identity = json.loads(json.dumps({"files": content, "reading": {"one_arm_side": one_arm_side, "fps": fps},
                                          **pipeline_identity(options)}))
        from retarget.pipeline import Retargeter
        from umi2robot.embodiment import load_embodiment

        retargeter = Retargeter(load_embodiment(options.robot), retarget_config(options))
        stem = path.name.removesuffix(".zip").removesuffix(".zarr")
        done = []
        for k, (start_row, end_row) in enumerate(buffer.episodes):
            key = f"{stem}-ep{k:05d}"
            shard = work / "shards" / key
            done.append(shard)
            if is_complete(shard) and stale_reason(_earlier_identity(shard), identity) is None:
                result.skipped.append(key)
                on_event(key, "skipped", "converted in an earlier run")
                continue
            start = time.perf_counter()
            on_event(key, "stage", "retarget")
            trajectory = buffer.trajectory(k)
            timing = {"read": time.perf_counter() - start}
            if len(trajectory) < 2:
                result.failed[key] = f"{path}: episode {k} has {end_row - start_row} row(s); retargeting needs 2 frames"
                on_event(key, "failed", result.failed[key])
                done.pop()
                continue
            t0 = time.perf_counter()
            retargeted = retargeter.run(trajectory)
            timing["retarget"] = time.perf_counter() - t0
            on_event(key, "stage", "write")
            write_shard(shard, trajectory, retargeted, [], [], lambda side, times: buffer.frames(k, side, times),
                        options, key, f"{path}#episode{k}", timing, start,
                        {"trajectory_source": f"UMI replay buffer {path.name}, episode {k} (rows {start_row}-{end_row}, "
                                              f"taken as {fps:.3f} fps)",
                         "umi_robots": {f"robot{r}": side for r, side in buffer.sides.items()}}, identity)
            on_event(key, "done", "")
        result.converted = [json.loads((d / "summary.json").read_text()) for d in done]
        _write_dataset([d for d, s in zip(done, result.converted) if s["episodes"] > 0], out, work, options,
                       dataset_format, result)
    return result


__all__ = ["UmiZarrError", "convert_replay_buffer", "is_replay_buffer"]
