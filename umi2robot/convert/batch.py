"""Many sessions → one dataset, without ever losing finished work.

    OUT.work/options.json        what the shards were made with (a change starts them afresh)
    OUT.work/shards/<key>/       one complete shard per converted session (renamed in when done)
    OUT.work/failed/<key>.json   why a session failed (retried on the next run)
    OUT/                         the assembled dataset, swapped in atomically at the end

Re-running the same command skips sessions whose shard exists, so a killed run resumes, and
the dataset is assembled from the shards in the order the sessions were given: a resumed run
and an uninterrupted one write the same dataset.
"""

from __future__ import annotations

import json
import os
import shutil
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Callable

from umi2robot.convert.job import ConvertOptions
from umi2robot.convert.executors import run_jobs
from umi2robot.dataset.shard import is_complete


@dataclass
class BatchResult:
    converted: list[dict] = field(default_factory=list)  # summaries (this run's and resumed ones)
    skipped: list[str] = field(default_factory=list)  # keys resumed from an earlier run
    failed: dict[str, str] = field(default_factory=dict)  # session path → reason
    info: dict | None = None  # the dataset's info.json, None when nothing could be assembled


def session_keys(sessions: list[Path]) -> list[str]:
    """Folder names, made unique (two sessions may share a folder name in different places)."""
    keys, seen = [], {}
    for s in sessions:
        name = "".join(c if c.isalnum() or c in "-_." else "_" for c in Path(s).resolve().name)
        seen[name] = seen.get(name, 0) + 1
        keys.append(name if seen[name] == 1 else f"{name}-{seen[name]}")
    return keys


def work_dir(out: Path) -> Path:
    return out.with_name(out.name + ".work")


def _prepare(work: Path, options: ConvertOptions) -> bool:
    """Make the work folder; True when earlier shards were made with other options (and are cleared)."""
    stamp = work / "options.json"
    wanted = json.dumps(options.fingerprint(), sort_keys=True)
    stale = stamp.exists() and stamp.read_text() != wanted
    if stale:
        shutil.rmtree(work)
    (work / "shards").mkdir(parents=True, exist_ok=True)
    (work / "failed").mkdir(exist_ok=True)
    stamp.write_text(wanted)
    return stale


def convert_batch(sessions: list[Path], out: Path, options: ConvertOptions, executor: str = "local", workers: int = 2,
                  address: str | None = None, on_event: Callable[[str, str, str], None] = lambda *a: None,
                  dataset_format: str = "v3") -> BatchResult:
    """on_event(key, kind, detail): kind is 'stage', 'done', 'failed' or 'skipped'."""
    from umi2robot.dataset import assemble, umi_features
    from umi2robot.embodiment import load_embodiment

    out = Path(out)
    work = work_dir(out)
    if _prepare(work, options):
        on_event("*", "restarted", "earlier shards were made with other options; starting afresh")
    keys = session_keys(sessions)
    result = BatchResult()
    todo = []
    for key, session in zip(keys, sessions):
        shard = work / "shards" / key
        if is_complete(shard) and (shard / "summary.json").exists():
            result.skipped.append(key)
            on_event(key, "skipped", "converted in an earlier run")
        else:
            todo.append((key, Path(session), shard))
    if executor == "local":  # share this machine's cores: a lone session's slam takes both cameras at once
        cores = os.cpu_count() or 1
        options = replace(options, slam_workers=max(1, min(2, cores // max(1, min(workers, len(todo) or 1)))))
    for key, session, shard, outcome in run_jobs(todo, options, executor, workers, address, on_event):
        failure = work / "failed" / f"{key}.json"
        if isinstance(outcome, dict):
            failure.unlink(missing_ok=True)
        else:
            result.failed[str(session)] = outcome
            failure.write_text(json.dumps({"session": str(session), "reason": outcome}))
    done = [work / "shards" / k for k in keys if is_complete(work / "shards" / k) and (work / "shards" / k / "summary.json").exists()]
    result.converted = [json.loads((d / "summary.json").read_text()) for d in done]
    with_episodes = [d for d, s in zip(done, result.converted) if s["episodes"] > 0]
    if with_episodes:
        features = umi_features(load_embodiment(options.robot))
        target = out if dataset_format == "v3" else out.with_name(f".{out.name}.v3")
        result.info = assemble(with_episodes, target, features,
                               extra_meta={"converted_by": "umi2robot convert", "options": options.fingerprint(),
                                           "sessions": result.converted, "failed": result.failed})
        if dataset_format == "v2.1":
            from umi2robot.dataset.v21 import export_v21

            result.info = export_v21(target, out)
            shutil.rmtree(target)
    return result
