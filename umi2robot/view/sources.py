"""What a view shows, gathered from whatever PATH is: a retarget output, a slam output, or a dataset.

    retarget output   episode.parquet, base.tum, <side>_target.tum, <side>_reached.tum, meta.json
                      (its meta.json names the trajectory folder, whose report names the session)
    slam output       left.tum, right.tum, grippers.csv, report.json (+ <side>_map_points.csv)
    dataset           meta/info.json (LeRobot v3.0), with --episode N

Everything is put on one grid: frame k at t[k] seconds from the start of what is viewed.
"""

from __future__ import annotations

import csv
import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from retarget.states import integrate_base
from umi2robot.dataset.reader import LeRobotV3
from umi2robot.embodiment import Embodiment, EmbodimentError, load_embodiment
from umi2robot.geometry import pose7_to_matrix, read_tum
from umi2robot.session import SessionError, load_session
from umi2robot.trajectory import SIDES, load_trajectory


class ViewError(ValueError):
    pass


@dataclass
class VideoTrack:
    """Which frame of a video file shows at each grid frame: by index, or by presentation time."""

    path: Path
    frame_index: np.ndarray | None = None  # (N,)
    frame_time_s: np.ndarray | None = None  # (N,)


@dataclass
class ViewData:
    title: str
    t: np.ndarray  # (N,) seconds
    embodiment: Embodiment | None = None
    joints: np.ndarray | None = None  # (N, J) embodiment order
    wheel_positions: np.ndarray | None = None  # (N, W) rad
    T_world_base: np.ndarray | None = None  # (N, 4, 4)
    targets: dict[str, np.ndarray] = field(default_factory=dict)  # robot TCP targets, world (N, 4, 4)
    reached: dict[str, np.ndarray] = field(default_factory=dict)
    aperture: dict[str, np.ndarray] = field(default_factory=dict)  # measured (m)
    tracking: dict[str, np.ndarray] = field(default_factory=dict)  # tracked / interpolated / lost per frame
    map_points: dict[str, np.ndarray] = field(default_factory=dict)  # (M, 3) world
    world_tag_size: float | None = None
    videos: dict[str, VideoTrack] = field(default_factory=dict)
    task: list[str] | None = None  # the language annotation per frame
    step: list[str] | None = None


def load_view(path: str | Path, episode: int = 0) -> ViewData:
    path = Path(path)
    if (path / "meta" / "info.json").exists():
        return _from_dataset(path, episode)
    if (path / "episode.parquet").exists() and (path / "meta.json").exists():
        return _from_retarget(path)
    if (path / "grippers.csv").exists() and any((path / f"{s}.tum").exists() for s in SIDES):
        return _from_slam(path)
    raise ViewError(f"{path}: not a retarget output (episode.parquet), a slam output (grippers.csv) or a LeRobot "
                    "dataset (meta/info.json)")


def _tum(path: Path) -> np.ndarray:
    return pose7_to_matrix(read_tum(path)[1])


def _block(emb: Embodiment, state: np.ndarray, name: str) -> np.ndarray | None:
    try:
        block = emb.state.block(name)
    except KeyError:
        return None
    return state[:, block.start:block.start + len(block.items)]


def _slam_part(view: ViewData, slam_dir: Path, t_abs: np.ndarray | None = None) -> None:
    """Apertures, tracking states and map points of a slam output; the session's videos and annotations."""
    with open(slam_dir / "grippers.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    t_slam = np.array([float(r["timestamp"]) for r in rows])
    pick = np.arange(len(t_slam)) if t_abs is None else np.clip(np.searchsorted(t_slam, t_abs - 1e-6), 0, len(t_slam) - 1)
    for side in (s for s in SIDES if rows and f"{s}_state" in rows[0]):  # one side for a one-gripper session
        view.aperture[side] = np.array([float(rows[k][f"{side}_aperture"]) for k in pick])
        view.tracking[side] = np.array([rows[k][f"{side}_state"] for k in pick], dtype=object)
        points = slam_dir / f"{side}_map_points.csv"
        if points.exists():
            view.map_points[side] = np.loadtxt(points, delimiter=",", skiprows=1, ndmin=2)
    report = json.loads((slam_dir / "report.json").read_text()) if (slam_dir / "report.json").exists() else {}
    session_dir = report.get("session_dir")
    if session_dir and Path(session_dir).exists():
        _session_part(view, Path(session_dir), report.get("time_offset_s", {}), t_slam[pick])


def _session_part(view: ViewData, session_dir: Path, offsets: dict, t_session: np.ndarray) -> None:
    try:
        session = load_session(session_dir, check_video=False)
    except SessionError:
        return
    if session.calibration.world_tag is not None:
        view.world_tag_size = session.calibration.world_tag.size
    for side, stream in session.cameras.items():
        own = stream.timestamps + float(offsets.get(side, 0.0))
        k = np.clip(np.searchsorted(own, t_session), 1, len(own) - 1)
        k -= (t_session - own[k - 1] < own[k] - t_session).astype(int)
        view.videos[f"{side}_wrist"] = VideoTrack(stream.video, frame_index=k)
    items, steps = session.annotations.items, session.annotations.steps
    view.task = [next((s.text for s in items if s.start <= t < s.end), "") for t in t_session]
    view.step = [next((s.text for s in steps if s.start <= t < s.end), "") for t in t_session]


def _from_retarget(path: Path) -> ViewData:
    import pyarrow.parquet as pq

    meta = json.loads((path / "meta.json").read_text())
    emb = load_embodiment(meta.get("embodiment") or meta["robot"])
    table = pq.read_table(path / "episode.parquet")
    state = np.stack(table.column("observation.state").to_numpy(zero_copy_only=False))
    t_abs = read_tum(path / "base.tum")[0]
    view = ViewData(f"retargeting {path.name} onto {emb.name}", t_abs - t_abs[0], emb, _block(emb, state, "joint_position"),
                    _block(emb, state, "wheel_position"), _tum(path / "base.tum"))
    for side in meta.get("hands", SIDES):
        view.targets[side] = _tum(path / f"{side}_target.tum")
        view.reached[side] = _tum(path / f"{side}_reached.tum")
    trajectory_dir = meta.get("trajectory_dir")
    if trajectory_dir and (Path(trajectory_dir) / "grippers.csv").exists():
        _slam_part(view, Path(trajectory_dir), t_abs)
    return view


def _from_slam(path: Path) -> ViewData:
    trajectory = load_trajectory(path)
    view = ViewData(f"slam output {path.name}", trajectory.t - trajectory.t[0])
    for side in trajectory.sides:
        view.targets[side] = trajectory.hands[side].T_world_tcp  # what a robot would be asked to reach; NaN: lost
    _slam_part(view, path)
    return view


def _from_dataset(path: Path, episode: int) -> ViewData:
    ds = LeRobotV3(path)
    if not 0 <= episode < len(ds.episodes):
        raise ViewError(f"{path}: no episode {episode}; the dataset has {len(ds.episodes)} (0..{len(ds.episodes) - 1})")
    ep, meta = ds.episode(episode), ds.episodes[episode]
    try:
        emb = load_embodiment(ds.info.get("robot_type") or "")
    except EmbodimentError:
        raise ViewError(f"{path}: its robot_type {ds.info.get('robot_type')!r} is not an embodiment umi2robot knows, so "
                        "there is no robot model to animate (view animates datasets of the shipped robots; training on "
                        "it works, with datasets[].embodiment: generic)") from None
    n = int(meta["length"])
    state = ep["observation.state"]
    view = ViewData(f"{path.name} episode {episode}: {meta['tasks'][0]}", np.arange(n) / ds.fps, emb,
                    _block(emb, state, "joint_position"), _block(emb, state, "wheel_position"))
    if "retarget.base_pose" in ep:
        view.T_world_base = pose7_to_matrix(ep["retarget.base_pose"])
    elif emb.wheels:  # robot data: the base's own odometry from its wheel speeds, starting at the origin

        wheels = _block(emb, state, "wheel_velocity")
        view.T_world_base = integrate_base(np.eye(4), emb.base_twist(wheels[:-1]), 1 / ds.fps)
    else:
        view.T_world_base = np.tile(np.eye(4), (n, 1, 1))
    T_umi_robot = pose7_to_matrix(np.array(emb.spec.umi_tcp_to_robot_tcp))
    for side in SIDES:
        if f"umi.{side}.tcp_pose" in ep:
            view.targets[side] = pose7_to_matrix(ep[f"umi.{side}.tcp_pose"]) @ T_umi_robot
            view.aperture[side] = ep[f"umi.{side}.aperture"]
            state = np.where(ep[f"umi.{side}.interpolated"], "interpolated", "tracked").astype(object)
            if f"umi.{side}.uncertain" in ep:  # datasets written before it have no such column
                state[ep[f"umi.{side}.uncertain"]] = "uncertain"
            view.tracking[side] = state
    for key in ds.video_keys:
        start = float(meta[f"videos/{key}/from_timestamp"])
        view.videos[key.removeprefix("observation.images.")] = VideoTrack(ds.video_path(key, episode),
                                                                             frame_time_s=start + view.t)
    view.task = [ds.tasks[i] for i in ep["task_index"]]
    view.step = list(ep["annotation.step"]) if "annotation.step" in ep else None
    return view
