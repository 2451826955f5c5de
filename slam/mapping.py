"""Keyframe map with COLMAP (pycolmap) from KLT tracks, then every frame localised by PnP.

Both cameras' keyframes go into one database: tracks become COLMAP keypoints and matches
between nearby keyframes, ORB links join distant keyframes of one camera and keyframes of the two
cameras; COLMAP verifies them geometrically (OPENCV_FISHEYE, calibrated intrinsics held fixed) and
GLOMAP maps them globally. Every frame is then posed against the map from its tracks whose 3D
point is known.
"""

from __future__ import annotations

import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from slam.frontend import Tracks
from slam.shutter import ShutterEvidence, point_flows, row_offsets
from slam.uncertainty import pnp_covariance, point_covariances
from umi2robot.fisheye import Fisheye
from umi2robot.session import CameraCalibration


@dataclass(frozen=True)
class MappingConfig:
    mapper: str = "global"  # GLOMAP (rotation averaging + global positioning), or "incremental"
    match_window: int = 4  # keyframes ahead that each keyframe is matched with
    loop_candidates: int = 2  # per keyframe: most similar distant keyframes tried for ORB links
    loop_min_similarity: float = 0.5  # thumbnail correlation
    loop_min_matches: int = 40
    loop_max_matches: int = 300  # the best ones by descriptor distance: enough for verification
    cross_pairs: int = 60  # keyframe pairs tried between the two cameras (0: a map per camera)
    min_matches: int = 20
    min_pnp_points: int = 12
    pnp_max_error: float = 2.0  # px
    # COLMAP's multi-threaded global mapping differs run to run in the last digits (0.01 mm on a
    # 4 s clip); one thread makes slam byte-for-byte repeatable and cost nothing measurable
    # (a 15 s 960 px session: 16.6–17.3 s with 1 thread, 16.5–16.8 s with 2).
    threads: int = 1
    # GLOMAP's global positioning keeps this many tracks per keyframe (0: all). On a 15 s clip:
    # 150 maps in 24 s at 0.6 mm camera ATE, 800 in 30 s at 0.4 mm (pycolmap's SIFT pipeline: 0.39)
    tracks_per_view: int = 800
    retriangulate: bool = True  # GLOMAP's final retriangulation + refinement
    seed: int = 0  # COLMAP's RANSAC and GLOMAP's random initialisation: the same input gives the same map


@dataclass
class LocalisedTrack:
    T_map_cam: np.ndarray  # (N, 4, 4), NaN where the frame could not be posed
    inliers: np.ndarray  # (N,) PnP inliers per frame
    reprojection_error: float  # mean over the map's observations (px)
    points3d: np.ndarray  # (M, 3) map points
    map_images: int
    covariance: np.ndarray | None = None  # (N, 6, 6) per frame, slam.uncertainty.pnp_covariance; NaN where not posed
    carried: np.ndarray | None = None  # (N,) posed from another camera's points carried by the flow (carry_features)
    shutter: ShutterEvidence | None = None  # PnP residuals against row x flow, for the rolling-shutter readout
    depth: np.ndarray | None = None  # (N,) median distance (map units) of each posed frame's inlier points


def colmap_logging(verbose: bool) -> None:
    """COLMAP's glog lines (hundreds of INFO lines per map) only when asked for; errors always."""
    import pycolmap

    pycolmap.logging.minloglevel = 0 if verbose else 2


def colmap_camera(calib: CameraCalibration):
    import pycolmap

    camera = pycolmap.Camera(model="OPENCV_FISHEYE", width=calib.width, height=calib.height, params=calib.params)
    camera.has_prior_focal_length = True  # the intrinsics are calibrated: fisheye pairs need a focal prior
    return camera


def build_map(cameras: dict[str, tuple[Tracks, CameraCalibration]], config: MappingConfig = MappingConfig()):
    """One COLMAP map over the keyframes of all `cameras` (name → (tracks, calibration)), linked
    within each camera by its tracks and ORB loop links and across cameras by ORB links.
    Returns (reconstruction, name → {keyframe → image id}), or (None, {})."""
    import pycolmap

    with tempfile.TemporaryDirectory() as work:
        db_path = str(Path(work) / "database.db")
        db = pycolmap.Database.open(db_path)
        image_ids = {name: _write_keyframes(db, tracks, calib, name) for name, (tracks, calib) in cameras.items()}
        for name, (tracks, _) in cameras.items():
            _write_links_within(db, tracks, image_ids[name], config)
        names = list(cameras)
        for i, name_a in enumerate(names):
            for name_b in names[i + 1:]:
                ta, tb = cameras[name_a][0], cameras[name_b][0]
                for a, b, pairs in cross_links(ta, tb, config):
                    db.write_matches(image_ids[name_a][ta.keyframes[a]], image_ids[name_b][tb.keyframes[b]], pairs)
        db.close()
        models = _map(db_path, work, config)
    if not models:
        return None, {}
    best = max(models.values(), key=lambda r: r.num_reg_images())
    return best, image_ids


def _write_keyframes(db, tracks: Tracks, calib: CameraCalibration, name: str) -> dict[int, int]:
    """One camera (a rig of one sensor) and its keyframes' keypoints (tracks, then ORB) into the
    database; returns keyframe → image id."""
    import pycolmap

    camera_id = db.write_camera(colmap_camera(calib))
    sensor = pycolmap.sensor_t(pycolmap.SensorType.CAMERA, camera_id)
    rig = pycolmap.Rig()
    rig.add_ref_sensor(sensor)
    rig_id = db.write_rig(rig)
    ids = {}
    for i, kf in enumerate(tracks.keyframes):
        image_id = db.write_image(pycolmap.Image(name=f"{name}/{kf:06d}", camera_id=camera_id))
        frame = pycolmap.Frame()
        frame.rig_id = rig_id
        frame.add_data_id(pycolmap.data_t(sensor, image_id))
        db.write_frame(frame)
        orb = tracks.orb_points[i] if tracks.orb_points else np.zeros((0, 2), np.float32)
        db.write_keypoints(image_id, np.vstack([tracks.points[kf], orb]).astype(np.float32))
        ids[kf] = image_id
    return ids


def _write_links_within(db, tracks: Tracks, ids: dict[int, int], config: MappingConfig) -> None:
    """Matches between one camera's keyframes: the tracks they share (within match_window), and ORB loop links."""
    kfs = tracks.keyframes
    for a in range(len(kfs)):
        index_a = {int(t): i for i, t in enumerate(tracks.ids[kfs[a]])}
        for b in range(a + 1, min(len(kfs), a + 1 + config.match_window)):
            pairs = [(index_a[int(t)], j) for j, t in enumerate(tracks.ids[kfs[b]]) if int(t) in index_a]
            if len(pairs) >= config.min_matches:
                db.write_matches(ids[kfs[a]], ids[kfs[b]], np.array(pairs, np.uint32))
    for a, b, pairs in loop_links(tracks, config):
        db.write_matches(ids[kfs[a]], ids[kfs[b]], pairs)


def _map(db_path: str, work: str, config: MappingConfig) -> dict:
    """Geometric verification, then COLMAP's global (GLOMAP) or incremental mapper, intrinsics held
    fixed and every random seed set; returns its models."""
    import pycolmap

    pycolmap.set_random_seed(config.seed)
    two_view = pycolmap.TwoViewGeometryOptions()
    two_view.ransac.random_seed = config.seed
    pycolmap.geometric_verification(db_path, two_view_geometry_options=two_view)
    sparse = Path(work) / "sparse"
    sparse.mkdir()
    if config.mapper == "global":
        options = pycolmap.GlobalPipelineOptions()
        ba = options.mapper.bundle_adjustment
        ba.refine_focal_length = ba.refine_principal_point = ba.refine_extra_params = False
        options.num_threads = config.threads
        options.random_seed = options.mapper.random_seed = config.seed
        options.mapper.rotation_averaging.random_seed = config.seed
        options.mapper.global_positioning.random_seed = config.seed
        options.mapper.retriangulation.random_seed = config.seed
        options.mapper.skip_retriangulation = not config.retriangulate
        if config.tracks_per_view:
            options.mapper.track_required_tracks_per_view = config.tracks_per_view
        return pycolmap.global_mapping(db_path, work, str(sparse), options)
    options = pycolmap.IncrementalPipelineOptions()
    options.extract_colors = False
    options.ba_refine_focal_length = False
    options.ba_refine_principal_point = False
    options.ba_refine_extra_params = False
    options.num_threads = config.threads
    options.random_seed = config.seed
    options.multiple_models = False
    return pycolmap.incremental_mapping(db_path, work, str(sparse), options)


def registered_fraction(reconstruction, image_ids: dict[int, int]) -> float:
    """Share of one camera's keyframes that the map posed."""
    if reconstruction is None or not image_ids:
        return 0.0
    posed = sum(1 for i in image_ids.values() if i in reconstruction.images and reconstruction.images[i].has_pose)
    return posed / len(image_ids)


def _orb_links(tracks_a: Tracks, a: int, tracks_b: Tracks, b: int, matcher, config: MappingConfig) -> np.ndarray | None:
    """Ratio-test ORB matches between keyframe a of tracks_a and keyframe b of tracks_b, as keypoint
    index pairs (ORB indices after each keyframe's KLT points); None when too few."""
    da, db_ = tracks_a.orb_descriptors[a], tracks_b.orb_descriptors[b]
    if len(da) < 2 or len(db_) < 2:
        return None
    good = [m for m, m2 in (p for p in matcher.knnMatch(da, db_, k=2) if len(p) == 2) if m.distance < 0.8 * m2.distance]
    if len(good) < config.loop_min_matches:
        return None
    good = sorted(good, key=lambda m: m.distance)[: config.loop_max_matches]
    offset_a, offset_b = len(tracks_a.points[tracks_a.keyframes[a]]), len(tracks_b.points[tracks_b.keyframes[b]])
    return np.array([(m.queryIdx + offset_a, m.trainIdx + offset_b) for m in good], np.uint32)


def loop_links(tracks: Tracks, config: MappingConfig) -> list[tuple[int, int, np.ndarray]]:
    """ORB matches between keyframes far apart in time that look alike (the demonstration comes
    back to the same views): the long-range edges that stop the map from drifting.
    Returns (keyframe a, keyframe b, keypoint index pairs) with a < b."""
    import cv2

    if not tracks.thumbnails:
        return []
    thumbs = np.array([t.ravel() for t in tracks.thumbnails])
    similarity = thumbs @ thumbs.T / thumbs.shape[1]  # correlation of the normalised thumbnails
    matcher = cv2.BFMatcher(cv2.NORM_HAMMING)
    links, seen = [], set()
    for a in range(len(thumbs)):
        far = [b for b in np.argsort(-similarity[a]) if abs(int(b) - a) > config.match_window]
        for b in far[: config.loop_candidates]:
            b = int(b)
            if similarity[a, b] < config.loop_min_similarity or (min(a, b), max(a, b)) in seen:
                continue
            seen.add((min(a, b), max(a, b)))
            pairs = _orb_links(tracks, a, tracks, b, matcher, config)
            if pairs is not None:
                links.append((a, b, pairs) if a < b else (b, a, pairs[:, ::-1].copy()))
    return links


def cross_links(tracks_a: Tracks, tracks_b: Tracks, config: MappingConfig) -> list[tuple[int, int, np.ndarray]]:
    """ORB matches between two cameras' keyframes: what puts both grippers into one map.
    The two wide views share most of the scene most of the time, but their clocks are not yet
    aligned and their thumbnails do not compare, so an even grid of keyframe pairs is tried
    (about config.cross_pairs of them); COLMAP's verification keeps the true ones."""
    import cv2

    na, nb = len(tracks_a.orb_descriptors), len(tracks_b.orb_descriptors)
    if not na or not nb or not config.cross_pairs:
        return []
    stride = max(1, int(np.ceil(np.sqrt(na * nb / config.cross_pairs))))
    matcher = cv2.BFMatcher(cv2.NORM_HAMMING)
    links = []
    for a in range(0, na, stride):
        for b in range(stride // 2 if nb > stride // 2 else 0, nb, stride):
            pairs = _orb_links(tracks_a, a, tracks_b, b, matcher, config)
            if pairs is not None:
                links.append((a, b, pairs))
    return links


def localise(tracks: Tracks, calib: CameraCalibration, reconstruction, image_ids: dict[int, int],
             config: MappingConfig = MappingConfig()) -> LocalisedTrack:
    """PnP for every frame from its tracks with a triangulated 3D point."""
    import pycolmap

    track_point = {}  # track id → 3D point id
    anchors = {}  # keyframe → its ORB features that have a 3D point: (pixels (M, 2), point ids)
    for kf, image_id in image_ids.items():
        if image_id not in reconstruction.images or not reconstruction.images[image_id].has_pose:
            continue
        image = reconstruction.images[image_id]
        klt = len(tracks.ids[kf])  # keypoints after these are the keyframe's ORB loop features
        points = image.points2D
        for j, p2d in enumerate(points[:klt]):
            if p2d.has_point3D():
                track_point[int(tracks.ids[kf][j])] = p2d.point3D_id
        mapped_orb = [(p.xy, p.point3D_id) for p in points[klt:] if p.has_point3D()]
        if mapped_orb:
            anchors[kf] = (np.array([xy for xy, _ in mapped_orb]), [pid for _, pid in mapped_orb])
    xyz = {pid: p.xyz for pid, p in reconstruction.points3D.items()}
    point_cov = point_covariances(reconstruction, calib.params[0], max(reconstruction.compute_mean_reprojection_error(), 0.3))
    camera = colmap_camera(calib)
    lens = Fisheye(calib.width, calib.height, tuple(calib.params))
    n = len(tracks.ids)
    poses = np.full((n, 4, 4), np.nan)
    covariance = np.full((n, 6, 6), np.nan)
    carried = np.zeros(n, bool)
    shutter = ShutterEvidence()
    depth = np.full(n, np.nan)
    inliers = np.zeros(n, int)
    estimation = pycolmap.AbsolutePoseEstimationOptions()
    estimation.ransac.max_error = config.pnp_max_error
    estimation.ransac.random_seed = config.seed
    refinement = pycolmap.AbsolutePoseRefinementOptions()
    refinement.refine_focal_length = False
    refinement.refine_extra_params = False
    keyframes = np.array(sorted(anchors))
    for f in range(n):
        keep = [i for i, t in enumerate(tracks.ids[f]) if int(t) in track_point]
        p2d = tracks.points[f][keep].astype(np.float64)
        pids = [track_point[int(tracks.ids[f][i])] for i in keep]
        if len(keep) < config.min_pnp_points and len(keyframes):
            # A camera held still triangulates none of its own tracks (no parallax), yet its keyframes
            # sit in the map through ORB links to the other camera's: their mapped ORB features are
            # carried to this frame by the flow of the tracks around them
            kf = int(keyframes[np.argmin(np.abs(keyframes - f))])
            p2d, pids = carry_features(tracks, kf, f, *anchors[kf])
            carried[f] = True
        if len(pids) < config.min_pnp_points:
            continue
        p3d = np.array([xyz[pid] for pid in pids])
        result = pycolmap.estimate_and_refine_absolute_pose(p2d, p3d, camera, estimation, refinement)
        if result is None:
            continue
        cam_from_world = result["cam_from_world"].matrix()
        T = np.eye(4)
        T[:3] = cam_from_world
        poses[f] = np.linalg.inv(T)
        inliers[f] = int(result["num_inliers"])
        depth[f] = float(np.median(np.linalg.norm(p3d - poses[f][:3, 3], axis=1)))
        used = np.asarray(result["inlier_mask"], bool)
        if not carried[f]:
            index = np.array(keep)[used]
            shutter.add(row_offsets(p2d[used], calib.height), point_flows(tracks, f)[index],
                        lens.project((p3d[used] - poses[f][:3, 3]) @ poses[f][:3, :3]) - p2d[used])
        if not carried[f]:  # a carried pose sat 15-26 mm off on our sessions with residuals that do not show it
            covariance[f] = pnp_covariance(lens, poses[f], p3d[used], p2d[used],
                                           np.array([point_cov[pid] for pid, u in zip(pids, used) if u]))
    points = np.array(list(xyz.values())) if xyz else np.zeros((0, 3))
    return LocalisedTrack(poses, inliers, float(reconstruction.compute_mean_reprojection_error()), points,
                          reconstruction.num_reg_images(), covariance, carried & np.isfinite(poses).all(axis=(1, 2)), shutter,
                          depth)


def carry_features(tracks: Tracks, kf: int, f: int, pixels: np.ndarray, ids: list, neighbours: int = 4,
                   reach: float = 0.05) -> tuple[np.ndarray, list]:
    """Keyframe kf's features at `pixels` moved to frame f by the displacement of the tracks both
    frames share (inverse-distance weighted over the `neighbours` nearest, each within `reach`
    image widths): (pixels in f (K, 2), their ids)."""
    from scipy.spatial import cKDTree

    shared, in_kf, in_f = np.intersect1d(tracks.ids[kf], tracks.ids[f], return_indices=True)
    if len(shared) < neighbours:
        return np.zeros((0, 2)), []
    at_kf = tracks.points[kf][in_kf].astype(np.float64)
    moved = tracks.points[f][in_f].astype(np.float64) - at_kf
    width = float(np.ptp(at_kf[:, 0])) or 1.0
    distance, nearest = cKDTree(at_kf).query(pixels, neighbours)
    near = distance[:, -1] <= reach * max(width, 1.0) / 0.8  # tracks span ~80 % of the image width
    weights = 1 / np.maximum(distance[near], 1e-3)
    shift = np.einsum("kn,knd->kd", weights, moved[nearest[near]]) / weights.sum(axis=1, keepdims=True)
    return pixels[near] + shift, [i for i, ok in zip(ids, near) if ok]
