"""Keyframe map with COLMAP (pycolmap) from KLT tracks, then every frame localised by PnP.

Tracks become COLMAP keypoints and matches between nearby keyframes; COLMAP verifies them
geometrically (OPENCV_FISHEYE with the calibrated intrinsics, held fixed) and maps incrementally.
Every frame is then posed against the map from its tracks whose 3D point is known.
"""

from __future__ import annotations

import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from slam.frontend import Tracks
from umi2robot.session import CameraCalibration


@dataclass(frozen=True)
class MappingConfig:
    mapper: str = "global"  # GLOMAP (rotation averaging + global positioning), or "incremental"
    match_window: int = 6  # keyframes ahead that each keyframe is matched with
    loop_candidates: int = 2  # per keyframe: most similar distant keyframes tried for ORB links
    loop_min_similarity: float = 0.5  # thumbnail correlation
    loop_min_matches: int = 40
    loop_max_matches: int = 300  # the best ones by descriptor distance: enough for verification
    min_matches: int = 20
    min_pnp_points: int = 12
    pnp_max_error: float = 2.0  # px
    threads: int = 2


@dataclass
class LocalisedTrack:
    T_map_cam: np.ndarray  # (N, 4, 4), NaN where the frame could not be posed
    inliers: np.ndarray  # (N,) PnP inliers per frame
    reprojection_error: float  # mean over the map's observations (px)
    points3d: np.ndarray  # (M, 3) map points
    map_images: int


def colmap_camera(calib: CameraCalibration):
    import pycolmap

    camera = pycolmap.Camera(model="OPENCV_FISHEYE", width=calib.width, height=calib.height, params=calib.params)
    camera.has_prior_focal_length = True  # the intrinsics are calibrated: fisheye pairs need a focal prior
    return camera


def build_map(tracks: Tracks, calib: CameraCalibration, config: MappingConfig = MappingConfig()):
    """COLMAP map over the keyframes; returns (reconstruction, keyframe → image id), or (None, {})."""
    import pycolmap

    with tempfile.TemporaryDirectory() as work:
        db_path = str(Path(work) / "database.db")
        db = pycolmap.Database.open(db_path)
        camera_id = db.write_camera(colmap_camera(calib))
        sensor = pycolmap.sensor_t(pycolmap.SensorType.CAMERA, camera_id)
        rig = pycolmap.Rig()
        rig.add_ref_sensor(sensor)
        rig_id = db.write_rig(rig)
        image_ids = {}
        for kf in tracks.keyframes:
            image_id = db.write_image(pycolmap.Image(name=f"{kf:06d}", camera_id=camera_id))
            frame = pycolmap.Frame()
            frame.rig_id = rig_id
            frame.add_data_id(pycolmap.data_t(sensor, image_id))
            db.write_frame(frame)
            orb = tracks.orb_points[len(image_ids)] if tracks.orb_points else np.zeros((0, 2), np.float32)
            db.write_keypoints(image_id, np.vstack([tracks.points[kf], orb]).astype(np.float32))
            image_ids[kf] = image_id
        kfs = tracks.keyframes
        for a in range(len(kfs)):
            index_a = {int(t): i for i, t in enumerate(tracks.ids[kfs[a]])}
            for b in range(a + 1, min(len(kfs), a + 1 + config.match_window)):
                pairs = [(index_a[int(t)], j) for j, t in enumerate(tracks.ids[kfs[b]]) if int(t) in index_a]
                if len(pairs) >= config.min_matches:
                    db.write_matches(image_ids[kfs[a]], image_ids[kfs[b]], np.array(pairs, np.uint32))
        for a, b, pairs in loop_links(tracks, config):
            db.write_matches(image_ids[kfs[a]], image_ids[kfs[b]], pairs)
        db.close()
        pycolmap.geometric_verification(db_path)
        (Path(work) / "sparse").mkdir()
        if config.mapper == "global":
            options = pycolmap.GlobalPipelineOptions()
            ba = options.mapper.bundle_adjustment
            ba.refine_focal_length = ba.refine_principal_point = ba.refine_extra_params = False
            options.num_threads = config.threads
            models = pycolmap.global_mapping(db_path, work, str(Path(work) / "sparse"), options)
        else:
            options = pycolmap.IncrementalPipelineOptions()
            options.extract_colors = False
            options.ba_refine_focal_length = False
            options.ba_refine_principal_point = False
            options.ba_refine_extra_params = False
            options.num_threads = config.threads
            options.multiple_models = False
            models = pycolmap.incremental_mapping(db_path, work, str(Path(work) / "sparse"), options)
    if not models:
        return None, {}
    best = max(models.values(), key=lambda r: r.num_reg_images())
    return best, image_ids


def loop_links(tracks: Tracks, config: MappingConfig) -> list[tuple[int, int, np.ndarray]]:
    """ORB matches between keyframes far apart in time that look alike (the demonstration comes
    back to the same views): the long-range edges that stop the map from drifting.
    Returns (keyframe a, keyframe b, keypoint index pairs) with ORB indices after the KLT points."""
    import cv2

    if not tracks.thumbnails:
        return []
    thumbs = np.array([t.ravel() for t in tracks.thumbnails])
    similarity = thumbs @ thumbs.T / thumbs.shape[1]  # correlation of the normalised thumbnails
    matcher = cv2.BFMatcher(cv2.NORM_HAMMING)
    links, seen = [], set()
    n = len(thumbs)
    for a in range(n):
        far = [b for b in np.argsort(-similarity[a]) if abs(int(b) - a) > config.match_window]
        for b in far[: config.loop_candidates]:
            b = int(b)
            if similarity[a, b] < config.loop_min_similarity or (min(a, b), max(a, b)) in seen:
                continue
            seen.add((min(a, b), max(a, b)))
            da, db_ = tracks.orb_descriptors[a], tracks.orb_descriptors[b]
            if len(da) < 2 or len(db_) < 2:
                continue
            good = [m for m, m2 in (p for p in matcher.knnMatch(da, db_, k=2) if len(p) == 2)
                    if m.distance < 0.8 * m2.distance]
            if len(good) < config.loop_min_matches:
                continue
            good = sorted(good, key=lambda m: m.distance)[: config.loop_max_matches]
            offset_a, offset_b = len(tracks.points[tracks.keyframes[a]]), len(tracks.points[tracks.keyframes[b]])
            pairs = np.array([(m.queryIdx + offset_a, m.trainIdx + offset_b) for m in good], np.uint32)
            links.append((a, b, pairs) if a < b else (b, a, pairs[:, ::-1].copy()))
    return links


def localise(tracks: Tracks, calib: CameraCalibration, reconstruction, image_ids: dict[int, int],
             config: MappingConfig = MappingConfig()) -> LocalisedTrack:
    """PnP for every frame from its tracks with a triangulated 3D point."""
    import pycolmap

    track_point = {}  # track id → 3D point id
    for kf, image_id in image_ids.items():
        if image_id not in reconstruction.images or not reconstruction.images[image_id].has_pose:
            continue
        image = reconstruction.images[image_id]
        klt = len(tracks.ids[kf])  # keypoints after these are the keyframe's ORB loop features
        for j, p2d in enumerate(image.points2D[:klt]):
            if p2d.has_point3D():
                track_point[int(tracks.ids[kf][j])] = p2d.point3D_id
    xyz = {pid: p.xyz for pid, p in reconstruction.points3D.items()}
    camera = colmap_camera(calib)
    n = len(tracks.ids)
    poses = np.full((n, 4, 4), np.nan)
    inliers = np.zeros(n, int)
    estimation = pycolmap.AbsolutePoseEstimationOptions()
    estimation.ransac.max_error = config.pnp_max_error
    refinement = pycolmap.AbsolutePoseRefinementOptions()
    refinement.refine_focal_length = False
    refinement.refine_extra_params = False
    for f in range(n):
        keep = [i for i, t in enumerate(tracks.ids[f]) if int(t) in track_point]
        if len(keep) < config.min_pnp_points:
            continue
        p2d = tracks.points[f][keep].astype(np.float64)
        p3d = np.array([xyz[track_point[int(tracks.ids[f][i])]] for i in keep])
        result = pycolmap.estimate_and_refine_absolute_pose(p2d, p3d, camera, estimation, refinement)
        if result is None:
            continue
        cam_from_world = result["cam_from_world"].matrix()
        T = np.eye(4)
        T[:3] = cam_from_world
        poses[f] = np.linalg.inv(T)
        inliers[f] = int(result["num_inliers"])
    points = np.array(list(xyz.values())) if xyz else np.zeros((0, 3))
    return LocalisedTrack(poses, inliers, float(reconstruction.compute_mean_reprojection_error()), points,
                          reconstruction.num_reg_images())
