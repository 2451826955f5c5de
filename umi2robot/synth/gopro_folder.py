"""`umi2robot synth --gopro OUT`: a synthetic session written as a UMI recording folder, the way
UMI's hardware leaves one, with its ground truth beside it.

    OUT/GX01<nnnn>.MP4                         one demo per camera (GPMF IMU, timecode, serial)
    OUT/gripper_calibration/GX02<nnnn>.MP4     per camera: fingers closed and opened in front of it
    OUT/mapping/GX03<nnnn>.MP4                 with config.mapping_seconds > 0: the first camera's slow
                                               sweep of the same scene (UMI's mapping video)
    OUT/calibration/                           UMI's forms: gopro_intrinsics_2_7k.json, aruco_config.yaml,
                                               gopro9_maxlens_imu.yaml, and mask.png (our synthetic gripper)
    OUT/cameras.yaml                           serial → side and gripper index
    OUT/ground_truth/                          as a synthetic session's, on the clock `import-umi` gives
                                               the session (the left camera's first frame at 0)

Tags follow UMI: gripper g's finger tags are ids 6g and 6g + 1, the 160 mm table tag is id 13.
The cameras' timecodes are their true start times rounded to a frame, as a QR-synchronised GoPro's
are; truth.yaml says what that rounding left between the two clocks.
"""

from __future__ import annotations

import json
import shutil
from dataclasses import asdict, replace
from datetime import datetime, timedelta, timezone
from fractions import Fraction
from pathlib import Path

import numpy as np
import yaml

from umi2robot.geometry import invert, pose7_to_matrix, read_tum, write_tum
from umi2robot.outputs import claim_output, remove_own
from umi2robot.session import write_csv
from umi2robot.synth.generate import T_CAM_IMU, SynthConfig, mapping_config, synthesize
from umi2robot.synth.gopro_files import write_gopro_mp4
from umi2robot.synth.imu import ImuNoise
from umi2robot.synth.motion import SIDES
from umi2robot.video import read_frames

BASE = datetime(2026, 1, 1, 10, 0, 0, tzinfo=timezone.utc)  # the demo's left camera starts here
UMI_TAGS = {"finger_tag_ids": {"left": (0, 1), "right": (6, 7)},
            "world_tag_spec": {"dictionary": "DICT_4X4_50", "id": 13, "size": 0.16}}
GRIPPER = {"left": 0, "right": 1}
IMU_RATE = 200.0
GOPRO_FPS = Fraction(60000, 1001)  # UMI's 2.7K mode
CALIBRATION_SECONDS = 4.0


def _serial(config: SynthConfig, side: str) -> str:
    return f"C33{config.seed:08d}{'L' if side == 'left' else 'R'}"


def _imu_on_video_clock(session: Path, side: str, first_frame: float, duration: float) -> np.ndarray:
    """The camera's IMU on a grid of 1/200 s from its first frame, as GoPro's parser times samples."""
    rows = np.loadtxt(session / f"cameras/{side}/imu.csv", delimiter=",", skiprows=1)
    t = np.arange(0.0, duration, 1 / IMU_RATE)
    own = rows[:, 0] - first_frame
    return np.column_stack([t] + [np.interp(t, own, rows[:, k]) for k in range(1, 7)])


def _write_calibration_files(folder: Path, session: Path, fps: Fraction, side: str) -> None:
    calib = yaml.safe_load((session / "calibration.yaml").read_text())["cameras"][side]
    fx, fy, cx, cy, *k = calib["params"]
    (folder / "gopro_intrinsics_2_7k.json").write_text(json.dumps({
        "image_width": calib["width"], "image_height": calib["height"], "intrinsic_type": "FISHEYE", "fps": float(fps),
        "intrinsics": {"focal_length": fx, "aspect_ratio": fy / fx, "principal_pt_x": cx, "principal_pt_y": cy,
                       **{f"radial_distortion_{i + 1}": v for i, v in enumerate(k)}, "skew": 0.0}}, indent=1))
    sizes = {"default": 0.16, **{i: 0.016 for ids in UMI_TAGS["finger_tag_ids"].values() for i in ids}}
    (folder / "aruco_config.yaml").write_text(yaml.safe_dump({"aruco_dict": {"predefined": "DICT_4X4_50"},
                                                              "marker_size_map": sizes}))
    shutil.copy2(session / calib["mask"], folder / "mask.png")
    (folder / "mask.json").write_text(json.dumps({"resolution": [calib["height"], calib["width"]]}))
    noise = asdict(ImuNoise())
    (folder / "gopro9_maxlens_imu.yaml").write_text(yaml.safe_dump({
        "T_imu_cam": invert(pose7_to_matrix(np.array(T_CAM_IMU))).tolist(),
        "imu_noise": {k: float(noise[k]) for k in ("accel_noise_density", "gyro_noise_density", "accel_random_walk",
                                                   "gyro_random_walk", "rate")}}))


def _shift_truth(src: Path, dst: Path, shift: float, camera_minus_session: dict[str, float], clock: str) -> None:
    """Ground truth onto the imported session's clock (t - shift)."""
    dst.mkdir()
    for path in sorted(src.iterdir()):
        if path.suffix == ".tum":
            t, pose7 = read_tum(path)
            write_tum(dst / path.name, t - shift, pose7)
        elif path.suffix == ".csv":
            header = path.read_text().splitlines()[0]
            rows = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
            rows[:, 0] -= shift
            write_csv(dst / path.name, header, rows, "%.9g")
    truth = yaml.safe_load((src / "truth.yaml").read_text())
    truth["time"] = f"all timestamps here are on the imported session's clock (the {clock} camera's first frame at 0)"
    truth["clock_offsets"] = {s: {"camera_minus_session": float(v)} for s, v in camera_minus_session.items()}
    (dst / "truth.yaml").write_text(yaml.safe_dump(truth, sort_keys=False))
    shutil.copy2(src / "calibration.yaml", dst / "calibration.yaml")


def synthesize_gopro(out: str | Path, config: SynthConfig = SynthConfig(), workers: int = 2, progress: bool = False,
                     overwrite: bool = False, fps: Fraction = GOPRO_FPS, keep_session: Path | None = None) -> Path:
    """The cameras run at `fps` (UMI records at 59.94), whatever `config.fps` says, and their frames
    are 4:3 (`config.resolution` high) unless `config.width` says otherwise. keep_session: where
    to keep the synthetic session the files were made from (a benchmark's baseline), else it goes."""
    out = claim_output(out, "synth-gopro", overwrite=overwrite, fresh=True)
    work = claim_output(out / ".render", "synth-gopro-work")
    # GoPro's 2.7K mode is 4:3 (2704x2028): the same lens circle, black margins left and right
    config = replace(config, **UMI_TAGS, fps=float(fps), width=config.width or 2 * round(config.resolution * 2 / 3))
    sides, clock = config.sides, config.sides[0]
    demo = synthesize(work / "demo", replace(config, mapping_seconds=0.0), workers=workers, progress=progress)
    calibration = synthesize(work / "calibration", replace(config, preset="gripper_calibration", mapping_seconds=0.0,
                                                           seconds=CALIBRATION_SECONDS, imu=False, seed=config.seed + 1),
                             workers=workers, progress=progress)
    raw = out
    (raw / "gripper_calibration").mkdir()
    (out / "calibration").mkdir()
    truth = yaml.safe_load((demo / "ground_truth/truth.yaml").read_text())
    first = {s: float(np.loadtxt(demo / f"cameras/{s}/frames.csv", delimiter=",", skiprows=1, max_rows=1)[1])
             for s in sides}
    # true time of each camera's first frame = its own clock minus its offset from true time
    true_first = {s: first[s] - truth["clock_offsets"][s]["camera_minus_true"] for s in sides}
    cameras = {}
    for side in sides:
        index = SIDES.index(side)
        delay = true_first[side] - true_first[clock]
        frames = sum(1 for _ in open(demo / f"cameras/{side}/frames.csv")) - 1
        imu = _imu_on_video_clock(demo, side, first[side], frames / float(fps))
        write_gopro_mp4(raw / f"GX01{index + 1:04d}.MP4", read_frames(demo / f"cameras/{side}/video.mp4"), fps,
                        BASE + timedelta(seconds=delay), _serial(config, side), imu)
        write_gopro_mp4(raw / "gripper_calibration" / f"GX02{index + 1:04d}.MP4",
                        read_frames(calibration / f"cameras/{side}/video.mp4"), fps, BASE - timedelta(minutes=5),
                        _serial(config, side))
        cameras[_serial(config, side)] = {"side": side, "gripper": GRIPPER[side]}
    if config.mapping_seconds > 0:
        sweep = synthesize(work / "mapping", mapping_config(config), workers=workers, progress=progress)
        (raw / "mapping").mkdir()
        write_gopro_mp4(raw / "mapping" / f"GX03{SIDES.index(clock) + 1:04d}.MP4",
                        read_frames(sweep / f"cameras/{clock}/video.mp4"), fps, BASE - timedelta(minutes=2),
                        _serial(config, clock))
    (out / "cameras.yaml").write_text(yaml.safe_dump(cameras, sort_keys=False))
    _write_calibration_files(out / "calibration", demo, fps, clock)
    rate = round(float(fps))
    residual = {}  # what the timecodes (to a frame) leave between each camera's clock and the session's
    for side in sides:
        delay = true_first[side] - true_first[clock]
        residual[side] = round(delay * rate) / rate - delay
    _shift_truth(demo / "ground_truth", out / "ground_truth", first[clock], residual, clock)
    if keep_session is not None:
        remove_own(keep_session)
        demo.rename(keep_session)
    remove_own(work)
    return out
