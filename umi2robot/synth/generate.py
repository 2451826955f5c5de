"""`synthesize`: write a complete synthetic UMI session plus exact ground truth.

Everything is derived from (seed, config), so the two cameras can render in separate processes
and the same seed gives identical files. Clocks: true time tau starts at 0; each camera stamps
its frames and IMU samples with its own clock, tau + offset, and its frames start at their own
phase. The session (annotation) clock is the left camera's; ground-truth files use it too.
"""

from __future__ import annotations

import json
import multiprocessing as mp
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import cv2
import numpy as np
import yaml
from scipy.spatial.transform import Rotation

from umi2robot.fisheye import Fisheye
from umi2robot.geometry import invert, pose7_to_matrix, write_tum
from umi2robot.outputs import claim_output, remove_own
from umi2robot.processes import exit_with_parent
from umi2robot.session import write_csv
from umi2robot.synth import textures
from umi2robot.synth.imu import ImuNoise, add_noise, true_imu
from umi2robot.synth.motion import SIDES, fold_motion, garments, gripper_calibration_motion, mapping_motion
from umi2robot.synth.render import FisheyeRenderer
from umi2robot.synth.scene import TAG_LAYER, GripperGeometry, build_scene, finger_quads, gripper_body, scene_mask
from umi2robot.video import VideoWriter

PRESETS = ("default", "fast", "textureless", "tag_occluded", "gripper_calibration", "mapping", "frozen_frames",
           "miscalibrated", "turns", "one_hand_still", "auto_exposure", "plain_wall", "rolling_shutter")
ROLLING_SHUTTER = {"readout_s": 0.015, "bands": 8}  # rolling_shutter: top to bottom row read 15 ms apart, drawn in 8 bands
# miscalibrated: calibration.yaml holds another unit's intrinsics (the renderer uses the true ones,
# kept in ground_truth/calibration.yaml): focal +0.8 %, principal point (+4, -3) px at 960 px, k1 +0.004
MISCALIBRATION = {"focal": 0.008, "principal_point_px_at_960": (4.0, -3.0), "k1": 0.004}
FROZEN_FRAMES = 15  # frozen_frames: this many frames of the left video repeat the one before them


def exposure_gain(config: "SynthConfig", side: str, t: np.ndarray) -> np.ndarray:
    """auto_exposure: each camera's image brightness x gain(t), swinging between 0.6x and 1.6x over a
    few seconds at its own phase (a camera adjusting as the view goes from bright to dark); 1 otherwise."""
    if config.preset != "auto_exposure":
        return np.ones_like(t)
    phase = np.random.default_rng([config.seed, 19, SIDES.index(side)]).uniform(0, 2 * np.pi)
    return np.exp(0.49 * np.sin(2 * np.pi * t / 3.0 + phase))
T_CAM_TCP = (0.0, 0.086, 0.21965, 0.0, 0.0, 0.0, 1.0)  # UMI's camera → TCP offset
T_CAM_IMU = (0.012, -0.008, -0.015, 0.0, 0.0, 0.7071067811865476, 0.7071067811865476)
THETA_MAX = np.deg2rad(86.0)  # the lens' image circle


@dataclass(frozen=True)
class SynthConfig:
    seed: int = 0
    seconds: float = 10.0
    resolution: int = 960  # image height (px)
    width: int = 0  # image width (px); 0: square. The lens circle spans the height either way
    preset: str = "default"
    imu: bool = True
    world_tag: bool = True
    fps: float = 29.97  # true frame rate; frames land on the fixed 30 Hz grid only after resampling
    world_tag_spec: dict = field(default_factory=lambda: {"dictionary": "DICT_4X4_50", "id": 0, "size": 0.16})
    finger_tag_ids: dict = field(default_factory=lambda: {"left": (1, 2), "right": (3, 4)})
    finger_tag_size: float = 0.016
    sides: tuple[str, ...] = SIDES  # the grippers recorded: both, or one (a one-gripper recording)
    mapping_seconds: float = 0.0  # > 0: the session also has a mapping video (a slow sweep of the same scene)
    # the grippers tapped together twice near the start (a sync gesture): a sharp impact and rebound
    # in both IMUs at the same instants; its displacement (under 1 mm) is not rendered
    sync_tap: bool = False
    # the task's table-top layout (garments, where the hands go) scaled about the table centre across
    # the table (x) and into it (y), heights kept: a workspace for a robot whose arms cover less (or
    # more) of the table than X2W's (TIAGo Pro's reach as wide, less deep: (1.0, 0.7))
    workspace_scale: tuple[float, float] = (1.0, 1.0)
    # every garment moved this far across the table, m (synth.motion.garments): the task family's
    # layout parameter (co-training's coverage experiment)
    garment_shift: float = 0.0

    def __post_init__(self):
        if self.preset not in PRESETS:
            raise ValueError(f"unknown preset {self.preset!r}; choose one of {', '.join(PRESETS)}")
        if not self.sides or len(set(self.sides)) != len(self.sides) or set(self.sides) - set(SIDES):
            raise ValueError(f"sides must be left, right or both, not {list(self.sides)}")
        object.__setattr__(self, "sides", tuple(s for s in SIDES if s in self.sides))  # always in SIDES order
        if self.seconds <= 0 or self.resolution < 64:
            raise ValueError("seconds must be positive and resolution at least 64 px")
        scale = self.workspace_scale
        if not isinstance(scale, (tuple, list)) or len(scale) != 2 or not all(0.3 <= v <= 2.0 for v in scale):
            raise ValueError(f"workspace_scale {self.workspace_scale} must be (across, into the table), each from 0.3 to 2")
        object.__setattr__(self, "workspace_scale", tuple(float(v) for v in self.workspace_scale))
        garments(self.garment_shift)  # raises for a shift out of range
        if self.width and not self.resolution <= self.width <= 4 * self.resolution:
            raise ValueError(f"width {self.width} must be 0 (square) or from the height ({self.resolution}) to 4x it")


def fisheye_for(resolution: int, width: int = 0) -> Fisheye:
    """A ~172 degree fisheye whose image circle spans an image `resolution` px high (a GoPro-like
    lens), centred in an image `width` px wide (0: square; GoPro's 4:3 leaves black on both sides)."""
    width = width or resolution
    k = (0.02, -0.01, 0.002, 0.0)
    probe = Fisheye(width, resolution, (1.0, 1.0, 0.0, 0.0, *k))
    f = (resolution / 2 - 4) / float(probe.distort(np.array(THETA_MAX)))
    return Fisheye(width, resolution, (f, f, (width - 1) / 2, (resolution - 1) / 2, *k))


def _clocks(config: SynthConfig) -> dict[str, dict[str, float]]:
    rng = np.random.default_rng([config.seed, 7])
    return {side: {"offset": float(rng.uniform(5.0, 60.0)), "phase": float(rng.uniform(0, 1 / config.fps))}
            for side in SIDES}


def _frame_times(config: SynthConfig, side: str) -> np.ndarray:
    """True times of one camera's frames, with a little jitter (its own oscillator)."""
    clock = _clocks(config)[side]
    n = int(np.floor((config.seconds - clock["phase"]) * config.fps)) + 1
    jitter = np.random.default_rng([config.seed, 11, SIDES.index(side)]).normal(0, 5e-5, n)
    return clock["phase"] + np.arange(n) / config.fps + jitter


def _motion(config: SynthConfig):
    if config.preset == "gripper_calibration":
        return gripper_calibration_motion(np.random.default_rng([config.seed, 3]), config.seconds)
    if config.preset == "mapping":
        return mapping_motion(np.random.default_rng([config.seed, 3]), config.seconds, config.sides[0])
    speed = 1.8 if config.preset == "fast" else 1.0
    board = (0.35 * config.seconds, 0.7 * config.seconds) if config.preset == "textureless" else None
    hands = config.preset if config.preset in ("turns", "one_hand_still") else "together"
    wall = (0.3 * config.seconds, 0.7 * config.seconds) if config.preset == "plain_wall" else None
    return fold_motion(np.random.default_rng([config.seed, 3]), config.seconds, speed, board, hands,
                       config.workspace_scale, wall, config.garment_shift)


def camera_poses(motion, side: str, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(T_world_tcp, T_world_cam, aperture) at true times t."""
    pos, rot, aperture = motion.hands[side].evaluate(t)
    T_world_tcp = np.zeros((len(t), 4, 4))
    T_world_tcp[:, :3, :3] = rot.as_matrix()
    T_world_tcp[:, :3, 3] = pos
    T_world_tcp[:, 3, 3] = 1
    return T_world_tcp, T_world_tcp @ invert(pose7_to_matrix(np.array(T_CAM_TCP))), aperture


def _calibration(config: SynthConfig, camera: Fisheye, geometry: GripperGeometry) -> dict:
    cams = {}
    for side in config.sides:
        cams[side] = {
            "model": "OPENCV_FISHEYE", "width": camera.width, "height": camera.height,
            "params": [float(p) for p in camera.params],
            "T_cam_tcp": list(T_CAM_TCP), "T_cam_imu": list(T_CAM_IMU),
            "finger_tags": {"dictionary": "DICT_4X4_50", "ids": list(config.finger_tag_ids[side]),
                            "size": config.finger_tag_size, "expected_depth": geometry.tag_depth,
                            "depth_tolerance": 0.008},
            "mask": f"cameras/{side}/mask.png",
            "finger_tag_spacing_closed": geometry.closed_spacing,
        }
        if config.imu:
            cams[side]["imu_noise"] = asdict(ImuNoise())
    out = {"cameras": cams}
    if config.world_tag:
        out["world_tag"] = dict(config.world_tag_spec)
    return out


class CameraRenderer:
    """Everything needed to render one camera's frames, deterministic from (config, side)."""

    def __init__(self, config: SynthConfig, side: str):
        cv2.setNumThreads(1)
        self.config, self.side = config, side
        self.camera = fisheye_for(config.resolution, config.width)
        self.geometry = GripperGeometry()
        quads = build_scene(np.random.default_rng([config.seed, 1]), config.world_tag_spec, config.preset,
                            config.seconds, config.workspace_scale, config.garment_shift)
        self.quads = quads if config.world_tag else [q for q in quads if q.layer != TAG_LAYER]
        self.motion = _motion(config)
        self.renderer = FisheyeRenderer(self.camera, THETA_MAX)
        self.body = gripper_body(self.camera, self.geometry).astype(np.uint8)
        self.body_rgb = textures.box_face(np.random.default_rng([config.seed, 5]), self.camera.height,
                                          self.camera.width) // 3
        self.tag_textures = tuple(textures.aruco_tag("DICT_4X4_50", i, cell_px=16) for i in config.finger_tag_ids[side])
        self.padding = textures.tag_padding_ratio("DICT_4X4_50")
        noise_rng = np.random.default_rng([config.seed, 13, SIDES.index(side)])
        lens = self.renderer.lens_mask[..., None]
        self.noise_bank = [(noise_rng.normal(0, 1.5, (self.camera.height, self.camera.width, 3)) * lens).astype(np.int16)
                           for _ in range(3)]
        self.times = _frame_times(config, side)

    def frame(self, k: int) -> np.ndarray:
        tau = self.times[k]
        if self.config.preset == "rolling_shutter":
            return self._finish(self._rolling(tau), tau, k)
        blur = self.config.preset == "fast"  # average sub-frames over an 8 ms exposure
        sub_times = tau + np.linspace(-0.004, 0.004, 4) if blur else np.array([tau])
        images = self._render_at(sub_times)
        img = images[0] if len(images) == 1 else np.mean(images, axis=0).astype(np.uint8)
        return self._finish(img, tau, k)

    def _render_at(self, times: np.ndarray) -> list[np.ndarray]:
        _, T_world_cam, aperture = camera_poses(self.motion, self.side, times)
        images = []
        for T, a, ts in zip(T_world_cam, aperture, times):
            fingers = finger_quads(self.geometry, float(a), self.tag_textures, self.config.finger_tag_size, self.padding)
            images.append(self.renderer.render(invert(T), self.quads + fingers, float(ts)))
        return images

    def _rolling(self, tau: float) -> np.ndarray:
        """Rows read out top to bottom over ROLLING_SHUTTER's readout, the frame's time at its middle
        row: drawn at `bands` + 1 instants, each row blended from the two nearest."""
        bands, readout = ROLLING_SHUTTER["bands"], ROLLING_SHUTTER["readout_s"]
        at = np.linspace(-0.5, 0.5, bands + 1)  # row position (0: middle) of each instant
        images = np.array(self._render_at(tau + at * readout), np.float32)
        row = (np.arange(self.camera.height) + 0.5) / self.camera.height - 0.5
        position = np.clip((row + 0.5) * bands, 0, bands - 1e-6)
        lower = position.astype(int)
        weight = (position - lower)[:, None, None]
        img = images[lower, np.arange(len(row))] * (1 - weight) + images[lower + 1, np.arange(len(row))] * weight
        return img.astype(np.uint8)

    def _finish(self, img: np.ndarray, tau: float, k: int) -> np.ndarray:
        cv2.copyTo(self.body_rgb, self.body, dst=img)
        if self.config.preset == "auto_exposure":
            img = cv2.convertScaleAbs(img, alpha=float(exposure_gain(self.config, self.side, np.array([tau]))[0]))
        return cv2.add(img, self.noise_bank[k % 3], dtype=cv2.CV_8U)


def frozen_frames(config: SynthConfig, side: str, frames: int) -> range:
    """The frames of a video that repeat the one before them (a capture glitch; preset frozen_frames:
    the left camera, from 45 % of the recording, while the hands move)."""
    if config.preset != "frozen_frames" or side != "left":
        return range(0)
    start = max(1, int(0.45 * frames))
    return range(start, min(frames, start + FROZEN_FRAMES))


TAP = {"duration": 0.012, "peak": 40.0}  # s, m/s^2: one period of a sine, impact then rebound (no net velocity)


def tap_times(config: SynthConfig) -> np.ndarray:
    """True times of the two sync taps (sync_tap): within the first 1.5 s, per seed."""
    first = float(np.random.default_rng([config.seed, 23]).uniform(0.3, 0.9))
    return np.array([first, first + 0.45])


def tap_impulse(config: SynthConfig, side: str, t: np.ndarray) -> np.ndarray:
    """(N, 3) specific force the taps add in an IMU's frame at true times t: the two grippers meet
    along their x axes, so the push is opposite on the two sides."""
    out = np.zeros((len(t), 3))
    for start in tap_times(config):
        phase = (t - start) / TAP["duration"]
        out[:, 0] += np.where((phase >= 0) & (phase < 1), TAP["peak"] * np.sin(2 * np.pi * phase), 0.0)
    return out if side == "left" else -out


def _render_in_child(out: Path, config: SynthConfig, side: str, counter) -> None:
    exit_with_parent()
    _render_camera(out, config, side, counter)


def _render_camera(out: Path, config: SynthConfig, side: str, counter=None) -> None:
    """Render and encode one camera's video; runs in its own process."""
    cam = CameraRenderer(config, side)
    frozen = frozen_frames(config, side, len(cam.times))
    with VideoWriter(out / "cameras" / side / "video.mp4", fps=30, codec="h264", crf=18) as writer:
        for k in range(len(cam.times)):
            if k not in frozen or k == frozen.start:
                image = cam.frame(k - 1 if k in frozen else k)  # a frozen stretch repeats the frame before it
            writer.write(image)
            if counter is not None:
                with counter.get_lock():
                    counter.value += 1
    mask = scene_mask(cam.camera, cam.geometry, cam.renderer.lens_mask, cam.body.astype(bool))
    cv2.imwrite(str(out / "cameras" / side / "mask.png"), mask)


def _write_metadata_and_truth(out: Path, config: SynthConfig) -> None:
    camera = fisheye_for(config.resolution, config.width)
    geometry = GripperGeometry()
    motion = _motion(config)
    clocks = _clocks(config)
    clock = config.sides[0]  # session clock = the left camera's (the only camera's, with one gripper)
    session_offset = clocks[clock]["offset"]
    gt = out / "ground_truth"
    cams_meta = []
    noise = ImuNoise()
    T_cam_imu = pose7_to_matrix(np.array(T_CAM_IMU))
    for side in config.sides:
        cam_dir = out / "cameras" / side
        times = _frame_times(config, side)
        own = times + clocks[side]["offset"]
        write_csv(cam_dir / "frames.csv", "frame_index,timestamp", np.column_stack([np.arange(len(times)), own]),
                   fmt=["%d", "%.9f"])
        T_world_tcp, T_world_cam, aperture = camera_poses(motion, side, times)
        session_t = times + session_offset
        write_tum(gt / f"{side}_tcp.tum", session_t, T_world_tcp)
        write_tum(gt / f"{side}_camera.tum", session_t, T_world_cam)
        write_csv(gt / f"{side}_aperture.csv", "timestamp,aperture", np.column_stack([session_t, aperture]))
        entry = {"name": f"synthcam-{side}-{config.seed}", "side": side, "video": f"cameras/{side}/video.mp4",
                 "timestamps": f"cameras/{side}/frames.csv"}
        if config.imu:
            imu_rng = np.random.default_rng([config.seed, 17, SIDES.index(side)])
            t_imu = imu_rng.uniform(0, 1 / noise.rate) + np.arange(0, config.seconds, 1 / noise.rate)

            def imu_pose(t, side=side):
                _, T_wc, _ = camera_poses(motion, side, t)
                T_wi = T_wc @ T_cam_imu
                return T_wi[:, :3, 3], Rotation.from_matrix(T_wi[:, :3, :3])

            truth = true_imu(imu_pose, t_imu)
            if config.sync_tap:
                truth["accel"] += tap_impulse(config, side, t_imu)
            acc, gyro, (bias_a, bias_g) = add_noise(imu_rng, truth["accel"], truth["gyro"], noise)
            write_csv(cam_dir / "imu.csv", "timestamp,ax,ay,az,gx,gy,gz",
                       np.column_stack([t_imu + clocks[side]["offset"], acc, gyro]))
            pose7 = np.column_stack([truth["position"], truth["rotation"].as_quat()])
            write_tum(gt / f"{side}_imu.tum", t_imu + session_offset, pose7)
            write_csv(gt / f"{side}_imu_truth.csv",
                       "timestamp,ax,ay,az,gx,gy,gz,vx,vy,vz,bax,bay,baz,bgx,bgy,bgz",
                       np.column_stack([t_imu + session_offset, truth["accel"], truth["gyro"], truth["velocity"],
                                        bias_a, bias_g]))
            entry["imu"] = f"cameras/{side}/imu.csv"
        cams_meta.append(entry)
    meta = {"format_version": 1, "session_id": f"synth-{config.preset}-{config.seed}", "cameras": cams_meta,
            "annotation_clock": clock, "synthetic": True}
    calibration = _calibration(config, camera, geometry)
    given = json.loads(json.dumps(calibration))
    if config.preset == "miscalibrated":
        for cam in given["cameras"].values():
            fx, fy, cx, cy, k1, *k = cam["params"]
            dx, dy = (d * config.resolution / 960 for d in MISCALIBRATION["principal_point_px_at_960"])
            f = 1 + MISCALIBRATION["focal"]
            cam["params"] = [fx * f, fy * f, cx + dx, cy + dy, k1 + MISCALIBRATION["k1"], *k]

    (out / "session.yaml").write_text(yaml.safe_dump(meta, sort_keys=False))
    (out / "calibration.yaml").write_text(yaml.safe_dump(given, sort_keys=False))
    def clip(segments):
        return [{"start": round(float(s + session_offset), 4),
                 "end": round(float(min(e, config.seconds) + session_offset), 4), "text": x}
                for s, e, x in segments if s < config.seconds - 0.1]
    (out / "annotations.yaml").write_text(yaml.safe_dump({"items": clip(motion.items), "steps": clip(motion.steps)},
                                                         sort_keys=False))
    truth_meta = {
        "note": "Ground truth of a synthetic session. No pipeline stage reads this folder.",
        "time": f"all timestamps here are in the session clock (the {clock} camera's clock)",
        "clock_offsets": {s: {"camera_minus_true": clocks[s]["offset"],
                              "camera_minus_session": clocks[s]["offset"] - session_offset} for s in config.sides},
        "world_tag_pose": [0, 0, 0, 0, 0, 0, 1],  # the world frame is the tag frame
        "frozen_frames": {s: [r.start, r.stop] for s in config.sides
                          if (r := frozen_frames(config, s, len(_frame_times(config, s))))},
        "imu_noise": asdict(noise) if config.imu else None,
        "config": json.loads(json.dumps(asdict(config))),
        "gripper": asdict(geometry),
    }
    (gt / "truth.yaml").write_text(yaml.safe_dump(truth_meta, sort_keys=False))
    (gt / "calibration.yaml").write_text(yaml.safe_dump(calibration, sort_keys=False))


def synthesize(out: str | Path, config: SynthConfig = SynthConfig(), workers: int = 2, progress: bool = False,
               render: bool = True, overwrite: bool = False) -> Path:
    """Write a synthetic session to `out` and return its path. An earlier synthetic session there is
    replaced; any other non-empty folder is refused (OutputError), see umi2robot.outputs.

    render=False writes the metadata and ground truth only (no videos): enough for retargeting."""
    out = claim_output(out, "synth", overwrite=overwrite, fresh=True)
    for side in config.sides:
        (out / "cameras" / side).mkdir(parents=True)
    (out / "ground_truth").mkdir()
    _write_metadata_and_truth(out, config)
    if not render:
        return out
    _render_all(out, config, workers, progress)
    if config.mapping_seconds > 0:
        _add_mapping_video(out, config, workers, progress)
    return out


def mapping_config(config: SynthConfig) -> SynthConfig:
    """The session's mapping video: the same scene (seed), swept slowly by its first camera."""
    return replace(config, preset="mapping", seconds=config.mapping_seconds, sides=config.sides[:1], imu=False,
                   mapping_seconds=0.0)


def _add_mapping_video(out: Path, config: SynthConfig, workers: int, progress: bool) -> None:
    side = config.sides[0]
    sweep = synthesize(out / ".mapping", mapping_config(config), workers, progress)
    (out / "mapping").mkdir()
    for name in ("video.mp4", "frames.csv"):
        (sweep / "cameras" / side / name).rename(out / "mapping" / name)
    remove_own(sweep)
    meta = yaml.safe_load((out / "session.yaml").read_text())
    meta["mapping"] = {"video": "mapping/video.mp4", "timestamps": "mapping/frames.csv", "camera": side}
    (out / "session.yaml").write_text(yaml.safe_dump(meta, sort_keys=False))


def _render_all(out: Path, config: SynthConfig, workers: int, progress: bool) -> None:
    total = sum(len(_frame_times(config, s)) for s in config.sides)
    ctx = mp.get_context("spawn")  # fork would inherit a parent's busy OpenCV thread pool and hang
    counter = ctx.Value("i", 0)
    if workers <= 1:
        jobs = []
        for side in config.sides:
            _render_camera(out, config, side, counter)
    else:
        jobs = [ctx.Process(target=_render_in_child, args=(out, config, side, counter)) for side in config.sides]
        for job in jobs:
            job.start()
    if progress and jobs:
        from rich.progress import Progress

        with Progress() as bar:
            task = bar.add_task(f"rendering {out.name}", total=total)
            while any(j.is_alive() for j in jobs):
                bar.update(task, completed=counter.value)
                jobs[0].join(0.2)
            bar.update(task, completed=counter.value)
    for job in jobs:
        job.join()
        if job.exitcode != 0:
            raise RuntimeError(f"rendering a camera of {out} failed (exit code {job.exitcode})")
