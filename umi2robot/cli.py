"""`umi2robot`: one verb per job. Heavy imports happen inside the verbs so `--help` is instant."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer

from cotrain.config import PRESETS  # dataclasses only: the presets the help names

app = typer.Typer(
    help="Turn UMI handheld-gripper sessions into robot training data and co-train XR-2 policies.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)


def _fail(message: str) -> None:
    typer.secho(f"error: {message}", fg=typer.colors.RED, err=True)
    raise typer.Exit(code=1)


def _config_option():
    return typer.Option(None, "--config", help="Pipeline settings, YAML (umi2robot.pipeline.PipelineConfig; "
                                               "examples/pipeline.yaml); the flags and --set override it.")


def _set_option():
    return typer.Option([], "--set", help="key.path=value over the pipeline settings, e.g. "
                                          "--set slam.max_gap=5; repeatable.")


def _pipeline_config(path: Optional[Path], overrides: list[str], flags: dict):
    """The file, then the flags that were given (None: not given), then --set."""
    import json

    from umi2robot.config_files import ConfigError
    from umi2robot.pipeline import load_pipeline_config

    given = [f"{key}={json.dumps(value)}" for key, value in flags.items() if value is not None]
    try:
        return load_pipeline_config(path, given + list(overrides))
    except ConfigError as e:
        _fail(str(e))


@app.command()
def validate(
    session: Path = typer.Argument(..., help="Session folder (see docs/session_format.md)."),
    skip_video: bool = typer.Option(False, "--skip-video", help="Do not open the videos (faster; no frame-count check)."),
) -> None:
    """Check a UMI session folder and list every problem found."""
    from umi2robot.session import validate_session

    problems = validate_session(session, check_video=not skip_video)
    if problems:
        typer.secho(f"{session}: {len(problems)} problem(s)", fg=typer.colors.RED, err=True)
        for p in problems:
            typer.echo(f"  - {p}", err=True)
        raise typer.Exit(code=1)
    typer.secho(f"{session}: valid session", fg=typer.colors.GREEN)


embodiment_app = typer.Typer(help="Embodiment YAMLs: start one from a URDF, check one.", no_args_is_help=True)
app.add_typer(embodiment_app, name="embodiment")


@embodiment_app.command("init")
def embodiment_init(
    urdf: Path = typer.Argument(..., help="The robot's URDF (meshes by package:// need ROS_PACKAGE_PATH)."),
    left_tcp: Optional[str] = typer.Option(None, help="URDF link the left UMI TCP goes on."),
    right_tcp: Optional[str] = typer.Option(None, help="URDF link the right UMI TCP goes on."),
    out: Path = typer.Option(..., "--out", help="Embodiment YAML to write (must not exist)."),
    name: Optional[str] = typer.Option(None, help="Embodiment name (default: the URDF's file name)."),
    samples: int = typer.Option(3000, help="Random configurations sampled for the collision pairs."),
) -> None:
    """Start an embodiment YAML from a URDF: arms, grippers, mimic joints, wheels and base, cameras,
    a home pose by IK and collision pairs by sampling; what it assumed is marked in the file."""
    from retarget.embodiment_init import init_embodiment, write_embodiment_yaml
    from umi2robot.embodiment import EmbodimentError

    tcp = {s: link for s, link in (("left", left_tcp), ("right", right_tcp)) if link}
    if not tcp:
        _fail("name the TCP link of at least one hand: --left-tcp LINK and/or --right-tcp LINK")
    if not urdf.is_file():
        _fail(f"{urdf}: no such URDF file")
    try:
        spec, notes = init_embodiment(urdf, tcp, name, samples)
        written = write_embodiment_yaml(spec, notes, out, urdf)
    except (ValueError, EmbodimentError, FileExistsError, OSError) as e:
        _fail(str(e))
    typer.echo(f"wrote {written}: {len(spec['joints'])} joints, {len(spec['wheels'])} wheels ({spec['base']['type']} "
               f"base), {len(spec['collision_pairs'])} collision pairs")
    for note in notes:
        typer.echo(f"  {note}")
    typer.echo(f"check it: umi2robot embodiment validate {written}")


@embodiment_app.command("validate")
def embodiment_validate(
    path: Path = typer.Argument(..., help="An embodiment YAML."),
) -> None:
    """Check an embodiment YAML against its URDF and its home pose: limits, clearance, both TCPs."""
    from umi2robot.collision import min_collision_distance
    from umi2robot.embodiment import EmbodimentError, load_embodiment
    from umi2robot.robot_model import load_robot_model

    try:
        emb = load_embodiment(path)
        robot = load_robot_model(emb)
    except (EmbodimentError, ValueError) as e:
        _fail(str(e))
    home = emb.home_vector()
    lower, upper, revolute = emb.joint_limits()
    near = [j for j, q, lo, hi, r in zip(emb.joints, home, lower, upper, revolute) if r and min(q - lo, hi - q) < 0.05]
    problems = [f"home puts {', '.join(near)} within 0.05 rad of a limit"] if near else []
    if robot.collision_model.collisionPairs:
        distance, pair = min_collision_distance(robot, robot.q_from_joints(home))
        if distance < 0.011:
            problems.append(f"at home {pair[0]} and {pair[1]} are {distance * 100:.1f} cm apart (under 1.1 cm)")
    typer.echo(f"{path}: valid ({len(emb.joints)} joints, {emb.action.dim}-D actions, {emb.state.dim}-D states, "
               f"{len(emb.spec.collision_pairs)} collision pairs, {len(emb.mimics)} mimic joints followed)")
    for p in problems:
        typer.echo(f"  warning: {p}")


@app.command()
def robot(
    name: str = typer.Argument("x2w", help="Shipped robot name (x2w, dualarm) or an embodiment YAML path."),
    json_out: bool = typer.Option(False, "--json", help="Print machine-readable JSON."),
) -> None:
    """Show an embodiment: URDF, joints, cameras and the action/state layouts."""
    import json

    from umi2robot.embodiment import EmbodimentError, load_embodiment

    try:
        emb = load_embodiment(name)
    except EmbodimentError as e:
        _fail(str(e))
    layouts = {
        label: [{"block": b.name, "start": b.start, "size": len(b.items)} for b in layout.blocks]
        for label, layout in (("action", emb.action), ("state", emb.state))
    }
    if json_out:
        info = {"name": emb.name, "urdf": str(emb.urdf_path), "joints": emb.joints, "wheels": emb.wheels,
                "cameras": emb.spec.cameras, "action_dim": emb.action.dim, "state_dim": emb.state.dim,
                "action_names": list(emb.action.names), "state_names": list(emb.state.names), "layouts": layouts}
        typer.echo(json.dumps(info, indent=2))
        return
    typer.echo(f"{emb.name}: {len(emb.joints)} joints + {len(emb.wheels)} wheels, URDF {emb.urdf_path}")
    typer.echo(f"cameras: {', '.join(f'{k}={v}' for k, v in emb.spec.cameras.items())}")
    for label, blocks in layouts.items():
        dim = emb.action.dim if label == "action" else emb.state.dim
        parts = ", ".join(f"{b['block']}[{b['start']}:{b['start'] + b['size']}]" for b in blocks)
        typer.echo(f"{label} ({dim}): {parts}")


@app.command()
def synth(
    out_dir: Path = typer.Argument(..., help="Folder to write the session into: new, empty, or an earlier synthetic session (replaced)."),
    seed: int = typer.Option(0, help="Random seed: same seed, same files."),
    seconds: float = typer.Option(10.0, help="Session length in seconds."),
    resolution: int = typer.Option(960, help="Image height in pixels (960 is the real UMI crop); square, or 4:3 with --gopro."),
    preset: str = typer.Option("default", help="Scene/motion preset: default, fast (motion blur), textureless, tag_occluded, gripper_calibration, mapping (a slow sweep of the scene), frozen_frames (15 repeated frames in the left video), miscalibrated (calibration.yaml has another unit's intrinsics), turns (the hands take turns), one_hand_still (the right hand steadies), auto_exposure (each image's brightness swings 0.6x-1.6x), plain_wall (the right camera looks across the room at a bare wall for 2 s), rolling_shutter (rows read top to bottom over 15 ms)."),
    imu: bool = typer.Option(True, "--imu/--no-imu", help="Write the 200 Hz IMU streams."),
    world_tag: bool = typer.Option(True, "--world-tag/--no-world-tag", help="Put the 160 mm world tag on the table."),
    workers: int = typer.Option(2, help="Processes (one camera each at most)."),
    overwrite: bool = typer.Option(False, "--overwrite", help="Replace another umi2robot output in OUT_DIR (never a folder umi2robot did not write)."),
    gopro: bool = typer.Option(False, "--gopro", help="Write it as a UMI recording folder (GoPro MP4s with GPMF IMU and timecodes, "
                                                       "gripper-calibration videos, UMI-style calibration files, cameras.yaml) for import-umi."),
    grippers: str = typer.Option("both", "--grippers", help="both, or left / right: a one-gripper recording (one camera)."),
    mapping: Optional[float] = typer.Option(None, "--mapping", help="Seconds of a mapping video (a slow sweep of the same scene "
                                                                    "by the first camera) to add; 0: none. Default: 8 with --gopro, else 0."),
    sync_tap: bool = typer.Option(False, "--sync-tap", help="Tap the grippers together twice in the first 1.5 s: an impact both "
                                                            "IMUs feel, which slam uses to set the clocks when nothing else can."),
    garment_shift: float = typer.Option(0.0, "--garment-shift", help="Every garment moved this far across the table, m "
                                        "(-0.2 to 0.2; + is the demonstrator's right) (default: 0)."),
) -> None:
    """Render a synthetic UMI session (bimanual, or one gripper) with exact ground truth (in OUT_DIR/ground_truth)."""
    import time

    from umi2robot.outputs import OutputError
    from umi2robot.synth.generate import SynthConfig, synthesize
    from umi2robot.synth.gopro_folder import synthesize_gopro

    try:
        if grippers not in ("both", "left", "right"):
            raise ValueError(f"--grippers {grippers!r}: use both, left or right")
        config = SynthConfig(seed=seed, seconds=seconds, resolution=resolution, preset=preset, imu=imu,
                             world_tag=world_tag, sides=("left", "right") if grippers == "both" else (grippers,),
                             mapping_seconds=(8.0 if gopro else 0.0) if mapping is None else mapping, sync_tap=sync_tap,
                             garment_shift=garment_shift)
    except ValueError as e:
        _fail(str(e))
    start = time.perf_counter()
    try:
        (synthesize_gopro if gopro else synthesize)(out_dir, config, workers=workers, progress=True, overwrite=overwrite)
    except OutputError as e:
        _fail(str(e))
    width = 2 * round(resolution * 2 / 3) if gopro else resolution
    typer.echo(f"wrote {out_dir} ({seconds:g} s, {width}x{resolution}, preset {preset}) "
               f"in {time.perf_counter() - start:.1f} s")


@app.command("import-umi")
def import_umi(
    raw_dir: Path = typer.Argument(..., help="A UMI recording folder: GoPro MP4 files of both cameras (and gripper_calibration/ videos)."),
    out: Path = typer.Option(..., "--out", help="Folder for the sessions (one per demo recorded by both cameras)."),
    cameras: Optional[Path] = typer.Option(None, "--cameras", help="cameras.yaml: SERIAL: {side: left, gripper: 0}. Default: RAW_DIR/cameras.yaml."),
    calibration: Optional[Path] = typer.Option(None, "--calibration", help="Folder with UMI's calibration files (intrinsics JSON, "
                                                                            "aruco_config.yaml, mask.json, gopro9_maxlens_imu.yaml). Default: RAW_DIR/calibration."),
    annotations: Optional[Path] = typer.Option(None, "--annotations", help="YAML or CSV of item/step segments (start, end, text, "
                                                                           "level[, video]): seconds into a video, or absolute ISO times."),
    resolution: int = typer.Option(0, help="0 links the videos as they are; N re-encodes their centred square at N x N px "
                                             "(intrinsics and mask changed to match; e.g. 960)."),
    overwrite: bool = typer.Option(False, "--overwrite", help="Replace another umi2robot output in OUT (never a folder umi2robot did not write)."),
) -> None:
    """Turn a folder of GoPro recordings into sessions: IMU from GPMF, clocks from timecodes, calibration from UMI's files."""
    if resolution < 0 or 0 < resolution < 64:
        _fail(f"--resolution {resolution}: give 0 (keep the videos) or at least 64 px")
    sessions = _import_raw(raw_dir, out, cameras, calibration, overwrite, annotations, resolution)
    typer.echo(f"wrote {len(sessions)} session(s) into {out}; check them with `umi2robot validate`")


def _import_raw(raw_dir: Path, out: Path, cameras: Optional[Path] = None, calibration: Optional[Path] = None,
                overwrite: bool = False, annotations: Optional[Path] = None, resolution: int = 0) -> list[Path]:
    """import-umi's work, also what convert does with a recording folder; says what became what."""
    from slam.gripper_range import tag_pair_rates
    from umi2robot.outputs import OutputError, check_output
    from umi2robot.umi_files import CalibrationFilesError, load_umi_calibration
    from umi2robot.umi_import import UmiImportError, cameras_from_tags, plan_import, read_annotations, read_cameras, scan, write_sessions

    cameras = cameras or (raw_dir / "cameras.yaml" if (raw_dir / "cameras.yaml").exists() else None)
    calibration = calibration or raw_dir / "calibration"
    try:
        check_output(out, "import-umi", overwrite)
        calib = load_umi_calibration(calibration)
        recordings, unreadable = scan(raw_dir)
        if cameras is not None:
            by_serial, source = read_cameras(cameras), str(cameras)
        else:
            by_serial, evidence = cameras_from_tags(
                recordings, lambda clip: tag_pair_rates(clip.path, len(clip.frame_times), calib.tag_dictionary))
            source = "the finger tags each camera sees"
            for line in evidence:
                typer.echo(line)
        plan = plan_import(recordings, by_serial, source)
        plan.problems[:0] = unreadable
        segments = read_annotations(annotations) if annotations is not None else None
        closed = {side: _closed_spacing(plan, calib, side) for side in plan.cameras}
    except (UmiImportError, CalibrationFilesError, OutputError, ValueError) as e:
        _fail(str(e))
    for side, camera in plan.cameras.items():
        typer.echo(f"{side}: camera {camera.serial} (from {source}), gripper {camera.gripper}, closed finger-tag "
                   f"spacing {1000 * closed[side][0]:.1f} mm ({closed[side][1]})")
    for problem in plan.problems:
        typer.secho(f"  left out: {problem}", fg=typer.colors.YELLOW, err=True)
    for pair in plan.demos:
        for clip in pair.values():
            if clip.timecode is None:
                typer.secho(f"  {clip.path}: no timecode; its start is the creation time, good to ~"
                            f"{clip.start_uncertainty_s:.0f} s (slam still aligns the clocks from the motion)",
                            fg=typer.colors.YELLOW, err=True)
    if not plan.demos:
        _fail(f"{raw_dir}: no demo was recorded by both cameras" if len(plan.cameras) > 1 else f"{raw_dir}: no demo video")
    mask = calibration / "mask.png" if (calibration / "mask.png").exists() else None
    try:
        sessions = write_sessions(plan, calib, closed, out, mask, segments, resolution)
    except (UmiImportError, CalibrationFilesError, OutputError, ValueError) as e:
        _fail(str(e))
    for pair, folder in zip(plan.demos, sessions):
        typer.echo(" + ".join(clip.path.name for clip in pair.values()) + f" → {folder}")
    return sessions


def _closed_spacing(plan, calib, side: str) -> tuple[float, str]:
    """The closed finger-tag spacing: from cameras.yaml, else measured in the side's calibration video."""
    from slam.gripper_range import spacing_range
    from umi2robot.fisheye import Fisheye
    from umi2robot.session import FingerTags
    from umi2robot.umi_import import UmiImportError, finger_tag_spec

    camera = plan.cameras[side]
    if camera.closed_spacing is not None:
        return camera.closed_spacing, "cameras.yaml"
    clip = plan.calibration_videos.get(side)
    if clip is None:
        raise UmiImportError(f"no gripper-calibration video for the {side} camera ({camera.serial}): record one "
                             "(fingers closed and opened) or give finger_tag_spacing_closed in cameras.yaml")
    video = clip.path
    params, _ = calib.for_video(clip.width, clip.height, str(video))
    tags = FingerTags(**finger_tag_spec(calib, camera))
    measured = spacing_range(video, Fisheye(clip.width, clip.height, tuple(params)), tags)
    return measured.closed, f"measured in {video.name}: {measured.frames_measured}/{measured.frames} frames, " \
                            f"open {1000 * measured.open:.1f} mm"


@app.command()
def slam(
    session_dir: Path = typer.Argument(..., help="Session folder (see docs/session_format.md)."),
    out: Path = typer.Option(Path("slam_out"), "--out", help="Output folder: new, empty, or an earlier slam output."),
    config: Optional[Path] = _config_option(),
    overrides: list[str] = _set_option(),
    workers: int = typer.Option(2, help="Processes (one camera each at most)."),
    verbose: bool = typer.Option(False, "--verbose", help="Show COLMAP's own log lines."),
    overwrite: bool = typer.Option(False, "--overwrite", help="Replace another umi2robot output in OUT (never a folder umi2robot did not write)."),
) -> None:
    """Recover both grippers' metric TCP trajectories and apertures from the wrist videos."""
    import json

    from slam.pipeline import run_slam
    from umi2robot.outputs import OutputError
    from umi2robot.session import SessionError

    settings = _pipeline_config(config, overrides, {})
    try:
        report = run_slam(session_dir, out, settings.slam, workers=workers, verbose=verbose, overwrite=overwrite).report
    except (SessionError, OutputError) as e:
        _fail(str(e))
    for side, g in report["grippers"].items():
        if g["failure"]:
            typer.secho(f"{side}: FAILED: {g['failure']}", fg=typer.colors.RED, err=True)
        else:
            typer.echo(f"{side}: {g['frames_posed']}/{g['video_frames']} frames posed in the {g['map']} map, "
                       f"scale from {g['scale_source']} "
                       f"(±{100 * g['scale_uncertainty']:.2f} %), reprojection {g['reprojection_error_px']:.2f} px, "
                       f"aperture seen in {100 * g['aperture_detection_rate']:.0f} % of frames")
    tums = ", ".join(f"{side}.tum" for side in report["grippers"])
    typer.echo(f"clock offsets {json.dumps(report['time_offset_s'])}; {report['seconds']:.1f} s; wrote {out}/{tums}, "
               "grippers.csv, report.json")
    if any(g["failure"] for g in report["grippers"].values()):
        raise typer.Exit(code=2)


@app.command("retarget")
def retarget_cmd(
    traj_dir: Path = typer.Argument(..., help="slam output (left.tum, right.tum, grippers.csv) or a synthetic session's ground_truth/."),
    robot: Optional[str] = typer.Option(None, "--robot", help="Shipped robot (x2w, dualarm) or an embodiment YAML (default: x2w)."),
    out: Path = typer.Option(Path("retarget_out"), "--out", help="Output folder: new, empty, or an earlier retarget output."),
    config: Optional[Path] = _config_option(),
    overrides: list[str] = _set_option(),
    self_collisions: Optional[bool] = typer.Option(None, "--self-collisions/--no-self-collisions",
                                                   help="Avoid self-collision on the embodiment's curated pairs (1 cm margin; default: on)."),
    table_height: Optional[float] = typer.Option(None, help="Height (m) of the UMI world's z = 0 (the table tag) above the robot's floor (default: 0.75)."),
    overwrite: bool = typer.Option(False, "--overwrite", help="Replace another umi2robot output in OUT (never a folder umi2robot did not write)."),
) -> None:
    """Map both gripper trajectories through whole-body IK onto robot actions and states, with a feasibility report."""
    from retarget.pipeline import write_result
    from umi2robot.embodiment import EmbodimentError
    from umi2robot.outputs import OutputError, check_output
    from umi2robot.pipeline import SessionFailed, retarget_trajectory, retargeter_for
    from umi2robot.trajectory import load_trajectory

    settings = _pipeline_config(config, overrides, {"robot": robot, "retarget.solver.self_collisions": self_collisions,
                                                    "retarget.placement.table_height": table_height})
    try:
        check_output(out, "retarget", overwrite)  # before the solve: a refused folder costs nothing
        trajectory = load_trajectory(traj_dir)
        retargeter = retargeter_for(settings)
    except (EmbodimentError, FileNotFoundError, ValueError, OutputError) as e:
        _fail(str(e))
    typer.echo(f"retargeting {len(trajectory)} frames ({trajectory.t[-1] - trajectory.t[0]:.1f} s) "
               f"onto {retargeter.embodiment.name}" if len(trajectory) else "retargeting an empty trajectory")
    try:
        result = retarget_trajectory(trajectory, settings, retargeter)
    except SessionFailed as e:
        _fail(f"{traj_dir}: {e}")
    write_result(result, out, traj_dir, overwrite=overwrite)
    typer.echo((out / "summary.txt").read_text(), nl=False)
    typer.echo(f"wrote {out}/episode.parquet, report.json, summary.txt")


@app.command()
def convert(
    sessions: list[Path] = typer.Argument(..., help="Session folders (see docs/session_format.md), or UMI recording folders of GoPro MP4s (imported first, into OUT.work/imported), or one UMI replay buffer (dataset.zarr.zip)."),
    out: Path = typer.Option(..., "--out", help="Dataset folder (LeRobot); its work folder is OUT.work."),
    config: Optional[Path] = _config_option(),
    overrides: list[str] = _set_option(),
    robot: Optional[str] = typer.Option(None, "--robot", help="Shipped robot (x2w, dualarm) or an embodiment YAML (default: x2w)."),
    workers: int = typer.Option(2, help="Sessions converted at the same time."),
    executor: str = typer.Option("local", help="local (a process pool) or ray."),
    address: Optional[str] = typer.Option(None, help="Ray cluster address (default: start a local Ray instance)."),
    dataset_format: Optional[str] = typer.Option(None, "--format", help="v3 (LeRobot v3.0, the default) or v2.1 (what openpi reads)."),
    resolution: Optional[int] = typer.Option(None, help="Square image size of the stored videos; 0 (the default) keeps the sessions' (e.g. 960)."),
    codec: Optional[str] = typer.Option(None, help="Video codec: av1 (what LeRobot writes; the default) or h264."),
    from_ground_truth: bool = typer.Option(False, "--from-ground-truth",
                                           help="Synthetic sessions: use ground_truth/ instead of running slam (= --set trajectory=ground_truth)."),
    min_frames: Optional[int] = typer.Option(None, help="Episode pieces shorter than this are dropped (default: 24)."),
    task: Optional[str] = typer.Option(None, help="Task text for sessions without annotated items (default: bimanual manipulation)."),
    verbose: bool = typer.Option(False, "--verbose", help="Show COLMAP's own log lines."),
    umi_side: str = typer.Option("right", "--umi-side", help="UMI replay buffer of one gripper: the arm it drives (left or right)."),
    umi_fps: float = typer.Option(60000 / 1001, "--umi-fps", help="UMI replay buffer: the rate its rows were recorded at "
                                                                   "(it stores no times; UMI's GoPros: 59.94)."),
    ee_spec: Optional[Path] = typer.Option(None, "--ee-spec", help="The path is a LeRobot dataset of end-effector poses: this "
                                                                   "YAML names its position, rotation, width and image "
                                                                   "features (see umi2robot/ee_dataset.py)."),
) -> None:
    """Convert many UMI sessions (or UMI recording folders of GoPro files, or one of UMI's replay buffers,
    dataset.zarr.zip) into one LeRobot dataset; re-run to resume."""
    from umi2robot.convert.batch import work_dir
    from umi2robot.convert.cli_view import run_convert
    from umi2robot.outputs import OutputError, claim_output
    from umi2robot.pipeline import RunSettings

    if executor not in ("local", "ray"):
        _fail(f"--executor {executor!r}: use local or ray")
    settings = _pipeline_config(config, overrides, {
        "robot": robot, "trajectory": "ground_truth" if from_ground_truth else None, "dataset.format": dataset_format,
        "video.resolution": resolution, "video.codec": codec, "episodes.min_frames": min_frames,
        "episodes.default_task": task})
    from umi2robot.convert.pose_source import is_replay_buffer

    if ee_spec is not None or any(is_replay_buffer(p) for p in sessions):
        if len(sessions) > 1:
            _fail("give a UMI replay buffer (or an end-effector dataset with --ee-spec) on its own: it makes one dataset")
        _convert_pose_source(sessions[0], out, settings, umi_side, umi_fps, ee_spec)
        return
    expanded = []
    for path in sessions:  # a recording folder (GoPro files, no session.yaml) is imported first
        if not (path / "session.yaml").exists() and path.is_dir() and any(path.glob("*.[mM][pP]4")):
            typer.echo(f"{path}: a recording folder; importing it")
            try:
                imported = claim_output(work_dir(out), "convert-work") / "imported" / path.resolve().name
            except OutputError as e:
                _fail(str(e))
            expanded += _import_raw(path, imported)
        else:
            expanded.append(path)
    code = run_convert(expanded, out, settings, workers=workers, executor=executor, address=address,
                       run=RunSettings(verbose=verbose))
    raise typer.Exit(code=code)


def _convert_pose_source(path: Path, out: Path, settings, side: str, fps: float, ee_spec: Optional[Path]) -> None:
    """convert's path for poses measured elsewhere: a UMI replay buffer, or a LeRobot dataset of
    end-effector poses named by --ee-spec."""
    from umi2robot.convert.pose_source import convert_pose_source
    from umi2robot.ee_dataset import EeDatasetError, open_ee_dataset
    from umi2robot.embodiment import EmbodimentError
    from umi2robot.outputs import OutputError
    from umi2robot.umi_zarr import UmiZarrError, open_replay_buffer

    def said(key: str, kind: str, detail: str) -> None:
        if kind in ("done", "skipped", "failed"):
            typer.echo(f"  {key}: {kind}" + (f" ({detail})" if detail else ""), err=kind == "failed")

    try:
        if ee_spec is not None:
            source = open_ee_dataset(path, ee_spec)
            reading = {"ee_spec": source.spec.model_dump()}
            describe = lambda k: f"{path} episode {k} (end-effector poses, {ee_spec.name})"  # noqa: E731
        else:
            source = open_replay_buffer(path, side, fps)
            reading = {"one_arm_side": side, "fps": fps}
            describe = lambda k: (f"UMI replay buffer {path.name}, episode {k} (rows {source.episodes[k][0]}-"  # noqa: E731
                                  f"{source.episodes[k][1]}, taken as {fps:.3f} fps; robot0 = {source.sides[0]})")
        result = convert_pose_source(source, out, settings, reading, describe, said)
    except (UmiZarrError, EeDatasetError, OutputError, EmbodimentError) as e:
        _fail(str(e))
    if result.info is None:
        _fail(f"{path}: no episode gave a usable piece; nothing written")
    episodes = sum(c["episodes"] for c in result.converted)
    typer.echo(f"wrote {out}: {episodes} episodes from {len(result.converted)} episodes of {path.name} "
               f"({len(result.skipped)} resumed, {len(result.failed)} failed)")
    if result.failed:
        raise typer.Exit(code=2)


@app.command("export-umi")
def export_umi(
    dataset: Path = typer.Argument(..., help="A dataset `convert` wrote from UMI sessions or a UMI replay buffer."),
    out: Path = typer.Option(..., "--out", help="The replay buffer to write, e.g. dataset.zarr.zip."),
    image_size: int = typer.Option(224, help="Square image size in the buffer (UMI's policies: 224)."),
    overwrite: bool = typer.Option(False, "--overwrite", help="Replace an earlier export (never another file)."),
) -> None:
    """Write a converted dataset's UMI episodes as UMI's replay buffer (dataset.zarr.zip) for UMI's own policy code."""
    from umi2robot.dataset.reader import DatasetError
    from umi2robot.umi_zarr import UmiZarrError, export_dataset

    if image_size < 16:
        _fail(f"--image-size {image_size}: give at least 16 px")
    try:
        counts = export_dataset(dataset, out, image_size, overwrite)
    except (UmiZarrError, DatasetError, FileNotFoundError) as e:
        _fail(str(e))
    typer.echo(f"wrote {out}: {counts['episodes']} episodes, {counts['rows']} rows at {counts['fps']} fps, "
               f"{counts['robots']} gripper(s) (robot0 = right, as UMI numbers them)")


@app.command("synth-robot")
def synth_robot(
    out: Path = typer.Argument(..., help="Dataset folder to write (LeRobot v3.0): new, empty, or an earlier synth-robot dataset (replaced)."),
    episodes: int = typer.Option(4, help="Teleoperation-like rollouts (each gives one episode per folded item)."),
    dagger: int = typer.Option(0, "--dagger", help="DAgger rollouts with alternating policy and human segments."),
    seconds: float = typer.Option(12.0, help="Length of each rollout."),
    resolution: int = typer.Option(224, help="Square size of the head and wrist images."),
    seed: int = typer.Option(0, help="Random seed: same seed, same dataset."),
    codec: str = typer.Option("av1", help="Video codec: av1 or h264."),
    robot: str = typer.Option("x2w", "--robot", help="Shipped robot or an embodiment YAML."),
    garment_shift: tuple[float, float] = typer.Option((0.0, 0.0), "--garment-shift", metavar="LOW HIGH",
                                                      help="Each rollout's garment shift (m) drawn from this range (see synth "
                                                      "--garment-shift): a narrow range is a robot cell's slice of the task."),
    dagger_subtask: list[str] = typer.Option([], "--dagger-subtask", metavar="LABEL=N",
                                             help="N DAgger correction episodes of one sub-task (reach, grasp, lift, "
                                             "fold one side over, release, retreat); repeat per sub-task."),
    stance: Optional[tuple[float, float, float]] = typer.Option(None, "--stance", metavar="X Y YAW",
                                                                help="The base's pose at the table in the world (m, m, "
                                                                "rad), the same every rollout (default: searched per rollout)."),
) -> None:
    """Write synthetic X2W robot demos (and DAgger rollouts) of the synthetic task family as a LeRobot dataset."""
    from rich.progress import Progress

    from umi2robot.outputs import OutputError
    from umi2robot.synth.robot_demos import RobotDemoConfig, write_robot_demos

    corrections = []
    for item in dagger_subtask:
        label, _, count = item.rpartition("=")
        if not label or not count.isdigit():
            _fail(f"--dagger-subtask {item!r}: give LABEL=N, e.g. grasp=3")
        corrections.append((label, int(count)))
    rollouts = episodes + dagger + sum(n for _, n in corrections)
    if episodes < 0 or dagger < 0 or rollouts == 0:
        _fail("ask for at least one rollout (--episodes N, --dagger N and/or --dagger-subtask LABEL=N)")
    if codec not in ("av1", "h264"):
        _fail(f"--codec {codec!r}: use av1 or h264")
    try:
        config = RobotDemoConfig(episodes=episodes, dagger_rollouts=dagger, seconds=seconds, resolution=resolution,
                                 seed=seed, codec=codec, garment_shift=garment_shift, dagger_subtasks=tuple(corrections),
                                 stance=stance)
    except ValueError as e:
        _fail(str(e))
    try:  # the folder is checked before any rendering
        with Progress() as bar:
            task = bar.add_task(f"rendering {rollouts} rollouts", total=rollouts)
            info = write_robot_demos(out, config, robot, progress=lambda: bar.advance(task))
    except OutputError as e:
        _fail(str(e))
    typer.echo(f"wrote {out}: {info['total_episodes']} episodes, {info['total_frames']} frames "
               f"({info['total_frames'] / info['fps'] / 60:.1f} min) of {info['robot_type']} data")


@app.command()
def view(
    path: Path = typer.Argument(..., help="A retarget output, a slam output, or a LeRobot dataset (with --episode)."),
    episode: int = typer.Option(0, help="Episode index, for a dataset."),
    save: Optional[Path] = typer.Option(None, "--save", help="Write the recording to this .rrd file."),
    spawn: bool = typer.Option(False, "--spawn", help="Open the Rerun viewer on it."),
) -> None:
    """See a retargeting in Rerun: the robot animated, TCP targets vs reached, videos, errors, annotations."""
    import time

    from umi2robot.view.sources import ViewError, load_view

    if save is None and not spawn:
        _fail("say where the recording goes: --save out.rrd and/or --spawn")
    try:
        data = load_view(path, episode)
    except (ViewError, FileNotFoundError) as e:
        _fail(str(e))
    import rerun as rr

    from umi2robot.view.log import log_view

    start = time.perf_counter()
    rec = rr.RecordingStream("umi2robot", recording_id=f"view-{path.resolve().name}-{episode}")
    if save is not None:
        rec.save(save)
    if spawn:
        rec.spawn()
    log_view(data, rec)
    rec.flush()
    typer.echo(f"{data.title}: {len(data.t)} frames ({data.t[-1]:.1f} s) logged in {time.perf_counter() - start:.1f} s"
               + (f"; wrote {save}" if save else ""))


@app.command("dagger-alloc")
def dagger_alloc(
    success: list[str] = typer.Option([], "--success", help="NAME=RATE per sub-task (rate in [0, 1]); repeatable."),
    file: Optional[Path] = typer.Option(None, "--file", help="YAML/JSON mapping sub-task → success rate."),
    budget: int = typer.Option(100, help="DAgger trajectories to collect in this round."),
    w_min: float = typer.Option(0.05, "--w-min", help="Floor of every sub-task's share."),
    epsilon: float = typer.Option(0.05, help="Keeps a solved sub-task's share positive."),
    alpha: float = typer.Option(1.0, help="How sharply the budget concentrates on weak sub-tasks (0: uniform)."),
    json_out: bool = typer.Option(False, "--json", help="Print machine-readable JSON."),
) -> None:
    """Split a DAgger budget over sub-tasks by their success rates (XR-2's allocation rule)."""
    import json

    import yaml

    from cotrain.mixture import allocate_trajectories, dagger_allocation

    rates: dict[str, float] = {}
    if file is not None:
        try:
            loaded = yaml.safe_load(file.read_text())
        except (OSError, yaml.YAMLError) as e:
            _fail(f"{file}: {e}")
        if not isinstance(loaded, dict):
            _fail(f"{file}: expected a mapping of sub-task names to success rates")
        rates.update({str(k): v for k, v in loaded.items()})
    for item in success:
        name, sep, value = item.rpartition("=")
        if not sep or not name:
            _fail(f"--success {item!r}: write NAME=RATE, e.g. --success fold=0.8")
        rates[name] = value
    if not rates:
        _fail("give the sub-tasks' success rates with --success NAME=RATE or --file")
    try:
        values = [float(v) for v in rates.values()]
        fractions = dagger_allocation(values, w_min, epsilon, alpha)
    except (TypeError, ValueError) as e:
        _fail(str(e))
    if budget < 0:
        _fail("--budget must be ≥ 0")
    counts = allocate_trajectories(fractions, budget)
    rows = [{"subtask": k, "success": v, "fraction": float(f), "trajectories": int(c)}
            for k, v, f, c in zip(rates, values, fractions, counts)]
    if json_out:
        typer.echo(json.dumps({"budget": budget, "w_min": w_min, "epsilon": epsilon, "alpha": alpha, "subtasks": rows}))
        return
    width = max(len(r["subtask"]) for r in rows)
    typer.echo(f"{'sub-task':<{width}}  success  fraction  trajectories")
    for r in rows:
        typer.echo(f"{r['subtask']:<{width}}  {r['success']:7.2f}  {r['fraction']:8.3f}  {r['trajectories']:12d}")
    typer.echo(f"{'total':<{width}}  {'':7}  {fractions.sum():8.3f}  {int(counts.sum()):12d}")


@app.command()
def train(
    config: Path = typer.Option(..., "--config", help="Run configuration YAML (see examples/cotrain.yaml)."),
    overrides: list[str] = typer.Option([], "--set", help="key.path=value overriding the YAML; repeatable."),
    resume: bool = typer.Option(True, "--resume/--no-resume", help="Continue from the newest checkpoint in checkpoint_dir."),
) -> None:
    """Co-train XR-2 on a mixture of LeRobot datasets (robot, UMI, DAgger). Multi-GPU: torchrun -m umi2robot.cli train."""
    from cotrain.train_config import ConfigError, load_train_config

    try:
        run = load_train_config(config, overrides)
    except ConfigError as e:
        _fail(str(e))
    from cotrain.train import train as run_training
    from umi2robot.dataset.reader import DatasetError

    try:
        result = run_training(run, resume=resume, progress=True, log=typer.echo)
    except (DatasetError, ValueError, FileNotFoundError) as e:
        _fail(str(e))
    if result.checkpoint is not None:
        typer.echo(f"checkpoint: {result.checkpoint}; metrics: {run.checkpoint_dir}/metrics.csv, curves.png")
    if result.evaluation:
        for name, e in result.evaluation["per_embodiment"].items():
            typer.echo(f"{name}: held-out action error over the chunk (mean abs): {e['overall_chunk']:.4f}; per group: "
                       + ", ".join(f"{g} {v:.4f}" for g, v in e["chunk"].items()))
        for note in result.evaluation["notes"]:
            typer.echo(f"note: {note}")


@app.command()
def serve(
    checkpoint: Path = typer.Argument(..., help="A checkpoint folder (step-NNNNNN) or a run folder (its latest)."),
    host: str = typer.Option("127.0.0.1", help="Address to bind; anything but loopback needs --token."),
    port: int = typer.Option(8765, help="TCP port."),
    token: Optional[str] = typer.Option(None, envvar="UMI2ROBOT_TOKEN", help="Access token clients must present."),
    embodiment: Optional[str] = typer.Option(None, help="Embodiment to serve when the checkpoint has several."),
    max_mb: float = typer.Option(32.0, help="Largest message accepted (MiB)."),
) -> None:
    """Serve a policy to robot clients (cotrain/wire.py's format: JSON + raw arrays, never pickle)."""
    from cotrain.policy import CheckpointError, Policy
    from cotrain.serve import PolicyServer

    try:
        policy = Policy.load(checkpoint, embodiment=embodiment)
        server = PolicyServer(policy, host=host, port=port, token=token, max_bytes=int(max_mb * 2**20))
    except (CheckpointError, ValueError, OSError) as e:
        _fail(str(e))
    spec = policy.spec
    typer.echo(f"serving {checkpoint} ({spec.embodiment}: {spec.chunk}-step chunks of {spec.action_dim}-D actions, "
               f"prefix up to {spec.max_delay}) on {server.address[0]}:{server.address[1]}; Ctrl-C stops")
    try:
        server.serve_forever()
    except KeyboardInterrupt:
        server.close()


@app.command()
def evaluate(
    checkpoint: Path = typer.Argument(..., help="A checkpoint folder (step-NNNNNN) or a run folder (its latest)."),
    seeds: list[int] = typer.Option([99000, 99001], "--seed", help="Held-out demonstration seeds; repeatable."),
    latency_ms: float = typer.Option(0.0, help="Latency injected into every inference (ms)."),
    prefix: bool = typer.Option(True, "--prefix/--no-prefix", help="Action-prefix conditioning (off: naive async)."),
    resolution: int = typer.Option(64, help="Camera image size rendered for the policy."),
    chained: bool = typer.Option(False, "--chained/--per-subtask",
                                 help="Run each item whole, every sub-task from where the last left the robot, as a deployed "
                                      "robot does (default: each sub-task from the demonstration's state at its start)."),
    success_out: Optional[Path] = typer.Option(None, help="Write sub-task success rates here (what dagger-alloc --file reads)."),
    json_out: bool = typer.Option(False, "--json", help="Print machine-readable JSON."),
) -> None:
    """Closed-loop evaluation in the kinematic X2W simulation: success per sub-task under injected latency."""
    import json

    from cotrain.policy import CheckpointError, Policy
    from cotrain.runtime import RuntimeConfig
    from umi2robot.closed_loop import ClosedLoopConfig, evaluate_closed_loop

    if latency_ms < 0:
        _fail(f"--latency-ms {latency_ms:g}: a latency cannot be negative")
    config = ClosedLoopConfig(seeds=tuple(seeds), resolution=resolution, latency_s=latency_ms / 1000, chained=chained)
    try:  # a checkpoint of several robots is evaluated on the one the simulation drives
        policy = Policy.load(checkpoint, embodiment=config.robot)
    except CheckpointError as e:
        _fail(f"{e} (the closed-loop simulation drives {config.robot!r} only)")
    runtime = RuntimeConfig(max_delay=policy.spec.max_delay, prefix=prefix)
    from tqdm import tqdm

    with tqdm(desc="sub-task attempts", unit="attempt", disable=json_out) as bar:
        result = evaluate_closed_loop(policy, config, runtime=runtime, progress=bar.update)
    if success_out is not None:
        success_out.write_text(json.dumps(result["per_subtask"], indent=1))
    if json_out:
        typer.echo(json.dumps(result))
        return
    width = max(len(k) for k in result["per_subtask"])
    typer.echo(f"{'sub-task':<{width}}  success   ({len(seeds)} held-out items{', chained' if chained else ''}, "
               f"latency {latency_ms:g} ms, prefix {'on' if prefix else 'off'})")
    for k, v in result["per_subtask"].items():
        typer.echo(f"{k:<{width}}  {v:7.2f}")
    typer.echo(f"{'overall':<{width}}  {result['overall']:7.2f}; the worse hand came within {result['closest_mm']:.0f} mm "
               f"of the goal (median); delay estimate off by {result['delay_error_steps']:.2f} steps")
    if chained:
        typer.echo(f"{'whole item':<{width}}  {result['all_subtasks']:7.2f} (every sub-task of an item done in one run)")


@app.command("model-info")
def model_info(
    preset: str = typer.Option("paper", help=f"Model preset: {', '.join(PRESETS)} (paper: Qwen3-VL-4B + 18 x 1024 expert)."),
    config: Optional[Path] = typer.Option(None, "--config", help="YAML with backbone/expert/flow keys overriding the preset."),
    json_out: bool = typer.Option(False, "--json", help="Print machine-readable JSON."),
) -> None:
    """Parameter counts of an XR-2 configuration, built on the meta device (no weights, no memory)."""
    import json

    import yaml

    from cotrain.config import model_config_from
    from cotrain.model import parameter_counts

    try:
        overrides = (yaml.safe_load(config.read_text()) or {}) if config is not None else {}
        model_config = model_config_from(preset, overrides)
    except (OSError, yaml.YAMLError, TypeError) as e:
        _fail(f"{config or 'preset'}: {e}")
    counts = parameter_counts(model_config)
    if json_out:
        typer.echo(json.dumps({**counts, "preset": preset, "config": model_config.to_dict()}))
        return
    e = model_config.expert
    typer.echo(f"backbone ({model_config.backbone.kind}, {model_config.backbone.exposed_layers} exposed layers): "
               f"{_parameters(counts['backbone'])}")
    typer.echo(f"action expert ({e.blocks} blocks x {e.width}, {e.heads} heads / {e.kv_heads} KV heads): "
               f"{_parameters(counts['expert'])}")
    typer.echo(f"total: {_parameters(counts['total'])} parameters")


def _parameters(n: int) -> str:
    """A parameter count at the scale that shows it: the paper's in B, the CPU presets' in M."""
    return f"{n / 1e9:.3f} B" if n >= 1e8 else f"{n / 1e6:.2f} M"


@app.command()
def demo(
    out_dir: Path = typer.Argument(Path("demo_out"), help="Where the demo writes its session and results."),
    seconds: float = typer.Option(10.0, help="Length of the synthetic session."),
    resolution: int = typer.Option(960, help="Image size of the synthetic session."),
    config: Optional[Path] = _config_option(),
    overrides: list[str] = _set_option(),
    verbose: bool = typer.Option(False, "--verbose", help="Show COLMAP's own log lines."),
) -> None:
    """The main job on built-in data: synthesize a session, validate it, run slam on its videos, retarget onto X2W."""
    from retarget.pipeline import write_result
    from slam.pipeline import write_slam
    from umi2robot.outputs import OutputError, check_output, claim_output
    from umi2robot.pipeline import RunSettings, SessionFailed, process_session
    from umi2robot.session import load_session, validate_session
    from umi2robot.synth.generate import SynthConfig, synthesize

    settings = _pipeline_config(config, overrides, {})
    session_dir = out_dir / "session"
    try:  # all three before the first: a refused folder costs nothing
        for folder, kind in ((session_dir, "synth"), (out_dir / "slam", "slam"), (out_dir / "retarget", "retarget")):
            check_output(folder, kind)
    except OutputError as e:
        _fail(str(e))
    typer.echo(f"[1/4] synthesizing a {seconds:g} s bimanual session in {session_dir}")
    synthesize(session_dir, SynthConfig(seed=0, seconds=seconds, resolution=resolution), progress=True)
    typer.echo("[2/4] validating it")
    problems = validate_session(session_dir)
    if problems:
        _fail("the synthetic session is invalid: " + "; ".join(problems))

    def said(stage: str) -> None:
        if stage == "slam":
            typer.echo("[3/4] recovering both grippers' trajectories and apertures from the wrist videos (slam)")
        elif stage == "retarget":
            typer.echo(f"[4/4] retargeting them onto {settings.robot}")

    timing = {}
    try:
        result = process_session(load_session(session_dir), settings, RunSettings(verbose=verbose), said, timing)
    except SessionFailed as e:
        _fail(str(e))
    typer.echo("      " + ", ".join(f"{stage} {seconds:.0f} s" for stage, seconds in timing.items()))
    if result.slam is not None:
        write_slam(result.slam, claim_output(out_dir / "slam", "slam"))
        typer.echo(f"wrote {out_dir / 'slam'}/" + ", ".join(f"{s}.tum" for s in result.trajectory.sides) + ", report.json")
    write_result(result.retargeted, out_dir / "retarget", out_dir / "slam" if result.slam is not None else None)
    typer.echo((out_dir / "retarget" / "summary.txt").read_text(), nl=False)
    typer.echo(f"wrote {out_dir / 'retarget'}/episode.parquet, report.json, summary.txt")


def main() -> None:
    app()


if __name__ == "__main__":
    main()
