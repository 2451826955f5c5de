"""One session → one dataset shard: validate, then umi2robot.pipeline.process_session (slam or
ground truth, retarget), then cut into episodes and write.

Runs in a worker process (local pool or a Ray task); reports its stage through `on_stage` and
returns a small summary. Any failure raises `SessionFailed` with one sentence.
"""

from __future__ import annotations

import json
import time
from dataclasses import asdict
from pathlib import Path
from typing import Callable, Iterator

import numpy as np

from umi2robot.dataset import ShardWriter, umi_features
from umi2robot.dataset.features import ACTION_MASK, STATE_MASK
from umi2robot.episodes import cut_episodes, step_labels
from umi2robot.geometry import continuous_pose7
from umi2robot.pipeline import PipelineConfig, RunSettings, SessionFailed, process_session
from umi2robot.session import Annotations, SessionError, load_session
from umi2robot.trajectory import INTERPOLATED, UNCERTAIN
from umi2robot.video import read_frames

__all__ = ["STAGES", "SessionFailed", "convert_session", "write_shard"]

STAGES = ("validate", "slam", "retarget", "write")
IDENTITY_FILE = "identity.json"  # in a shard: what it was made from


class FramePicker:
    """One sequential decode of a camera's video: the frame nearest each requested session time."""

    def __init__(self, video: Path, session_times: np.ndarray):
        self._frames = read_frames(video)
        self._times = session_times
        self._index, self._frame = -1, None

    def frames(self, times: np.ndarray) -> Iterator[np.ndarray]:
        for t in times:
            k = int(np.clip(np.searchsorted(self._times, t), 1, len(self._times) - 1))
            k -= int(t - self._times[k - 1] < self._times[k] - t)
            if k < self._index:
                raise SessionFailed("episode frames were requested out of time order")
            while self._index < k:
                self._frame = next(self._frames)
                self._index += 1
            yield self._frame


def convert_session(session_dir: str | Path, shard_dir: str | Path, config: PipelineConfig,
                    run: RunSettings = RunSettings(), on_stage: Callable[[str], None] = lambda stage: None,
                    identity: dict | None = None) -> dict:
    """`identity` (umi2robot.convert.identity) is stored in the shard: a later run reuses the shard
    only for the same files, settings and versions."""
    session_dir, shard_dir = Path(session_dir), Path(shard_dir)
    timing = {}
    start = time.perf_counter()
    on_stage("validate")
    try:
        session = load_session(session_dir)
    except SessionError as e:
        raise SessionFailed(str(e)) from None
    timing["validate"] = time.perf_counter() - start
    result = process_session(session, config, run, on_stage, timing)
    on_stage("write")
    trajectory = result.trajectory
    pickers = {s: FramePicker(session.cameras[s].video, session.cameras[s].timestamps + result.time_offset_s[s])
               for s in trajectory.sides}
    slam_report = None if result.slam is None else result.slam.report
    return write_shard(shard_dir, trajectory, result.retargeted, session.annotations,
                       lambda side, times: pickers[side].frames(times), config, session.id, str(session_dir),
                       timing, start, {"slam": slam_report, "trajectory_source": config.trajectory.replace("_", " ")},
                       identity)


def write_shard(shard_dir: Path, trajectory, result, annotations: Annotations | None, frames, config: PipelineConfig,
                session_id: str, source: str, timing: dict, start: float, report_extra: dict,
                identity: dict | None = None) -> dict:
    """Cut a retargeted trajectory into episodes (annotated items, or the whole trajectory under the
    default task when `annotations` is None; split at lost and infeasible stretches) and write them
    as one shard. frames(side, times) yields that wrist camera's images at the given session times,
    in order (None: a source without images). Returns the shard's summary."""
    t0 = time.perf_counter()
    usable = result.valid & result.feasible
    items, steps = (annotations.items, annotations.steps) if annotations is not None else ([], [])
    cuts, dropped = cut_episodes(trajectory.t, usable, items, config.episodes.default_task, config.episodes.min_frames)
    labels = np.array(step_labels(trajectory.t, steps), dtype=object)
    sides = trajectory.sides
    features = umi_features(result.embodiment, sides, cameras=frames is not None)
    writer = ShardWriter(shard_dir, features, codec=config.video.codec, resolution=config.video.resolution or None)
    ep = result.episode
    try:
        for cut in cuts:
            k = slice(cut.start, cut.end)
            n = len(cut)
            columns = {"action": ep.action[k], "observation.state": ep.state[k],
                       ACTION_MASK: np.tile(ep.action_mask, (n, 1)), STATE_MASK: np.tile(ep.state_mask, (n, 1)),
                       "annotation.step": labels[k], "source": ["umi"] * n,
                       "retarget.base_pose": continuous_pose7(result.T_world_base[k])}
            for s in sides:
                hand = trajectory.hands[s]
                aperture = np.interp(np.arange(len(hand.aperture)), np.flatnonzero(np.isfinite(hand.aperture)),
                                     hand.aperture[np.isfinite(hand.aperture)]) if np.isfinite(hand.aperture).any() \
                    else np.zeros(len(hand.aperture))
                columns[f"umi.{s}.tcp_pose"] = continuous_pose7(hand.T_world_tcp[k])
                columns[f"umi.{s}.aperture"] = aperture[k]
                columns[f"umi.{s}.aperture_confidence"] = hand.aperture_confidence[k]
                columns[f"umi.{s}.interpolated"] = hand.state[k] == INTERPOLATED
                columns[f"umi.{s}.uncertain"] = hand.state[k] == UNCERTAIN
            videos = {f"observation.images.{s}_wrist": frames(s, trajectory.t[k]) for s in sides} if frames else {}
            writer.add_episode(cut.task, columns, videos,
                               extra={"session": session_id, "source": "umi", "session_start_s": float(trajectory.t[cut.start]),
                                      "session_end_s": float(trajectory.t[cut.end - 1])})
        timing["write"] = time.perf_counter() - t0
        timing["total"] = time.perf_counter() - start
        summary = {"session": session_id, "path": source, "grippers": list(sides), "frames": int(len(trajectory)),
                   "seconds": float(trajectory.t[-1] - trajectory.t[0]), "episodes": len(cuts),
                   "episode_frames": int(sum(len(c) for c in cuts)), "dropped": [asdict(d) for d in dropped],
                   "feasible_fraction": result.report["feasible_fraction"], "valid_fraction": float(result.valid.mean()),
                   "reach_rate_both": result.report["reach_rate_both"], "timing_s": timing}
        report = {**summary, "episodes": [asdict(c) for c in cuts], "retarget": result.report, **report_extra}
        writer.add_file(f"reports/{_safe(session_id)}.json", json.dumps(report, indent=1, default=float))
        writer.add_file("summary.json", json.dumps(summary, default=float))
        if identity is not None:
            writer.add_file(IDENTITY_FILE, json.dumps(identity, sort_keys=True))
        writer.close()
    except BaseException:
        writer.abort()
        raise
    return summary


def _safe(name: str) -> str:
    return "".join(c if c.isalnum() or c in "-_." else "_" for c in name)
