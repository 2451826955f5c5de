"""Both wrist videos → metric TCP trajectories and apertures on one 30 Hz grid, plus a report.

Per camera (one process each): KLT tracks and keyframes, a COLMAP keyframe map, every frame
posed by PnP, the world tag's corners triangulated in the map for scale and the world frame, the
finger tags for the aperture. Then the two cameras' clocks are aligned and both trajectories are
resampled (SE(3)) onto the session clock's grid, with tracking states.
"""

from __future__ import annotations

import json
import multiprocessing as mp
from queue import Empty
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from slam.aperture import ApertureTrack, aperture_track
from slam.frontend import FrontendConfig, KLTFrontend
from slam.inertial import align_imu
from slam.mapping import MappingConfig, build_map, localise
from slam.sync import clock_offset
from slam.tags import detect_tags, make_detector, refine_tag_pose
from slam.world import align_to_tag
from umi2robot.fisheye import Fisheye
from umi2robot.geometry import apply_similarity, matrix_to_pose7, pose7_to_matrix
from umi2robot.session import Session, load_session
from umi2robot.trajectory import INTERPOLATED, LOST, SIDES, TRACKED, BimanualTrajectory, HandTrack, common_grid, resample_poses


@dataclass(frozen=True)
class SlamConfig:
    frontend: FrontendConfig = field(default_factory=FrontendConfig)
    mapping: MappingConfig = field(default_factory=MappingConfig)
    tag_refinements: int = 80  # world-tag detections refined on their edges (spread over the video)
    max_gap: int = 10  # frames: longer gaps in tracking are lost, shorter ones interpolated
    max_speed: float = 4.0  # m/s: a pose implying more than this is rejected as a bad localisation
    fps: float = 30.0


@dataclass
class CameraResult:
    side: str
    timestamps: np.ndarray  # own clock
    T_world_cam: np.ndarray  # (N, 4, 4), NaN where not posed
    aperture: ApertureTrack
    failure: str | None = None
    stats: dict = field(default_factory=dict)
    map_points: np.ndarray | None = None  # (M, 3) sparse map points in the world frame, for viewing


def _camera(stream) -> Fisheye:
    c = stream.calibration
    return Fisheye(c.width, c.height, tuple(c.params))


def process_camera(session: Session, side: str, config: SlamConfig = SlamConfig()) -> CameraResult:
    """Everything one camera can tell alone: its metric trajectory in the tag frame and its aperture."""
    import cv2

    from umi2robot.video import read_frames

    cv2.setNumThreads(1)
    stream = session.cameras[side]
    calib, camera = stream.calibration, _camera(stream)
    world = session.calibration.world_tag
    tags_wanted = {i: calib.finger_tags.size for i in calib.finger_tags.ids}
    if world is not None:
        tags_wanted[world.id] = world.size
    frontend = KLTFrontend(stream.mask(), config.frontend)
    detector = make_detector(calib.finger_tags.dictionary)
    fingers, world_obs = [], {}
    timings = {}
    start = time.perf_counter()
    for k, gray in enumerate(read_frames(stream.video, gray=True)):
        frontend.process(gray)
        seen = {o.id: o for o in detect_tags(gray, camera, tags_wanted, detector)}
        fingers.append(seen)
        if world is not None and world.id in seen:
            world_obs[k] = seen[world.id]
    n = len(fingers)
    timings["frontend_s"] = time.perf_counter() - start
    aperture = aperture_track(fingers, calib.finger_tags, calib.finger_tag_spacing_closed)
    stats = {"frames": n, "keyframes": len(frontend.tracks.keyframes), "world_tag_frames": len(world_obs),
             "aperture_detection_rate": float(aperture.measured.mean()) if n else 0.0, "timings": timings}
    nan_poses = np.full((n, 4, 4), np.nan)
    if n != len(stream.timestamps):
        return CameraResult(side, stream.timestamps, nan_poses, aperture,
                            f"the video decodes to {n} frames but its timestamps list {len(stream.timestamps)}", stats)
    start = time.perf_counter()
    reconstruction, image_ids = build_map(frontend.tracks, calib, config.mapping)
    timings["mapping_s"] = time.perf_counter() - start
    if reconstruction is None or reconstruction.num_reg_images() < 3:
        return CameraResult(side, stream.timestamps, nan_poses, aperture,
                            "the keyframe map could not be built (too little texture or parallax to track)", stats)
    start = time.perf_counter()
    located = localise(frontend.tracks, calib, reconstruction, image_ids, config.mapping)
    timings["localise_s"] = time.perf_counter() - start
    stats.update({"map_keyframes": located.map_images, "map_points": int(len(located.points3d)),
                  "reprojection_error_px": located.reprojection_error})
    # Refine an even spread of the world-tag detections on their edges, then align the map to them.
    start = time.perf_counter()
    detections = {}
    chosen = sorted(world_obs)[:: max(1, len(world_obs) // max(1, config.tag_refinements))]
    grays = {}
    if chosen:
        wanted = set(chosen)
        for k, gray in enumerate(read_frames(stream.video, gray=True)):
            if k in wanted:
                grays[k] = gray
            if k > chosen[-1]:
                break
    for k in chosen:
        detections[k] = refine_tag_pose(grays[k], world_obs[k], camera, world.size).corners
    alignment = align_to_tag(located.T_map_cam, detections, camera, world.size) if world is not None else None
    inertial = None
    if stream.imu is not None:
        inertial = align_imu(stream.timestamps, located.T_map_cam, stream.imu, pose7_to_matrix(np.array(calib.T_cam_imu)))
    if inertial is not None:
        stats.update({"imu_scale_uncertainty": inertial.scale_uncertainty, "imu_accel_bias": inertial.accel_bias.tolist()})
        if alignment is not None:
            stats["scale_agreement_imu_vs_tag"] = inertial.scale / alignment.scale - 1
            g_world = alignment.R @ inertial.gravity_map
            stats["gravity_vs_tag_normal_deg"] = float(np.degrees(np.arccos(np.clip(-g_world[2] / 9.81, -1, 1))))
    timings["world_s"] = time.perf_counter() - start
    if alignment is None:
        why = ("the session has no world tag" if world is None else
               f"the world tag was seen in only {len(world_obs)} frames")
        imu = (f"the IMU gives metric scale (±{100 * inertial.scale_uncertainty:.2f} %) and gravity, but without the "
               "tag or a joint two-camera map (not implemented yet) the grippers share no world frame"
               if inertial is not None else "and without an IMU track the trajectory has no metric scale")
        return CameraResult(side, stream.timestamps, nan_poses, aperture, f"{why}: {imu}", stats)
    T_world_cam = apply_similarity(alignment.scale, alignment.R, alignment.t, located.T_map_cam)
    posed = np.isfinite(T_world_cam).all(axis=(1, 2))
    # Reject localisations that jump: a pose implying an impossible speed is wrong, not fast.
    centres = T_world_cam[:, :3, 3]
    t = stream.timestamps
    for k in range(1, n - 1):
        if posed[k] and posed[k - 1] and posed[k + 1]:
            v_in = np.linalg.norm(centres[k] - centres[k - 1]) / (t[k] - t[k - 1])
            v_out = np.linalg.norm(centres[k + 1] - centres[k]) / (t[k + 1] - t[k])
            if min(v_in, v_out) > config.max_speed:
                posed[k] = False
    T_world_cam[~posed] = np.nan
    stats.update({"frames_posed": int(posed.sum()),
                  "scale_source": "world tag" + (" (IMU agreement in scale_agreement_imu_vs_tag)" if inertial else ""),
                  "scale_uncertainty": alignment.scale_uncertainty, "world_tag_views": alignment.views,
                  "world_tag_corner_residual_mm": alignment.corner_residual * 1000})
    points = alignment.scale * np.asarray(located.points3d, float).reshape(-1, 3) @ alignment.R.T + alignment.t
    return CameraResult(side, stream.timestamps, T_world_cam, aperture, None, stats, points.astype(np.float32))


def _failed(session: Session, side: str, why: str) -> CameraResult:
    n = len(session.cameras[side].timestamps)
    return CameraResult(side, session.cameras[side].timestamps, np.full((n, 4, 4), np.nan),
                        ApertureTrack(np.full(n, np.nan), np.zeros(n, bool), np.zeros(n)), why)


def _process_to_queue(root, side, config, queue):
    session = load_session(root, check_video=False)
    try:
        queue.put(process_camera(session, side, config))
    except Exception as e:  # a camera that crashes is reported, the other still finishes
        queue.put(_failed(session, side, f"processing failed: {type(e).__name__}: {e}"))


def _states(t_valid: np.ndarray, grid: np.ndarray, fps: float, max_gap: int) -> np.ndarray:
    """Grid states from the valid sample times: tracked between consecutive valid frames,
    interpolated across short gaps, lost elsewhere."""
    states = np.full(len(grid), LOST, dtype=object)
    if len(t_valid) < 2:
        return states
    nxt = np.searchsorted(t_valid, grid)
    ok = (nxt > 0) & (nxt < len(t_valid))
    gap = np.full(len(grid), np.inf)
    gap[ok] = t_valid[nxt[ok]] - t_valid[nxt[ok] - 1]
    states[gap <= 1.6 / fps] = TRACKED
    states[(gap > 1.6 / fps) & (gap <= max_gap / fps)] = INTERPOLATED
    states[(grid < t_valid[0]) | (grid > t_valid[-1])] = LOST
    return states


def run_slam(session_dir: str | Path, out: str | Path, config: SlamConfig = SlamConfig(), workers: int = 2) -> dict:
    """Process a session; writes left.tum, right.tum, grippers.csv, <side>_frames.csv and report.json."""
    start = time.perf_counter()
    session = load_session(session_dir)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    sides = [s for s in SIDES if s in session.cameras]
    if workers > 1:
        ctx = mp.get_context("spawn")
        queue = ctx.Queue()
        jobs = [ctx.Process(target=_process_to_queue, args=(str(session.root), s, config, queue)) for s in sides]
        for j in jobs:
            j.start()
        results = {}
        while len(results) < len(jobs):
            try:
                r = queue.get(timeout=1.0)
                results[r.side] = r
            except Empty:
                if not any(j.is_alive() for j in jobs) and queue.empty():
                    break  # a worker died without reporting
        for j in jobs:
            j.join()
        for s in sides:
            if s not in results:
                results[s] = _failed(session, s, "the worker process for this camera died")
    else:
        results = {s: process_camera(session, s, config) for s in sides}
    clock = session.meta.annotation_clock
    other = [s for s in sides if s != clock][0]
    # Clock alignment: the other camera's clock onto the session (annotation) clock.
    offsets = {clock: 0.0}
    sync_peak = None
    a, b = results[clock], results[other]
    if a.failure is None and b.failure is None:
        tcp = {s: results[s].T_world_cam @ pose7_to_matrix(np.array(session.cameras[s].calibration.T_cam_tcp)) for s in sides}
        offsets[other], sync_peak = clock_offset(a.timestamps, tcp[clock][:, :3, 3], b.timestamps, tcp[other][:, :3, 3])
    else:
        offsets[other] = 0.0
    session_times = {s: results[s].timestamps + offsets[s] for s in sides}
    grid = common_grid([session_times[s][0] for s in sides], [session_times[s][-1] for s in sides], config.fps)
    hands, per_side = {}, {}
    for s in sides:
        r = results[s]
        T_cam_tcp = pose7_to_matrix(np.array(session.cameras[s].calibration.T_cam_tcp))
        valid = np.isfinite(r.T_world_cam).all(axis=(1, 2))
        t_valid = session_times[s][valid]
        if valid.sum() >= 2:
            cam_grid, _ = resample_poses(t_valid, r.T_world_cam[valid], grid)
        else:
            cam_grid = np.full((len(grid), 4, 4), np.nan)
        states = _states(t_valid, grid, config.fps, config.max_gap)
        cam_grid[states == LOST] = np.nan
        aperture = np.interp(grid, session_times[s], np.nan_to_num(r.aperture.aperture, nan=0.0))
        confidence = np.interp(grid, session_times[s], r.aperture.confidence)
        if not r.aperture.measured.any():
            aperture[:] = np.nan
        hands[s] = HandTrack(cam_grid @ T_cam_tcp, aperture, states, confidence)
        per_side[s] = cam_grid
    trajectory = BimanualTrajectory(grid, hands)
    trajectory.save(out)
    for s in sides:
        cam7 = matrix_to_pose7(np.where(np.isfinite(per_side[s]), per_side[s], np.eye(4)))
        rows = np.column_stack([grid, hands[s].aperture, hands[s].aperture_confidence, cam7])
        header = "timestamp,state,aperture,aperture_confidence,cam_tx,cam_ty,cam_tz,cam_qx,cam_qy,cam_qz,cam_qw"
        with open(out / f"{s}_frames.csv", "w") as f:
            f.write(header + "\n")
            for row, state in zip(rows, hands[s].state):
                f.write(f"{row[0]:.6f},{state}," + ",".join(f"{v:.6f}" for v in row[1:]) + "\n")
    for s in sides:
        if results[s].map_points is not None:
            np.savetxt(out / f"{s}_map_points.csv", results[s].map_points, delimiter=",", header="x,y,z", comments="",
                       fmt="%.5f")
    report = {
        "session": session.id,
        "session_dir": str(Path(session_dir).resolve()),
        "grid": {"fps": config.fps, "frames": len(grid), "clock": f"{clock} camera"},
        "time_offset_s": {s: offsets[s] for s in sides},
        "time_sync": {"method": "cross-correlation of the two hands' speed profiles", "peak": sync_peak},
        "grippers": {},
        "seconds": time.perf_counter() - start,
        "config": json.loads(json.dumps(asdict(config))),
    }
    for s in sides:
        r = results[s]
        counts = {state: int((hands[s].state == state).sum()) for state in (TRACKED, INTERPOLATED, LOST)}
        report["grippers"][s] = {"failure": r.failure, "frames_posed": int(np.isfinite(r.T_world_cam).all(axis=(1, 2)).sum()),
                                 "video_frames": int(len(r.timestamps)), "grid_states": counts,
                                 "posed_fraction": float(np.isfinite(r.T_world_cam).all(axis=(1, 2)).mean()), **r.stats}
    (out / "report.json").write_text(json.dumps(report, indent=1, default=float))
    return report
