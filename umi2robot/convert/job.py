"""One session → one dataset shard: validate, slam (or ground truth), retarget, cut, write.

Runs in a worker process (local pool or a Ray task); reports its stage through `on_stage` and
returns a small summary. Any failure raises `SessionFailed` with one sentence.
"""

from __future__ import annotations

import json
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Callable, Iterator

import numpy as np

from umi2robot.trajectory import INTERPOLATED

STAGES = ("validate", "slam", "retarget", "write")
IDENTITY_FILE = "identity.json"  # in a shard: what it was made from


class SessionFailed(RuntimeError):
    pass


@dataclass(frozen=True)
class ConvertOptions:
    robot: str = "x2w"
    from_ground_truth: bool = False
    codec: str = "av1"
    resolution: int = 0  # 0: keep the session's resolution
    min_frames: int = 24
    default_task: str = "bimanual manipulation"
    table_height: float = 0.75
    self_collisions: bool = True
    slam_workers: int = 2  # processes for one session's slam (its two cameras); not part of the result
    verbose: bool = False  # COLMAP's log lines; not part of the result

    def fingerprint(self) -> dict:
        """What decides the dataset's contents (how many processes ran it, or what they printed, does not)."""
        return {k: v for k, v in asdict(self).items() if k not in ("slam_workers", "verbose")}


def retarget_config(options: ConvertOptions):
    from retarget.pipeline import RetargetConfig

    return RetargetConfig.from_settings(options.self_collisions, options.table_height)


class FramePicker:
    """One sequential decode of a camera's video: the frame nearest each requested session time."""

    def __init__(self, video: Path, session_times: np.ndarray):
        from umi2robot.video import read_frames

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


def _trajectory(session, session_dir: Path, work: Path, options: ConvertOptions):
    """(trajectory, per-camera offset to the session clock, slam report or None)."""
    import yaml

    from umi2robot.trajectory import from_ground_truth, load_trajectory

    if options.from_ground_truth:
        truth_dir = session_dir / "ground_truth"
        if not (truth_dir / "truth.yaml").exists():
            raise SessionFailed(f"{session_dir}: --from-ground-truth needs a synthetic session's ground_truth/ folder")
        truth = yaml.safe_load((truth_dir / "truth.yaml").read_text())
        offsets = {s: -float(o["camera_minus_session"]) for s, o in truth["clock_offsets"].items()}
        return from_ground_truth(truth_dir), offsets, None
    from slam.pipeline import run_slam

    report = run_slam(session_dir, work / "slam", workers=options.slam_workers, verbose=options.verbose)
    failed = {s: g["failure"] for s, g in report["grippers"].items() if g["failure"]}
    if failed:
        raise SessionFailed("slam failed: " + "; ".join(f"{s}: {why}" for s, why in failed.items()))
    return load_trajectory(work / "slam"), {s: float(v) for s, v in report["time_offset_s"].items()}, report


def convert_session(session_dir: str | Path, shard_dir: str | Path, options: ConvertOptions,
                    on_stage: Callable[[str], None] = lambda stage: None, identity: dict | None = None) -> dict:
    """`identity` (umi2robot.convert.identity) is stored in the shard: a later run reuses the shard
    only for the same files, settings and versions."""
    from retarget.pipeline import Retargeter
    from umi2robot.embodiment import load_embodiment
    from umi2robot.session import SessionError, load_session

    session_dir, shard_dir = Path(session_dir), Path(shard_dir)
    timing = {}
    start = time.perf_counter()
    on_stage("validate")
    try:
        session = load_session(session_dir)
    except SessionError as e:
        raise SessionFailed(str(e)) from None
    timing["validate"] = time.perf_counter() - start
    work = shard_dir.with_name(shard_dir.name + ".work")
    on_stage("slam")
    t0 = time.perf_counter()
    trajectory, offsets, slam_report = _trajectory(session, session_dir, work, options)
    timing["ground_truth" if options.from_ground_truth else "slam"] = time.perf_counter() - t0
    if len(trajectory) < 2:
        raise SessionFailed(f"{session_dir}: the trajectory has {len(trajectory)} frame(s)")
    on_stage("retarget")
    t0 = time.perf_counter()
    embodiment = load_embodiment(options.robot)
    result = Retargeter(embodiment, retarget_config(options)).run(trajectory)
    timing["retarget"] = time.perf_counter() - t0
    on_stage("write")
    pickers = {s: FramePicker(session.cameras[s].video, session.cameras[s].timestamps + offsets[s])
               for s in trajectory.sides}
    summary = write_shard(shard_dir, trajectory, result, session.annotations.items, session.annotations.steps,
                          lambda side, times: pickers[side].frames(times), options, session.id, str(session_dir),
                          timing, start, {"slam": slam_report,
                                          "trajectory_source": "ground truth" if options.from_ground_truth else "slam"},
                          identity)
    return summary


def write_shard(shard_dir: Path, trajectory, result, items, steps, frames, options: ConvertOptions, session_id: str,
                source: str, timing: dict, start: float, report_extra: dict, identity: dict | None = None) -> dict:
    """Cut a retargeted trajectory into episodes (annotated items, split at lost and infeasible
    stretches) and write them as one shard. frames(side, times) yields that wrist camera's images at
    the given session times, in order (None: a source without images). Returns the shard's summary."""
    from umi2robot.dataset import ShardWriter, umi_features
    from umi2robot.dataset.features import ACTION_MASK, STATE_MASK
    from umi2robot.episodes import cut_episodes, step_labels
    from umi2robot.geometry import continuous_pose7

    t0 = time.perf_counter()
    usable = result.valid & result.feasible
    cuts, dropped = cut_episodes(trajectory.t, usable, items, options.default_task, options.min_frames)
    labels = np.array(step_labels(trajectory.t, steps), dtype=object)
    sides = trajectory.sides
    features = umi_features(result.embodiment, sides, cameras=frames is not None)
    writer = ShardWriter(shard_dir, features, codec=options.codec, resolution=options.resolution or None)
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
