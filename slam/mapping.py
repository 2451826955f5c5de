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
    match_window: int = 6  # keyframes ahead that each keyframe is matched with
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
    """Incremental COLMAP map over the keyframes; returns (reconstruction, keyframe → image id), or (None, {})."""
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
            db.write_keypoints(image_id, tracks.points[kf].astype(np.float32))
            image_ids[kf] = image_id
        kfs = tracks.keyframes
        for a in range(len(kfs)):
            index_a = {int(t): i for i, t in enumerate(tracks.ids[kfs[a]])}
            for b in range(a + 1, min(len(kfs), a + 1 + config.match_window)):
                pairs = [(index_a[int(t)], j) for j, t in enumerate(tracks.ids[kfs[b]]) if int(t) in index_a]
                if len(pairs) >= config.min_matches:
                    db.write_matches(image_ids[kfs[a]], image_ids[kfs[b]], np.array(pairs, np.uint32))
        db.close()
        pycolmap.geometric_verification(db_path)
        options = pycolmap.IncrementalPipelineOptions()
        options.extract_colors = False
        options.ba_refine_focal_length = False
        options.ba_refine_principal_point = False
        options.ba_refine_extra_params = False
        options.num_threads = config.threads
        options.multiple_models = False
        (Path(work) / "sparse").mkdir()
        models = pycolmap.incremental_mapping(db_path, work, str(Path(work) / "sparse"), options)
    if not models:
        return None, {}
    best = max(models.values(), key=lambda r: r.num_reg_images())
    return best, image_ids


def localise(tracks: Tracks, calib: CameraCalibration, reconstruction, image_ids: dict[int, int],
             config: MappingConfig = MappingConfig()) -> LocalisedTrack:
    """PnP for every frame from its tracks with a triangulated 3D point."""
    import pycolmap

    track_point = {}  # track id → 3D point id
    for kf, image_id in image_ids.items():
        if image_id not in reconstruction.images or not reconstruction.images[image_id].has_pose:
            continue
        image = reconstruction.images[image_id]
        for j, p2d in enumerate(image.points2D):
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
