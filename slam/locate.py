"""Steps 2 and 3 of slam.pipeline: every camera's frames posed in one map (or their own), in the
world frame at metric scale, with each frame's position sigma and what happened to it.

    results = locate_through_rolling_shutter(session, observations, config)  # side → CameraResult

`locate` is one pass: the maps (`_maps`), each map's world frame (`_world_frame`: the tag, else the
IMU), then per camera its map statistics, world poses (frozen frames and jumps removed, gaps
bridged by the IMU), sigma and events. `locate_through_rolling_shutter` runs it once more where a
rolling shutter shows (slam.shutter).
"""

from __future__ import annotations

import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field, replace

import numpy as np

from slam.aperture import ApertureTrack, aperture_track
from slam.config import SlamConfig
from slam.events import exposure_events
from slam.frozen import repeated_frames
from slam.inertial import align_imu, attitude_residual, bridge_gaps
from slam.mapping import build_map, localise, registered_fraction
from slam.observe import CameraObservations, camera_model
from slam.shutter import corrected
from slam.uncertainty import tcp_position_sigma, well_posed, world_frame_sigma
from slam.world import align_to_tag, gravity_frame
from umi2robot.geometry import apply_similarity
from umi2robot.session import Session
from umi2robot.trajectory import frame_interval, runs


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


def failed_camera(session: Session, side: str, why: str, aperture: ApertureTrack | None = None, stats=None) -> CameraResult:
    n = len(session.stream(side).timestamps)
    if aperture is None:
        aperture = ApertureTrack(np.full(n, np.nan), np.zeros(n, bool), np.zeros(n))
    return CameraResult(side, session.stream(side).timestamps, np.full((n, 4, 4), np.nan), aperture, why, stats or {})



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
            fit = align_imu(stream.timestamps, T_map_cam, stream.imu, stream.calibration.imu_in_camera)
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


@dataclass
class _Observed:
    """A camera whose observation pass succeeded, and what it measured before any map."""

    obs: CameraObservations
    aperture: ApertureTrack
    stats: dict


def _observed(session: Session, observations: dict) -> tuple[dict[str, CameraResult], dict[str, _Observed]]:
    """(the cameras that failed already, as results; the others)."""
    results, usable = {}, {}
    for s, o in observations.items():
        if isinstance(o, str):
            results[s] = failed_camera(session, s, o)
            continue
        calib = session.stream(s).calibration
        aperture = aperture_track(o.fingers, calib.finger_tags, calib.finger_tag_spacing_closed)
        stats = {"frames": o.frames, "keyframes": len(o.tracks.keyframes), "world_tag_frames": int(o.world_seen.sum()),
                 "aperture_detection_rate": float(aperture.measured.mean()) if o.frames else 0.0,
                 "timings": dict(o.timings)}
        if o.frames != len(session.stream(s).timestamps):
            results[s] = failed_camera(session, s, f"the video decodes to {o.frames} frames but its timestamps list "
                                       f"{len(session.stream(s).timestamps)}", aperture, stats)
        else:
            usable[s] = _Observed(o, aperture, stats)
    return results, usable


def locate(session: Session, observations: dict, config: SlamConfig = SlamConfig()) -> dict[str, CameraResult]:
    """Steps 2 and 3 of slam.pipeline's docstring, for the cameras whose observation pass succeeded."""
    results, usable = _observed(session, observations)
    if not usable:
        return results
    start = time.perf_counter()
    maps = _maps(session, {s: u.obs for s, u in usable.items()}, config)
    mapping_s = time.perf_counter() - start
    mapped = {s for _, ids in maps for s in ids}
    for s in usable:
        if s not in mapped:
            why = ("its keyframes did not join the demo cameras' map" if s == "mapping" else
                   "the keyframe map could not be built (too little texture or parallax to track)")
            results[s] = failed_camera(session, s, why, usable[s].aperture, usable[s].stats)
    joint = len(maps) == 1 and len(mapped) == len(usable) > 1
    for reconstruction, ids in maps:
        sides = list(ids)
        start = time.perf_counter()
        with ThreadPoolExecutor(len(sides)) as pool:  # pycolmap releases the GIL
            located = dict(zip(sides, pool.map(lambda s: localise(usable[s].obs.tracks, session.stream(s).calibration,
                                                                  reconstruction, ids[s], config.mapping), sides)))
        localise_s = time.perf_counter() - start
        start = time.perf_counter()
        frame = _world_frame(session, {s: (located[s], usable[s].obs) for s in sides}, separate_maps=len(maps) > 1)
        world_s = time.perf_counter() - start
        for s in sides:
            u = usable[s]
            u.stats["timings"].update({"mapping_s": mapping_s, "localise_s": localise_s, "world_s": world_s})
            u.stats.update(_map_stats(session, s, located[s], frame, registered_fraction(reconstruction, ids[s]), joint))
            if frame.failure is not None:
                results[s] = failed_camera(session, s, frame.failure, u.aperture, u.stats)
            else:
                results[s] = _camera_result(session, s, u, located[s], frame, config, split=not joint and len(usable) > 1)
    return results


def _map_stats(session: Session, side: str, loc, frame: WorldFrame, keyframes_in_map: float, joint: bool) -> dict:
    """What the map and the world frame say of one camera (report.json's per-gripper numbers)."""
    stats = {"map": "joint" if joint else "own", "map_keyframes": loc.map_images, "map_points": int(len(loc.points3d)),
             "reprojection_error_px": loc.reprojection_error, "keyframes_in_map": keyframes_in_map}
    if loc.shutter is not None:
        k, k_sigma = loc.shutter.readout()
        interval = frame_interval(session.stream(side).timestamps)
        stats.update({"rolling_shutter_readout_ms": 1000 * k * interval, "rolling_shutter_sigma_ms": 1000 * k_sigma * interval})
    fit, tag = frame.inertial.get(side), frame.tag
    if fit is not None:
        stats.update({"imu_scale_uncertainty": fit.scale_uncertainty, "imu_accel_bias": fit.accel_bias.tolist()})
        if tag is not None:
            stats["scale_agreement_imu_vs_tag"] = fit.scale / tag.scale - 1
            g_world = tag.R @ fit.gravity_map
            stats["gravity_vs_tag_normal_deg"] = float(np.degrees(np.arccos(np.clip(-g_world[2] / 9.81, -1, 1))))
    return stats


def _camera_result(session: Session, side: str, u: _Observed, loc, frame: WorldFrame, config: SlamConfig,
                   split: bool) -> CameraResult:
    """One camera's world poses, sigma and events in its map's world frame."""
    stream, stats = session.stream(side), u.stats
    T_world_cam, frozen, posed, bridged = _world_poses(session, side, u.obs, loc, frame, config)
    stats.update({"frames_posed": int(posed.sum()), "frozen_frames": int(frozen.sum()),
                  "frames_bridged_by_imu": int(bridged.sum()), "scale_source": frame.source})
    if frame.tag is not None:
        stats.update({"scale_uncertainty": frame.tag.scale_uncertainty, "world_tag_views": frame.tag.views,
                      "world_tag_corner_residual_mm": frame.tag.corner_residual * 1000})
        if frame.inertial:
            stats["scale_source"] += " (IMU agreement in scale_agreement_imu_vs_tag)"
    else:
        stats["scale_uncertainty"] = min(f.scale_uncertainty for f in frame.inertial.values())
    sigma = _position_sigma(session, side, loc, frame, T_world_cam, stats, config)
    scale, R, t = frame.similarity
    points = (scale * np.asarray(loc.points3d, float).reshape(-1, 3) @ R.T + t).astype(np.float32)
    events = ["map split: this camera's keyframes did not join one map with the other streams' (too few shared "
              "views), so it shares the world frame with them only through the world tag"] if split else []
    times = stream.timestamps
    events += exposure_events(u.obs.brightness)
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
    return CameraResult(side, times, T_world_cam, u.aperture, why, stats, points, loc.inliers, u.obs.world_seen, events,
                        np.where(posed, sigma, np.nan), posed & well_posed(loc.covariance), bridged)


def _world_poses(session: Session, side: str, obs: CameraObservations, loc, frame: WorldFrame, config: SlamConfig):
    """(T_world_cam, frozen, posed, bridged): the map's poses in the world, less frozen frames and
    jumps, with gaps the IMU can bridge bridged."""
    stream = session.stream(side)
    scale, R, t = frame.similarity
    T_world_cam = apply_similarity(scale, R, t, loc.T_map_cam)
    frozen = _frozen(stream, obs.change)
    T_world_cam[frozen] = np.nan  # the past shown at the wrong time: no pose beats a wrong one
    posed = _plausible(T_world_cam, stream.timestamps, config.max_speed)
    T_world_cam[~posed] = np.nan
    bridged = np.zeros(len(posed), bool)
    fit = frame.inertial.get(side)
    if fit is not None and stream.imu is not None:
        T_world_cam, bridged = bridge_gaps(stream.timestamps, T_world_cam, stream.imu, stream.calibration.imu_in_camera,
                                           R @ fit.gravity_map, fit.accel_bias, config.max_inertial_gap)
    return T_world_cam, frozen, posed, bridged


def _position_sigma(session: Session, side: str, loc, frame: WorldFrame, T_world_cam: np.ndarray, stats: dict,
                    config: SlamConfig) -> np.ndarray:
    """Each frame's TCP position sigma (slam.uncertainty), widened where the IMU and the tag disagree
    in scale and where the gyro disagrees with a frame's rotation."""
    stream = session.stream(side)
    scale, R, _ = frame.similarity
    tag = frame.tag
    tcp = stream.calibration.tcp_in_camera[:3, 3]
    world_sigma = (world_frame_sigma(loc.T_map_cam, tcp, frame.similarity, tag.leave_one_out)
                   if tag is not None and tag.leave_one_out else None)
    if world_sigma is not None and "scale_agreement_imu_vs_tag" in stats:
        # the IMU and the tag disagreeing beyond their sigmas measure a map bent between where this
        # camera works and the tag: that much more scale error, as far from the tag as the frame is
        unexplained = np.sqrt(max(0.0, stats["scale_agreement_imu_vs_tag"] ** 2 - stats["scale_uncertainty"] ** 2
                                  - stats["imu_scale_uncertainty"] ** 2))
        world_sigma = np.hypot(world_sigma, unexplained * np.linalg.norm(T_world_cam[:, :3, 3]
                                                                          + T_world_cam[:, :3, :3] @ tcp, axis=1))
    sigma = tcp_position_sigma(loc.covariance, T_world_cam, tcp, scale, R, stats["scale_uncertainty"], world_sigma)
    if stream.imu is not None and loc.depth is not None:
        # a rotation the gyro disagrees with, on a pose that still fits its points, came with a
        # move of about that angle times the points' depth (PnP trades one for the other)
        turn = attitude_residual(stream.timestamps, T_world_cam[:, :3, :3], stream.imu,
                                 stream.calibration.imu_in_camera[:3, :3])
        limit = max(config.min_gyro_disagreement, 3 * float(np.nanmedian(turn)))
        wrong = np.zeros(len(turn), bool)
        for a, b in runs(turn > limit / 2):  # hysteresis: a wrong stretch's edges ramp up to it
            wrong[a:b] = (turn[a:b] > limit).any()
        sigma[wrong] = np.hypot(sigma[wrong], turn[wrong] * scale * loc.depth[wrong])
        stats["frames_gyro_disagrees"] = int(wrong.sum())
    return sigma


def locate_through_rolling_shutter(session: Session, observations: dict, config: SlamConfig):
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


