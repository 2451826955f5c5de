"""Many sessions → one dataset, without ever losing finished work or mixing up whose it is.

    OUT.work/lock                one writer at a time (the owner's pid and host; released by the kernel on exit)
    OUT.work/shards/<key>/       one complete shard per converted session (renamed in when done),
                                 with identity.json: the files, settings and versions it was made from
    OUT.work/failed/<key>.json   why a session failed (retried on the next run)
    OUT/                         the assembled dataset, swapped in atomically at the end

Re-running the same command reuses a session's shard only when its identity is unchanged (else the
session is converted again and the reason said), so a killed run resumes, and the dataset is
assembled from the shards in the order the sessions were given: a resumed run and an
uninterrupted one write the same dataset. OUT and OUT.work must be new, empty or the toolkit's.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Callable

from umi2robot.convert.executors import run_jobs
from umi2robot.convert.identity import pipeline_identity, shard_identity, stale_reason
from umi2robot.convert.job import IDENTITY_FILE
from umi2robot.dataset import assemble, umi_features
from umi2robot.dataset.shard import is_complete
from umi2robot.dataset.v21 import export_v21
from umi2robot.embodiment import load_embodiment
from umi2robot.outputs import check_output, claim_output, remove_own, writer_lock
from umi2robot.pipeline import PipelineConfig, RunSettings
from umi2robot.session import read_session_meta, session_sides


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


def _earlier_identity(shard: Path) -> dict | None:
    try:
        return json.loads((shard / IDENTITY_FILE).read_text())
    except (OSError, ValueError):
        return None


def refused_sessions(sessions: list[Path]) -> dict[int, str]:
    """index → why that session is refused before any work: its session_id was already used by an
    earlier one, or it recorded other grippers than the first session (one dataset has one set of
    camera and hand features: convert one-gripper and bimanual sessions into separate datasets)."""
    first: dict[str, Path] = {}
    grippers: tuple[tuple[str, ...], Path] | None = None
    refused = {}
    for i, s in enumerate(sessions):
        meta = read_session_meta(s)
        if meta is None:
            continue  # unreadable: the job says why
        sid, sides = meta.session_id, session_sides(meta)
        grippers = grippers or (sides, Path(s))
        if sid in first:
            refused[i] = (f"{s}: session_id {sid!r} is also the id of {first[sid]}; ids must be unique in a batch "
                          "(each names its episodes and its report)")
        elif sides != grippers[0]:
            refused[i] = (f"{s}: records the {' and '.join(sides)} gripper(s) but {grippers[1]} the "
                          f"{' and '.join(grippers[0])}; one dataset holds one set of grippers, so convert these "
                          "into another dataset")
        else:
            first[sid] = Path(s)
    return refused


def convert_batch(sessions: list[Path], out: Path, config: PipelineConfig, executor: str = "local", workers: int = 2,
                  address: str | None = None, on_event: Callable[[str, str, str], None] = lambda *a: None,
                  run: RunSettings = RunSettings()) -> BatchResult:
    """on_event(key, kind, detail): kind is 'stage', 'done', 'failed', 'skipped' or 'changed' (converted
    again, detail says why). Raises OutputError when OUT or OUT.work is not the toolkit's to write,
    or another run holds the lock."""
    out = Path(out)
    check_output(out, "convert")
    work = claim_output(work_dir(out), "convert-work")
    with writer_lock(work, f"umi2robot convert --out {out}"):
        (work / "shards").mkdir(exist_ok=True)
        (work / "failed").mkdir(exist_ok=True)
        result = BatchResult()
        keys = session_keys(sessions)
        todo, identities = _plan(sessions, keys, work, config, result, on_event)
        if executor == "local":  # share this machine's cores: a lone session's slam takes both cameras at once
            cores = os.cpu_count() or 1
            run = replace(run, slam_workers=max(1, min(2, cores // max(1, min(workers, len(todo) or 1)))))
        for key, session, shard, outcome in run_jobs(todo, config, run, executor, workers, address, on_event):
            failure = work / "failed" / f"{key}.json"
            if isinstance(outcome, dict):
                failure.unlink(missing_ok=True)
            else:
                result.failed[str(session)] = outcome
                failure.write_text(json.dumps({"session": str(session), "reason": outcome}))
        # A shard counts only when it is this batch's work: complete and made from what was asked for
        # (a session that changed and then failed leaves its old shard out of the dataset).
        done = [work / "shards" / k for k in keys if k in identities and is_complete(work / "shards" / k)
                and stale_reason(_earlier_identity(work / "shards" / k), identities[k]) is None]
        result.converted = [json.loads((d / "summary.json").read_text()) for d in done]
        _write_dataset([d for d, s in zip(done, result.converted) if s["episodes"] > 0], out, work, config, result)
    return result


def _plan(sessions, keys, work: Path, config: PipelineConfig, result: BatchResult, on_event):
    """The jobs to run, (key, session, shard, identity) each, and every session's identity by key."""
    refused = refused_sessions(sessions)
    pipeline = pipeline_identity(config)
    todo, identities = [], {}
    for i, (key, session) in enumerate(zip(keys, sessions)):
        shard = work / "shards" / key
        if i in refused:
            result.failed[str(session)] = refused[i]
            on_event(key, "failed", refused[i])
            continue
        identity = identities[key] = shard_identity(session, config, pipeline)
        if is_complete(shard):
            why = stale_reason(_earlier_identity(shard), identity)
            if why is None:
                result.skipped.append(key)
                on_event(key, "skipped", "converted in an earlier run")
                continue
            on_event(key, "changed", why)
        todo.append((key, Path(session), shard, identity))
    return todo, identities


def _write_dataset(shards: list[Path], out: Path, work: Path, config: PipelineConfig, result: BatchResult,
                   cameras: bool = True) -> None:
    if not shards:
        return
    dataset_format = config.dataset.format
    features = umi_features(load_embodiment(config.robot), tuple(result.converted[0].get("grippers", ("left", "right"))),
                            cameras)
    target = out if dataset_format == "v3" else work / "v3"
    result.info = assemble(shards, target, features, kind="convert" if dataset_format == "v3" else "convert-v3",
                           extra_meta={"converted_by": "umi2robot convert", "settings": config.shard_settings(),
                                       "sessions": result.converted, "failed": result.failed})
    if dataset_format == "v2.1":
        result.info = export_v21(target, out)
        remove_own(target)
