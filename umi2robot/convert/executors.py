"""Where session jobs run: a local process pool (default) or a Ray cluster, same results either way.

Both yield (key, session, shard, outcome) as jobs finish; outcome is the job's summary dict or the
failure reason. A job's shard is committed by the job itself (atomic rename), so a run killed
at any point keeps every session that had finished. Local workers end themselves when the
process that started them dies (kill -9 included), so no orphan goes on writing shards.
"""

from __future__ import annotations

import multiprocessing as mp
import sys
import traceback
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from pathlib import Path
from queue import Empty

from umi2robot.convert.job import SessionFailed, convert_session
from umi2robot.pipeline import PipelineConfig, RunSettings
from umi2robot.processes import exit_with_parent

_events = None  # a local worker's queue of stage events back to the parent


def _local_worker(events) -> None:
    global _events
    _events = events
    exit_with_parent()


def run_one(key: str, session: str, shard: str, config: PipelineConfig, run: RunSettings,
            identity: dict | None = None) -> dict | str:
    """The job as every executor runs it: a summary on success, one sentence on failure."""
    def on_stage(stage: str) -> None:
        if _events is not None:
            _events.put((key, "stage", stage))

    try:
        return convert_session(session, shard, config, run, on_stage, identity)
    except SessionFailed as e:
        return str(e)
    except Exception as e:  # a bug or a broken file: the batch goes on, the reason is kept
        last = traceback.extract_tb(e.__traceback__)[-1]
        return f"{type(e).__name__}: {e} (at {Path(last.filename).name}:{last.lineno})"


def run_jobs(todo, config: PipelineConfig, run: RunSettings, executor: str, workers: int, address: str | None, on_event):
    if not todo:
        return
    if executor == "local":
        yield from _local(todo, config, run, workers, on_event)
    elif executor == "ray":
        yield from _ray(todo, config, run, workers, address, on_event)
    else:
        raise ValueError(f"unknown executor {executor!r}; use local or ray")


def _drain(events, on_event) -> None:
    while True:
        try:
            on_event(*events.get_nowait())
        except Empty:
            return


def _local(todo, config, run, workers, on_event):
    context = mp.get_context("spawn")  # fork hangs OpenCV's thread pool
    # A fresh process per session: results then do not depend on what ran before in the same
    # worker (cached reach maps, allocator state changed the last bits), so resumed = uninterrupted.
    fresh = {"max_tasks_per_child": 1} if sys.version_info >= (3, 11) else {}
    events = context.Queue()
    with ProcessPoolExecutor(max(1, workers), mp_context=context, initializer=_local_worker, initargs=(events,),
                             **fresh) as pool:
        futures = {pool.submit(run_one, key, str(s), str(shard), config, run, identity): (key, s, shard)
                   for key, s, shard, identity in todo}
        pending = set(futures)
        while pending:
            finished = {f for f in pending if f.done()}
            _drain(events, on_event)
            for f in finished:
                key, session, shard = futures[f]
                try:
                    outcome = f.result()
                except Exception as e:  # the worker process itself died
                    outcome = f"the worker process died ({type(e).__name__}: {e})"
                on_event(key, "done" if isinstance(outcome, dict) else "failed",
                         "" if isinstance(outcome, dict) else outcome)
                yield key, session, shard, outcome
            pending -= finished
            if pending:
                _wait(pending)


def _wait(pending, seconds: float = 0.2) -> None:
    wait(pending, timeout=seconds, return_when=FIRST_COMPLETED)


def _ray(todo, config, run, workers, address, on_event):
    try:
        import ray
    except ImportError:
        raise RuntimeError("the ray executor needs Ray: pip install 'umi2robot[ray]'") from None
    started_here = not ray.is_initialized()
    if started_here:
        if address:
            ray.init(address=address, log_to_driver=False)
        else:
            ray.init(num_cpus=max(1, workers), include_dashboard=False, log_to_driver=False)
    try:
        remote = ray.remote(num_cpus=1, max_retries=0, max_calls=1)(run_one)  # fresh worker, as locally
        refs = {remote.remote(key, str(s), str(shard), config, run, identity): (key, s, shard)
                for key, s, shard, identity in todo}
        for key, *_ in todo:
            on_event(key, "stage", "queued on ray")
        pending = list(refs)
        while pending:
            ready, pending = ray.wait(pending, num_returns=1)
            key, session, shard = refs[ready[0]]
            try:
                outcome = ray.get(ready[0])
            except Exception as e:  # the task's worker died
                outcome = f"the ray task failed ({type(e).__name__}: {e})"
            on_event(key, "done" if isinstance(outcome, dict) else "failed", "" if isinstance(outcome, dict) else outcome)
            yield key, session, shard, outcome
    finally:
        if started_here:
            ray.shutdown()
