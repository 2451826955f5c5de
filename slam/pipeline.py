"""The wrist videos (two, or one for a one-gripper recording) → metric TCP trajectories and apertures on one 30 Hz grid, plus a report.

1. Per camera (one process each), one pass over the video: KLT tracks and keyframes, finger tags
   (aperture), world-tag sightings (`slam.observe`).
2. One COLMAP map over both cameras' keyframes, and the session's mapping video's when it has one
   (`slam.mapping.build_map`); every frame of each camera is posed in it by PnP. A camera the
   joint map leaves out gets a map of its own. The mapping video's world-tag views count in step 3.
   Where the PnP residuals show a rolling shutter (or the calibration gives its readout), the
   tracks are moved to their frames' middle-row instants and step 2 runs again (`slam.shutter`).
3. World frame and metric scale for each map: the world tag's corners triangulated from every
   camera that saw it, and the IMU (visual-inertial alignment), reported against each other;
   without the tag, the IMU's gravity and scale at the first pose.
4. Each posed frame's TCP position sigma (`slam.uncertainty`); frames over the bound are
   `uncertain`. Frames posed far less precisely than the camera's typical one sit out the IMU fit
   (step 3) and the clock sync (step 5). Gaps of up to a second are bridged by the IMU.
5. The cameras' clocks are aligned (a given offset, else a tap both IMUs felt, refined by the
   hands' motion, else the motion alone) and both trajectories resampled (SE(3)) onto the session
   clock's grid, with tracking states.

Steps 2-4 are slam.locate's; this module runs the steps (`slam_session`, which returns a
`SlamResult`) and writes what they found (`write_slam`); `run_slam` does both on a folder.
"""

from __future__ import annotations

import json
import multiprocessing as mp
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from queue import Empty

import numpy as np

from slam.clocks import align_clocks
from slam.config import SlamConfig
from slam.events import gripper_events, imu_events
from slam.locate import CameraResult, locate_through_rolling_shutter
from slam.mapping import colmap_logging
from slam.observe import observe_camera
from umi2robot.geometry import matrix_to_pose7
from umi2robot.outputs import claim_output
from umi2robot.processes import exit_with_parent
from umi2robot.session import Session, load_session
from umi2robot.trajectory import (
    INTERPOLATED,
    LOST,
    SIDES,
    TRACKED,
    UNCERTAIN,
    BimanualTrajectory,
    HandTrack,
    common_grid,
    resample_poses,
)

__all__ = ["CameraResult", "SlamConfig", "SlamResult", "observe_all", "run_slam", "slam_session", "write_slam"]


def _observe_to_queue(root, side, config: SlamConfig, queue):
    exit_with_parent()
    session = load_session(root, check_video=False)
    try:
        queue.put((side, observe_camera(session, side, config.frontend, config.tag_refinements)))
    except Exception as e:  # a camera that crashes is reported, the other still finishes
        queue.put((side, f"processing failed: {type(e).__name__}: {e}"))


def observe_all(session: Session, sides: list[str], config: SlamConfig, workers: int) -> dict:
    """side → CameraObservations, or the reason (one sentence) it has none."""
    if workers <= 1:
        return {s: observe_camera(session, s, config.frontend, config.tag_refinements) for s in sides}
    ctx = mp.get_context("spawn")
    queue = ctx.Queue()
    jobs = [ctx.Process(target=_observe_to_queue, args=(str(session.root), s, config, queue)) for s in sides]
    for j in jobs:
        j.start()
    results = {}
    while len(results) < len(jobs):
        try:
            side, r = queue.get(timeout=1.0)
            results[side] = r
        except Empty:
            if not any(j.is_alive() for j in jobs) and queue.empty():
                break  # a worker died without reporting
    for j in jobs:
        j.join()
    return {s: results.get(s, "the worker process for this camera died") for s in sides}


def _states(t_valid: np.ndarray, grid: np.ndarray, fps: float, max_gap: int) -> np.ndarray:
    """Grid states from the valid sample times: tracked between consecutive valid frames,
    interpolated across short gaps, lost elsewhere."""
    states = np.full(len(grid), LOST, dtype=object)
    if len(t_valid) < 2:
        return states
    nxt = np.clip(np.searchsorted(t_valid, grid), 1, len(t_valid) - 1)  # a grid time on the first sample counts
    gap = t_valid[nxt] - t_valid[nxt - 1]
    states[gap <= 1.6 / fps] = TRACKED
    states[(gap > 1.6 / fps) & (gap <= max_gap / fps)] = INTERPOLATED
    states[(grid < t_valid[0]) | (grid > t_valid[-1])] = LOST
    return states


@dataclass
class SlamResult:
    """What slam measured for one session, before anything is written (`write_slam` writes it)."""

    trajectory: BimanualTrajectory  # both TCPs on the session clock's grid, with per-frame states and sigmas
    time_offset_s: dict[str, float]  # per camera: add to its own timestamps for session time
    T_world_cam: dict[str, np.ndarray]  # per camera, on the grid: (N, 4, 4), NaN where lost
    map_points: dict[str, np.ndarray | None]  # per camera: the sparse map it was posed in (world frame)
    report: dict  # what report.json holds

    @property
    def failures(self) -> dict[str, str]:
        return {s: g["failure"] for s, g in self.report["grippers"].items() if g["failure"]}


def run_slam(session_dir: str | Path, out: str | Path, config: SlamConfig = SlamConfig(), workers: int = 2,
             verbose: bool = False, overwrite: bool = False) -> SlamResult:
    """`slam_session` on a session folder, written into `out` (new, empty or an earlier slam output:
    umi2robot.outputs) by `write_slam`."""
    session = load_session(session_dir)
    out = claim_output(out, "slam", overwrite=overwrite)
    result = slam_session(session, config, workers, verbose)
    write_slam(result, out)
    return result


def slam_session(session: Session, config: SlamConfig = SlamConfig(), workers: int = 2, verbose: bool = False) -> SlamResult:
    """Both wrist cameras (or the one) → TCP trajectories and apertures on one grid. The same
    session and config give the same numbers."""
    start = time.perf_counter()
    colmap_logging(verbose)
    sides = [s for s in SIDES if s in session.cameras]
    streams = sides + (["mapping"] if session.mapping is not None else [])
    observations = observe_all(session, streams, config, workers)
    results, shutter_events = locate_through_rolling_shutter(session, observations, config)
    mapping = results.pop("mapping", None)
    offsets, sync, clock_events = align_clocks(session, results)
    session_times = {s: results[s].timestamps + offsets[s] for s in sides}
    grid = common_grid([session_times[s][0] for s in sides], [session_times[s][-1] for s in sides], config.fps)
    hands, cam_grids = {}, {}
    for s in sides:
        hands[s], cam_grids[s] = _hand_on_grid(results[s], session_times[s], grid,
                                               session.cameras[s].calibration.tcp_in_camera, config)
    report = {
        "session": session.id,
        "session_dir": str(session.root.resolve()),
        "grid": {"fps": config.fps, "frames": len(grid), "clock": f"{session.meta.annotation_clock} camera"},
        "time_offset_s": {s: offsets[s] for s in sides},
        "time_sync": sync,
        "grippers": {s: _gripper_report(results[s], hands[s], grid, session_times[s], config,
                                        clock_events[s] + shutter_events.get(s, [])) for s in sides},
        "mapping_video": None if mapping is None else _mapping_report(session, mapping),
        "config": json.loads(json.dumps(asdict(config))),
    }
    report["seconds"] = time.perf_counter() - start
    return SlamResult(BimanualTrajectory(grid, hands), {s: float(offsets[s]) for s in sides}, cam_grids,
                      {s: results[s].map_points for s in sides}, report)


def _hand_on_grid(r: CameraResult, session_times: np.ndarray, grid: np.ndarray, T_cam_tcp: np.ndarray,
                  config: SlamConfig) -> tuple[HandTrack, np.ndarray]:
    """One camera's poses, aperture and sigma resampled onto the grid, with each frame's state."""
    valid = np.isfinite(r.T_world_cam).all(axis=(1, 2))
    t_valid = session_times[valid]
    if valid.sum() >= 2:
        cam_grid, _ = resample_poses(t_valid, r.T_world_cam[valid], grid)
    else:
        cam_grid = np.full((len(grid), 4, 4), np.nan)
    states = _states(t_valid, grid, config.fps, config.max_gap)
    if r.bridged is not None and r.bridged.any():  # the IMU's poses are interpolations, good as they may be
        states[(states != LOST) & (np.interp(grid, session_times, r.bridged.astype(float)) > 0)] = INTERPOLATED
    cam_grid[states == LOST] = np.nan
    aperture = np.interp(grid, session_times, np.nan_to_num(r.aperture.aperture, nan=0.0))
    confidence = np.interp(grid, session_times, r.aperture.confidence)
    if not r.aperture.measured.any():
        aperture[:] = np.nan
    sigma = np.full(len(grid), np.nan)
    known = valid & np.isfinite(r.position_sigma) if r.position_sigma is not None else np.zeros(len(valid), bool)
    if known.sum() >= 2:
        sigma = np.interp(grid, session_times[known], r.position_sigma[known])
    states[(states == TRACKED) & ~(sigma <= config.max_tracked_sigma)] = UNCERTAIN
    # a weak stretch's edges are where its error ramps up, before its sigma does
    near = np.convolve((states == UNCERTAIN).astype(float), np.ones(2 * config.uncertain_margin + 1), "same") > 0
    states[(states == TRACKED) & near] = UNCERTAIN
    return HandTrack(cam_grid @ T_cam_tcp, aperture, states, confidence, sigma), cam_grid


def _gripper_report(r: CameraResult, hand: HandTrack, grid: np.ndarray, session_times: np.ndarray, config: SlamConfig,
                    more_events: list[str]) -> dict:
    posed = np.isfinite(r.T_world_cam).all(axis=(1, 2))
    counts = {state: int((hand.state == state).sum()) for state in (TRACKED, UNCERTAIN, INTERPOLATED, LOST)}
    events = gripper_events(grid, hand.state, session_times, r.inliers, r.world_seen, r.aperture.measured,
                            hand.position_sigma, config.max_tracked_sigma) + imu_events(r.stats) + r.events + more_events
    return {"failure": r.failure, "frames_posed": int(posed.sum()), "video_frames": int(len(r.timestamps)),
            "grid_states": counts, "posed_fraction": float(posed.mean()), **r.stats, "events": events}


def _mapping_report(session: Session, mapping: CameraResult) -> dict:
    return {"video": str(session.mapping.video), "recorded_with": f"{session.mapping.side} camera",
            "used": mapping.failure is None, "failure": mapping.failure,
            **{k: mapping.stats[k] for k in ("frames", "keyframes", "world_tag_frames", "keyframes_in_map", "map")
               if k in mapping.stats}}


def write_slam(result: SlamResult, out: Path) -> None:
    """<side>.tum (and .tracked.tum), grippers.csv, <side>_frames.csv, <side>_map_points.csv and
    report.json into `out`, a folder the caller has claimed."""
    trajectory = result.trajectory
    trajectory.save(out)
    for s, hand in trajectory.hands.items():
        cam = result.T_world_cam[s]
        cam7 = matrix_to_pose7(np.where(np.isfinite(cam), cam, np.eye(4)))
        rows = np.column_stack([trajectory.t, hand.aperture, hand.aperture_confidence, cam7])
        header = "timestamp,state,aperture,aperture_confidence,cam_tx,cam_ty,cam_tz,cam_qx,cam_qy,cam_qz,cam_qw"
        with open(out / f"{s}_frames.csv", "w") as f:
            f.write(header + "\n")
            for row, state in zip(rows, hand.state):
                f.write(f"{row[0]:.6f},{state}," + ",".join(f"{v:.6f}" for v in row[1:]) + "\n")
        if result.map_points[s] is not None:
            np.savetxt(out / f"{s}_map_points.csv", result.map_points[s], delimiter=",", header="x,y,z", comments="",
                       fmt="%.5f")
    (out / "report.json").write_text(json.dumps(result.report, indent=1, default=float))
