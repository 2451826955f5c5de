"""UMI's published calibration files → this toolkit's calibration.yaml terms.

A calibration folder in UMI's forms (its repository ships them for a GoPro HERO9 + Max Lens Mod at
2.7K; a user's own calibration in the same forms works the same way):

    gopro_intrinsics_2_7k.json   OpenICC fisheye intrinsics (focal_length, principal_pt_x/y,
                                 radial_distortion_1..4, image_width/height)
    aruco_config.yaml            dictionary and marker_size_map (finger tags of gripper g: ids 6g, 6g+1)
    mask.json                    gripper and mirror polygons at `resolution` [h, w], for the left
                                 side of the image; UMI mirrors them for the right side
    gopro9_maxlens_imu.yaml      T_imu_cam (the camera in the IMU frame, row-major 4x4) and noise

UMI reads the intrinsics with fx = fy = focal_length (its `aspect_ratio` is not used), and so do we.
Its camera → TCP offset is a constant of its gripper: T_cam_tcp = [0, 0.086, 0.21965], no rotation.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml

from umi2robot.geometry import invert, matrix_to_pose7

UMI_T_CAM_TCP = [0.0, 0.086, 0.21965, 0.0, 0.0, 0.0, 1.0]
UMI_MAPPING_TAG_ID = 13
FILES = {"intrinsics": "gopro_intrinsics_2_7k.json", "aruco": "aruco_config.yaml", "mask": "mask.json",
         "imu": "gopro9_maxlens_imu.yaml"}


class CalibrationFilesError(ValueError):
    """A calibration file that is missing, malformed or made for another video; names the file."""


@dataclass(frozen=True)
class UmiCalibration:
    width: int  # of the images the intrinsics were made for
    height: int
    params: list[float]  # fx fy cx cy k1 k2 k3 k4 (COLMAP OPENCV_FISHEYE order)
    tag_dictionary: str
    tag_sizes: dict[int, float]  # id → edge (m); -1: the default size
    mask_polygons: list[np.ndarray]  # (K, 2) x, y at (width, height), left side of the image
    T_cam_imu: list[float] | None  # pose7, None without an IMU file
    imu_noise: dict | None

    def finger_tags(self, gripper: int) -> tuple[int, int]:
        return 6 * gripper, 6 * gripper + 1

    def tag_size(self, tag_id: int) -> float:
        return self.tag_sizes.get(tag_id, self.tag_sizes[-1])

    def for_video(self, width: int, height: int, source: str) -> tuple[list[float], list[np.ndarray]]:
        """Intrinsics and mask polygons for a video of width x height: the same images scaled, or a
        clear error when the video is not what the intrinsics were made for (UMI's users lost days to it)."""
        if width * self.height != height * self.width:
            raise CalibrationFilesError(
                f"{source}: the video is {width}x{height} but the intrinsics ({FILES['intrinsics']}) are for "
                f"{self.width}x{self.height}, another aspect ratio (another camera mode?); calibrate this mode or "
                "record in the calibrated one")
        s = width / self.width
        fx, fy, cx, cy, *k = self.params
        params = [fx * s, fy * s, (cx + 0.5) * s - 0.5, (cy + 0.5) * s - 0.5, *k]
        return params, [p * s for p in self.mask_polygons]

    def mask_image(self, width: int, height: int, source: str) -> np.ndarray:
        """255 where the scene is seen, 0 on the gripper and mirror polygons (both sides) and outside the lens."""
        import cv2

        _, polygons = self.for_video(width, height, source)
        mask = np.full((height, width), 255, np.uint8)
        for poly in polygons:
            mirrored = poly.copy()
            mirrored[:, 0] = width - 1 - mirrored[:, 0]
            for p in (poly, mirrored):
                cv2.fillPoly(mask, [np.round(p).astype(np.int32)], 0)
        return mask


def _load(path: Path, what: str):
    if not path.is_file():
        raise CalibrationFilesError(f"{path}: {what} file is missing")
    try:
        text = path.read_text()
        return json.loads(text) if path.suffix == ".json" else yaml.safe_load(text)
    except (OSError, UnicodeDecodeError, json.JSONDecodeError, yaml.YAMLError) as e:
        raise CalibrationFilesError(f"{path}: not readable as {what} ({str(e).splitlines()[0]})") from None


def load_umi_calibration(folder: str | Path) -> UmiCalibration:
    folder = Path(folder)
    intr_path = folder / FILES["intrinsics"]
    data = _load(intr_path, "intrinsics")
    try:
        if data["intrinsic_type"] != "FISHEYE":
            raise CalibrationFilesError(f"{intr_path}: intrinsic_type {data['intrinsic_type']!r}; only FISHEYE is read")
        i = data["intrinsics"]
        f = float(i["focal_length"])
        params = [f, f, float(i["principal_pt_x"]), float(i["principal_pt_y"])] + \
                 [float(i[f"radial_distortion_{k}"]) for k in range(1, 5)]
        width, height = int(data["image_width"]), int(data["image_height"])
    except (KeyError, TypeError, ValueError) as e:
        raise CalibrationFilesError(f"{intr_path}: not OpenICC fisheye intrinsics (missing or bad {e})") from None
    if not np.all(np.isfinite(params)) or f <= 0:
        raise CalibrationFilesError(f"{intr_path}: intrinsics must be finite with a positive focal length")
    aruco_path = folder / FILES["aruco"]
    aruco = _load(aruco_path, "ArUco configuration")
    try:
        sizes = {(-1 if k == "default" else int(k)): float(v) for k, v in aruco["marker_size_map"].items()}
        dictionary = str(aruco["aruco_dict"]["predefined"])
    except (KeyError, TypeError, ValueError, AttributeError) as e:
        raise CalibrationFilesError(f"{aruco_path}: needs aruco_dict.predefined and marker_size_map ({e})") from None
    mask_path = folder / FILES["mask"]
    mask = _load(mask_path, "gripper mask")
    try:
        mh, mw = (int(x) for x in mask["resolution"])
        scale = np.array([width / mw, height / mh])
        polygons = [np.asarray(mask[k], float) * scale for k in ("gripper_mask_pts", "mirror_mask_pts") if k in mask]
    except (KeyError, TypeError, ValueError) as e:
        raise CalibrationFilesError(f"{mask_path}: needs resolution [h, w] and polygon point lists ({e})") from None
    T_cam_imu, noise = None, None
    imu_path = folder / FILES["imu"]
    if imu_path.exists():
        imu = _load(imu_path, "camera-IMU calibration")
        try:
            T_imu_cam = np.asarray(imu["T_imu_cam"], float)
            assert T_imu_cam.shape == (4, 4)
            T_cam_imu = matrix_to_pose7(invert(T_imu_cam)).tolist()
            noise = {k: float(imu["imu_noise"][k]) for k in
                     ("accel_noise_density", "gyro_noise_density", "accel_random_walk", "gyro_random_walk", "rate")}
        except (KeyError, TypeError, ValueError, AssertionError) as e:
            raise CalibrationFilesError(f"{imu_path}: needs a 4x4 T_imu_cam and imu_noise densities ({e})") from None
    return UmiCalibration(width, height, params, dictionary, sizes, polygons, T_cam_imu, noise)
