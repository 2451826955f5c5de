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
"""

from __future__ import annotations

import json
import multiprocessing as mp
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from queue import Empty

import numpy as np

from slam.aperture import ApertureTrack, aperture_track
from slam.clocks import align_clocks
from slam.events import exposure_events, gripper_events, imu_events
from slam.frontend import FrontendConfig
from slam.frozen import repeated_frames
from slam.inertial import align_imu, attitude_residual, bridge_gaps
from slam.mapping import MappingConfig, build_map, colmap_logging, localise, registered_fraction
from slam.observe import CameraObservations, camera_model, observe_camera
from slam.shutter import corrected
from slam.uncertainty import tcp_position_sigma, well_posed, world_frame_sigma
from slam.world import align_to_tag, gravity_frame
from umi2robot.geometry import apply_similarity, matrix_to_pose7, pose7_to_matrix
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
    frame_interval,
    resample_poses,
    runs,
)


@dataclass(frozen=True)
class SlamConfig:
    frontend: FrontendConfig = field(default_factory=FrontendConfig)
    mapping: MappingConfig = field(default_factory=MappingConfig)
    tag_refinements: int = 80  # world-tag sightings per camera refined on their edges (spread over the video)
    max_gap: int = 10  # frames: longer gaps in tracking are lost, shorter ones interpolated
    max_inertial_gap: int = 30  # frames: gaps up to this long are bridged by the IMU where there is one (interpolated)
    max_speed: float = 4.0  # m/s: a pose implying more than this is rejected as a bad localisation
    min_joint_fraction: float = 0.5  # of a camera's keyframes the joint map must pose to count it in
    # m: a posed frame whose TCP position sigma (slam.uncertainty) is over this is `uncertain`, not
    # `tracked`, and left out of the clock estimate: 2 sigma = 10 mm, the most a tracked frame may be off
    max_tracked_sigma: float = 0.005
    uncertain_margin: int = 6  # frames either side of an uncertain stretch that are uncertain too
    min_readout: float = 0.003  # s: a rolling-shutter readout under this is left uncorrected (slam.shutter)
    # rad: a frame's rotation this far from the gyro's (and 3x the camera's typical) is a wrong pose
    min_gyro_disagreement: float = float(np.radians(0.3))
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
    inliers: np.ndarray | None = None  # (N,) PnP inliers per frame
    world_seen: np.ndarray | None = None  # (N,) frames that saw the world tag
    events: list[str] = field(default_factory=list)  # what happened to its map and its frames, in sentences
    position_sigma: np.ndarray | None = None  # (N,) m, 1-sigma RMS TCP position error per frame (slam.uncertainty)
    well_posed: np.ndarray | None = None  # (N,) posed about as precisely as the camera's typical frame
    bridged: np.ndarray | None = None  # (N,) posed by the IMU across a gap (slam.inertial.bridge_gaps), not seen


def _failed(session: Session, side: str, why: str, aperture: ApertureTrack | None = None, stats=None) -> CameraResult:
    n = len(session.stream(side).timestamps)
    if aperture is None:
        aperture = ApertureTrack(np.full(n, np.nan), np.zeros(n, bool), np.zeros(n))
    return CameraResult(side, session.stream(side).timestamps, np.full((n, 4, 4), np.nan), aperture, why, stats or {})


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


def _maps(session, observations: dict[str, CameraObservations], config: SlamConfig):
    """One joint map for every camera it poses well, one each for the others (those then share
    the world frame only through the tag). Returns [(reconstruction, side → {keyframe → image id})]."""
    cams = {s: (o.tracks, session.stream(s).calibration) for s, o in observations.items()}

    def mapped(rec, image_ids: dict, share: float) -> bool:
        fraction = registered_fraction(rec, image_ids)
        return fraction * len(image_ids) >= 3 and fraction >= share

    reconstruction, ids = build_map(cams, config.mapping)
    share = config.min_joint_fraction if len(cams) > 1 else 0.0
    joined = [s for s in cams if mapped(reconstruction, ids.get(s, {}), share)]
    maps = [(reconstruction, {s: ids[s] for s in joined})] if joined else []
    for s in cams:
        if s not in joined and len(cams) > 1 and s != "mapping":  # the mapping video serves the joint map only
            alone, alone_ids = build_map({s: cams[s]}, config.mapping)
            if mapped(alone, alone_ids.get(s, {}), 0.0):
                maps.append((alone, alone_ids))
    return maps


@dataclass
class WorldFrame:
    similarity: tuple  # (s, R, t): world ← map
    source: str | None  # what gave scale and the frame; None when nothing could
    tag: object = None  # slam.world.WorldAlignment
    inertial: dict = field(default_factory=dict)  # side → slam.inertial.InertialAlignment
    failure: str | None = None


def _world_frame(session: Session, cameras: dict, separate_maps: bool, max_imu_uncertainty: float = 0.1) -> WorldFrame:
    """Scale and the world frame of one map from its cameras {side: (LocalisedTrack, CameraObservations)}:
    the world tag seen from all of them, else the IMU's gravity and scale at the first pose."""
    world = session.calibration.world_tag
    sides = list(cameras)
    tag = None
    if world is not None:
        tag = align_to_tag([(loc.T_map_cam, obs.world_corners, camera_model(session, s)) for s, (loc, obs) in cameras.items()],
                           world.size)
    inertial = {}
    for s, (loc, _) in cameras.items():
        stream = session.stream(s)
        if stream.imu is not None:
            T_map_cam = np.where(well_posed(loc.covariance)[:, None, None], loc.T_map_cam, np.nan)  # weak views bend it
            fit = align_imu(stream.timestamps, T_map_cam, stream.imu, T_cam_imu_of(session, s))
            if fit is not None:
                inertial[s] = fit
    if tag is not None:
        # beside the tag, an IMU that cannot fix the scale (a hand held still: ±50 %) only adds noise
        inertial = {s: f for s, f in inertial.items() if f.scale_uncertainty <= max_imu_uncertainty}
        return WorldFrame((tag.scale, tag.R, tag.t), "world tag", tag, inertial)
    if inertial:
        # one map, one scale: the cameras' estimates combined by their uncertainties
        w = {s: 1 / (f.scale * f.scale_uncertainty) ** 2 for s, f in inertial.items()}
        scale = sum(w[s] * f.scale for s, f in inertial.items()) / sum(w.values())
        gravity = sum(w[s] * f.gravity_map for s, f in inertial.items()) / sum(w.values())
        # the first pose of the clock camera (else of the other): a camera may be in the map without one
        order = sorted(sides, key=lambda s: s != session.meta.annotation_clock)
        T0 = next(T[posed][0] for T in (cameras[s][0].T_map_cam for s in order)
                  if (posed := np.isfinite(T).all(axis=(1, 2))).any())
        frame = WorldFrame(gravity_frame(scale, gravity, T0), "IMU (gravity-aligned at the first pose; no world tag)",
                           None, inertial)
        if separate_maps:
            frame.failure = ("the two cameras did not map into one joint map and without the world tag they share no "
                             "frame (each has its own gravity-aligned frame)")
        return frame
    seen = sum(int(obs.world_seen.sum()) for _, obs in cameras.values())
    why = "the session has no world tag" if world is None else f"the world tag was seen in too few posed frames ({seen})"
    return WorldFrame((1.0, np.eye(3), np.zeros(3)), None, None, {},
                      why + " and no IMU track gives metric scale and gravity, so the trajectory cannot be metric")


def locate(session: Session, observations: dict, config: SlamConfig = SlamConfig()) -> dict[str, CameraResult]:
    """Steps 2 and 3 of the module docstring, for the cameras whose observation pass succeeded."""
    results, usable = {}, {}
    for s, o in observations.items():
        if isinstance(o, str):
            results[s] = _failed(session, s, o)
            continue
        calib = session.stream(s).calibration
        aperture = aperture_track(o.fingers, calib.finger_tags, calib.finger_tag_spacing_closed)
        stats = {"frames": o.frames, "keyframes": len(o.tracks.keyframes), "world_tag_frames": int(o.world_seen.sum()),
                 "aperture_detection_rate": float(aperture.measured.mean()) if o.frames else 0.0,
                 "timings": dict(o.timings)}
        if o.frames != len(session.stream(s).timestamps):
            results[s] = _failed(session, s, f"the video decodes to {o.frames} frames but its timestamps list "
                                 f"{len(session.stream(s).timestamps)}", aperture, stats)
        else:
            usable[s] = (o, aperture, stats)
    if not usable:
        return results
    start = time.perf_counter()
    maps = _maps(session, {s: u[0] for s, u in usable.items()}, config)
    mapping_s = time.perf_counter() - start
    mapped = {s for _, ids in maps for s in ids}
    for s in usable:
        if s not in mapped:
            why = ("its keyframes did not join the demo cameras' map" if s == "mapping" else
                   "the keyframe map could not be built (too little texture or parallax to track)")
            results[s] = _failed(session, s, why, usable[s][1], usable[s][2])
    joint = len(maps) == 1 and len(mapped) == len(usable) > 1
    for reconstruction, ids in maps:
        sides = list(ids)
        start = time.perf_counter()
        with ThreadPoolExecutor(len(sides)) as pool:  # pycolmap releases the GIL
            located = dict(zip(sides, pool.map(lambda s: localise(usable[s][0].tracks, session.stream(s).calibration,
                                                                  reconstruction, ids[s], config.mapping), sides)))
        localise_s = time.perf_counter() - start
        start = time.perf_counter()
        frame = _world_frame(session, {s: (located[s], usable[s][0]) for s in sides}, separate_maps=len(maps) > 1)
        tag, inertial, why = frame.tag, frame.inertial, frame.failure
        scale, R, t = frame.similarity
        world_s = time.perf_counter() - start
        for s in sides:
            o, aperture, stats = usable[s]
            loc = located[s]
            stats["timings"].update({"mapping_s": mapping_s, "localise_s": localise_s, "world_s": world_s})
            if loc.shutter is not None:
                k, k_sigma = loc.shutter.readout()
                interval = frame_interval(session.stream(s).timestamps)
                stats.update({"rolling_shutter_readout_ms": 1000 * k * interval, "rolling_shutter_sigma_ms": 1000 * k_sigma * interval})
            stats.update({"map": "joint" if joint else "own", "map_keyframes": loc.map_images,
                          "map_points": int(len(loc.points3d)), "reprojection_error_px": loc.reprojection_error,
                          "keyframes_in_map": registered_fraction(reconstruction, ids[s])})
            if s in inertial:
                stats.update({"imu_scale_uncertainty": inertial[s].scale_uncertainty,
                              "imu_accel_bias": inertial[s].accel_bias.tolist()})
                if tag is not None:
                    stats["scale_agreement_imu_vs_tag"] = inertial[s].scale / tag.scale - 1
                    g_world = tag.R @ inertial[s].gravity_map
                    stats["gravity_vs_tag_normal_deg"] = float(np.degrees(np.arccos(np.clip(-g_world[2] / 9.81, -1, 1))))
            if why is not None:
                results[s] = _failed(session, s, why, aperture, stats)
                continue
            T_world_cam = apply_similarity(scale, R, t, loc.T_map_cam)
            frozen = _frozen(session.stream(s), o.change)
            T_world_cam[frozen] = np.nan  # the past shown at the wrong time: no pose beats a wrong one
            posed = _plausible(T_world_cam, session.stream(s).timestamps, config.max_speed)
            T_world_cam[~posed] = np.nan
            bridged = np.zeros(len(posed), bool)
            if s in inertial and session.stream(s).imu is not None:
                T_world_cam, bridged = bridge_gaps(session.stream(s).timestamps, T_world_cam, session.stream(s).imu,
                                                   T_cam_imu_of(session, s), R @ inertial[s].gravity_map,
                                                   inertial[s].accel_bias, config.max_inertial_gap)
            stats.update({"frames_posed": int(posed.sum()), "frozen_frames": int(frozen.sum()),
                          "frames_bridged_by_imu": int(bridged.sum()), "scale_source": frame.source})
            if tag is not None:
                stats.update({"scale_uncertainty": tag.scale_uncertainty, "world_tag_views": tag.views,
                              "world_tag_corner_residual_mm": tag.corner_residual * 1000})
                if inertial:
                    stats["scale_source"] += " (IMU agreement in scale_agreement_imu_vs_tag)"
            else:
                stats["scale_uncertainty"] = min(f.scale_uncertainty for f in inertial.values())
            T_cam_tcp = pose7_to_matrix(np.array(session.stream(s).calibration.T_cam_tcp))
            world_sigma = (world_frame_sigma(loc.T_map_cam, T_cam_tcp[:3, 3], frame.similarity, tag.leave_one_out)
                           if tag is not None and tag.leave_one_out else None)
            if world_sigma is not None and "scale_agreement_imu_vs_tag" in stats:
                # the IMU and the tag disagreeing beyond their sigmas measure a map bent between where this
                # camera works and the tag: that much more scale error, as far from the tag as the frame is
                unexplained = np.sqrt(max(0.0, stats["scale_agreement_imu_vs_tag"] ** 2 - stats["scale_uncertainty"] ** 2
                                          - stats["imu_scale_uncertainty"] ** 2))
                world_sigma = np.hypot(world_sigma, unexplained * np.linalg.norm(T_world_cam[:, :3, 3]
                                                                                  + T_world_cam[:, :3, :3] @ T_cam_tcp[:3, 3], axis=1))
            sigma = tcp_position_sigma(loc.covariance, T_world_cam, T_cam_tcp[:3, 3], scale, R, stats["scale_uncertainty"],
                                       world_sigma)
            if session.stream(s).imu is not None and loc.depth is not None:
                # a rotation the gyro disagrees with, on a pose that still fits its points, came with a
                # move of about that angle times the points' depth (PnP trades one for the other)
                turn = attitude_residual(session.stream(s).timestamps, T_world_cam[:, :3, :3], session.stream(s).imu,
                                         T_cam_imu_of(session, s)[:3, :3])
                limit = max(config.min_gyro_disagreement, 3 * float(np.nanmedian(turn)))
                wrong = np.zeros(len(turn), bool)
                for a, b in runs(turn > limit / 2):  # hysteresis: a wrong stretch's edges ramp up to it
                    wrong[a:b] = (turn[a:b] > limit).any()
                sigma[wrong] = np.hypot(sigma[wrong], turn[wrong] * scale * loc.depth[wrong])
                stats["frames_gyro_disagrees"] = int(wrong.sum())
            points = (scale * np.asarray(loc.points3d, float).reshape(-1, 3) @ R.T + t).astype(np.float32)
            events = [] if joint or len(usable) == 1 else [
                "map split: this camera's keyframes did not join one map with the other streams' (too few shared "
                "views), so it shares the world frame with them only through the world tag"]
            times = session.stream(s).timestamps
            events += exposure_events(o.brightness)
            if loc.carried is not None and loc.carried.any():
                events.append(f"{int(loc.carried.sum())} frames posed only from the other camera's map points carried by "
                              "this camera's image flow (held still: no parallax of its own to map with): uncertain, "
                              "their accuracy not estimated")
            events += [f"frozen video (each frame repeats the one before; not posed): {times[a]:.2f}-{times[b - 1]:.2f} s "
                       f"({b - a} frames)" for a, b in runs(frozen)]
            events += [f"bridged by the IMU across a gap in the video's poses (interpolated): {times[a]:.2f}-"
                       f"{times[b - 1]:.2f} s ({b - a} frames)" for a, b in runs(bridged)]
            # a camera in the map whose frames PnP cannot pose (held still: its own views give no depth, and its
            # tracks then have no map points) has no trajectory: a failure, not an empty success
            why = None if posed.sum() >= 2 else (
                f"only {int(posed.sum())} of its frames could be posed in the map (a camera held still sees no "
                "parallax of its own, so its tracks get no map points)")
            results[s] = CameraResult(s, session.stream(s).timestamps, T_world_cam, aperture, why, stats, points,
                                      loc.inliers, o.world_seen, events, np.where(posed, sigma, np.nan),
                                      posed & well_posed(loc.covariance), bridged)
    return results


def T_cam_imu_of(session: Session, side: str) -> np.ndarray:  # noqa: N802 (a transform's name)
    return pose7_to_matrix(np.array(session.stream(side).calibration.T_cam_imu))


def _locate_through_rolling_shutter(session: Session, observations: dict, config: SlamConfig):
    """locate, with each camera's points moved to their frame's middle-row instant (slam.shutter)
    by the readout its calibration gives, else by the one measured where its PnP residuals show one
    (over `config.min_readout` and 5 sigma). The poses absorb most of a readout (15 ms shows as
    ~2), so what the residuals show after a trial correction gives their ratio and the readout
    (a secant step), and the map and poses are made once more with it. Returns (results, side → events)."""
    def located(readouts: dict[str, float]) -> dict:  # readout in s per side
        return locate(session, {s: replace(o, tracks=corrected(o.tracks, readouts[s] / frame_interval(session.stream(s).timestamps),
                                                                  session.stream(s).calibration.height))
                                if s in readouts else o for s, o in observations.items()}, config)

    def shown(results: dict, side: str) -> tuple[float, float]:  # (readout the residuals show, its sigma) in s
        stats = results[side].stats
        return stats.get("rolling_shutter_readout_ms", 0.0) / 1000, stats.get("rolling_shutter_sigma_ms", np.inf) / 1000

    given = {s: session.stream(s).calibration.readout_s for s, o in observations.items()
             if not isinstance(o, str) and session.stream(s).calibration.readout_s}
    results = located(given)
    events = {s: [f"rolling shutter: rows read over {1000 * given[s]:.1f} ms (calibration), tracked at the middle row's instant"]
              for s in given}
    first = {s: shown(results, s)[0] for s, r in results.items() if s not in given and r.failure is None
             and shown(results, s)[0] > max(config.min_readout / 8, 5 * shown(results, s)[1])}
    if not first:
        return results, events
    trial = {**given, **{s: min(8 * k, 0.05) for s, k in first.items()}}
    after = located(trial)
    readouts = dict(given)
    for s, k0 in first.items():
        if after[s].failure is None:
            ratio = (k0 - shown(after, s)[0]) / trial[s]  # shown ≈ ratio x (true - applied)
            if ratio > 0 and config.min_readout <= k0 / ratio <= 0.05:
                readouts[s] = k0 / ratio
    if readouts == given:
        return results, events
    results = located(readouts)
    for s in set(readouts) - set(given):
        events[s] = [f"rolling shutter: rows read over {1000 * readouts[s]:.1f} ms (measured from the PnP residuals; give "
                     "readout_s in calibration.yaml if known), tracked at the middle row's instant"]
        results[s].stats["rolling_shutter_corrected_ms"] = 1000 * readouts[s]
    return results, events


def _frozen(stream, change: np.ndarray) -> np.ndarray:
    """Frames that repeat the one before them while the camera moved (slam.frozen)."""
    gyro = None
    if stream.imu is not None:
        gyro = np.interp(stream.timestamps, stream.imu[:, 0], np.linalg.norm(stream.imu[:, 4:7], axis=1))
    return repeated_frames(change, gyro)


def _plausible(T_world_cam: np.ndarray, t: np.ndarray, max_speed: float) -> np.ndarray:
    """Posed frames, less localisations that jump: a pose implying an impossible speed is wrong, not fast."""
    posed = np.isfinite(T_world_cam).all(axis=(1, 2))
    centres = T_world_cam[:, :3, 3]
    for k in range(1, len(t) - 1):
        if posed[k] and posed[k - 1] and posed[k + 1]:
            v_in = np.linalg.norm(centres[k] - centres[k - 1]) / (t[k] - t[k - 1])
            v_out = np.linalg.norm(centres[k + 1] - centres[k]) / (t[k + 1] - t[k])
            if min(v_in, v_out) > max_speed:
                posed[k] = False
    return posed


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

    session: Session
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
    results, shutter_events = _locate_through_rolling_shutter(session, observations, config)
    mapping = results.pop("mapping", None)
    offsets, sync, clock_events = align_clocks(session, results)
    session_times = {s: results[s].timestamps + offsets[s] for s in sides}
    grid = common_grid([session_times[s][0] for s in sides], [session_times[s][-1] for s in sides], config.fps)
    hands, cam_grids = {}, {}
    for s in sides:
        T_cam_tcp = pose7_to_matrix(np.array(session.cameras[s].calibration.T_cam_tcp))
        hands[s], cam_grids[s] = _hand_on_grid(results[s], session_times[s], grid, T_cam_tcp, config)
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
    return SlamResult(session, BimanualTrajectory(grid, hands), {s: float(offsets[s]) for s in sides}, cam_grids,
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
