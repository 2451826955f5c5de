"""Log a `ViewData` into a Rerun recording, columnar (one `send_columns` per entity), with a blueprint.

    world/<robot>/...      the URDF (Rerun's loader); joints animated by transforms/<joint>
    world/tcp/<side>/...   target and reached TCP axes, their paths
    world/tag, world/map   the world tag and the sparse slam map points
    cameras/<name>         the videos, as video assets + frame references
    plots/...              aperture vs gripper joint, TCP errors, limit margin, velocity use, tracking
    annotation/...         the task and step text, logged where they change
"""

from __future__ import annotations

import numpy as np

from umi2robot.geometry import rotation_angle
from umi2robot.robot_model import load_robot_model
from umi2robot.trajectory import SIDES, frame_interval
from umi2robot.view.sources import ViewData

TRACKING_CODES = {"tracked": 0.0, "uncertain": 0.5, "interpolated": 1.0, "lost": 2.0}


def _quat_xyzw(R: np.ndarray) -> np.ndarray:
    from scipy.spatial.transform import Rotation

    return Rotation.from_matrix(R).as_quat()


def _pose_columns(T: np.ndarray):
    import rerun as rr

    ok = np.isfinite(T).all(axis=(1, 2))
    T = np.where(ok[:, None, None], T, np.eye(4))
    return rr.Transform3D.columns(translation=T[:, :3, 3], quaternion=_quat_xyzw(T[:, :3, :3])), ok


def _strips(points: np.ndarray) -> list[np.ndarray]:
    """Polylines through the finite points (a lost stretch breaks the line)."""
    ok = np.isfinite(points).all(axis=1)
    edges = np.diff(np.concatenate([[0], ok.astype(int), [0]]))
    return [points[a:b] for a, b in zip(np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)) if b - a > 1]


def _reached_by_fk(view: ViewData) -> dict[str, np.ndarray]:
    robot = load_robot_model(view.embodiment)
    import pinocchio as pin

    frames = [robot.model.getFrameId(view.embodiment.spec.tcp_frames[s]) for s in SIDES]
    data = robot.model.createData()
    out = {s: np.empty((len(view.t), 4, 4)) for s in SIDES}
    for k, q in enumerate(robot.q_from_joints(view.joints)):
        pin.framesForwardKinematics(robot.model, data, q)
        for s, fid in zip(SIDES, frames):
            out[s][k] = view.T_world_base[k] @ data.oMf[fid].homogeneous
    return out


def log_view(view: ViewData, rec) -> dict[str, int]:
    """Everything into `rec`; returns how many rows each time-series entity got (for the caller's summary)."""
    import rerun as rr

    n = len(view.t)
    times = [rr.TimeColumn("frame", sequence=np.arange(n)), rr.TimeColumn("time", duration=view.t)]
    counts: dict[str, int] = {}

    def series(path: str, values: np.ndarray) -> None:
        rec.send_columns(path, indexes=times, columns=rr.Scalars.columns(scalars=np.asarray(values, np.float64)))
        counts[path] = n

    rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
    robot = view.embodiment is not None and view.joints is not None and view.T_world_base is not None
    if robot:
        _log_robot(view, rec, times)
        if not view.reached:
            view.reached = _reached_by_fk(view)
    for side in SIDES:
        for kind, poses, color in (("target", view.targets.get(side), (240, 160, 40)),
                                   ("reached", view.reached.get(side), (60, 160, 240))):
            if poses is None:
                continue
            columns, ok = _pose_columns(poses)
            rec.send_columns(f"world/tcp/{side}/{kind}", indexes=times, columns=columns)
            rec.log(f"world/tcp/{side}/{kind}", rr.TransformAxes3D(0.05), static=True)
            rec.log(f"world/tcp/{side}/{kind}_path", rr.LineStrips3D(_strips(poses[:, :3, 3]), colors=[color], radii=0.002),
                    static=True)
        target, reached = view.targets.get(side), view.reached.get(side)
        if target is not None and reached is not None:
            series(f"plots/tcp_error/{side}/position_mm", 1000 * np.linalg.norm(reached[:, :3, 3] - target[:, :3, 3], axis=1))
            rel = np.swapaxes(reached[:, :3, :3], 1, 2) @ target[:, :3, :3]
            series(f"plots/tcp_error/{side}/orientation_deg", np.degrees(rotation_angle(np.nan_to_num(rel))))
        if side in view.aperture:
            series(f"plots/aperture/{side}/measured_mm", 1000 * np.asarray(view.aperture[side], float))
        if side in view.tracking:
            series(f"plots/tracking/{side}", [TRACKING_CODES.get(str(s), 2.0) for s in view.tracking[side]])
        if side in view.map_points:
            rec.log(f"world/map/{side}", rr.Points3D(view.map_points[side], radii=0.003,
                                                     colors=[(200, 200, 200) if side == "left" else (160, 220, 160)]),
                    static=True)
    if robot:
        emb = view.embodiment

        model = load_robot_model(emb)
        lower, upper = model.lower_upper()
        for side in SIDES:
            j = emb.joints.index(emb.spec.grippers[side].joint)
            series(f"plots/aperture/{side}/gripper_joint_mm",
                   1000 * emb.aperture_for_joint(side, view.joints[:, j], (lower[j], upper[j])))
        margin = np.minimum(view.joints - lower, upper - view.joints)
        series("plots/limits/joint_limit_margin_rad", margin.min(axis=1))
        dt = frame_interval(view.t)
        velocity = np.gradient(view.joints, dt, axis=0) if n > 1 else np.zeros_like(view.joints)
        series("plots/limits/velocity_use", (np.abs(velocity) / model.velocity_limits()).max(axis=1))
    if view.world_tag_size:
        s = view.world_tag_size / 2
        rec.log("world/tag", rr.Boxes3D(half_sizes=[s, s, 0.0005], colors=[(20, 20, 20)], fill_mode="solid"), static=True)
    for name, track in view.videos.items():
        _log_video(rec, f"cameras/{name}", track, times)
    for label, texts in (("task", view.task), ("step", view.step)):
        if texts:
            change = [k for k in range(n) if k == 0 or texts[k] != texts[k - 1]]
            rec.send_columns(f"annotation/{label}",
                             indexes=[rr.TimeColumn("frame", sequence=change), rr.TimeColumn("time", duration=view.t[change])],
                             columns=rr.TextLog.columns(text=[texts[k] or "—" for k in change]))
            counts[f"annotation/{label}"] = len(change)
    rec.send_blueprint(blueprint(view))
    return counts


def _log_robot(view: ViewData, rec, times) -> None:
    import rerun as rr
    from rerun.urdf import UrdfTree

    emb = view.embodiment
    tree = UrdfTree.from_file_path(emb.urdf_path, entity_path_prefix="world")
    tree.log_urdf_to_recording(rec)
    root = tree.root_link().name
    columns, _ = _pose_columns(view.T_world_base)
    rec.send_columns("transforms/base", indexes=times, columns=columns)
    rec.log("transforms/base", rr.Transform3D(parent_frame="tf#/world", child_frame=root), static=True)
    values = {j: view.joints[:, i] for i, j in enumerate(emb.joints)}
    if view.wheel_positions is not None:
        values.update({w: view.wheel_positions[:, i] for i, w in enumerate(emb.wheels)})
    for joint in tree.joints():
        if joint.name in values:
            rec.send_columns(f"transforms/{joint.name}", indexes=times,
                             columns=joint.compute_transform_columns(values[joint.name], clamp=False))


def _log_video(rec, entity: str, track, times) -> None:
    import rerun as rr

    asset = rr.AssetVideo(path=str(track.path))
    rec.log(entity, asset, static=True)
    stamps = np.asarray(asset.read_frame_timestamps_nanos())
    if track.frame_index is not None:
        chosen = stamps[np.clip(track.frame_index, 0, len(stamps) - 1)]
    else:
        wanted = np.round(np.asarray(track.frame_time_s) * 1e9)
        k = np.clip(np.searchsorted(stamps, wanted), 1, len(stamps) - 1)
        k -= (wanted - stamps[k - 1] < stamps[k] - wanted).astype(int)
        chosen = stamps[k]
    rec.send_columns(entity, indexes=times, columns=rr.VideoFrameReference.columns_nanos(chosen))


def blueprint(view: ViewData):
    import rerun.blueprint as rrb

    plots = [rrb.TimeSeriesView(origin="/plots/aperture", name="aperture vs gripper joint (mm)"),
             rrb.TimeSeriesView(origin="/plots/tcp_error", name="TCP error (mm, deg)"),
             rrb.TimeSeriesView(origin="/plots/limits", name="limit margin, velocity use"),
             rrb.TimeSeriesView(origin="/plots/tracking", name="tracking (0 tracked, 0.5 uncertain, 1 interpolated, 2 lost)")]
    videos = [rrb.Spatial2DView(origin=f"/cameras/{name}", name=name) for name in view.videos]
    right = rrb.Vertical(*([rrb.Horizontal(*videos)] if videos else []), *plots,
                         rrb.TextLogView(origin="/annotation", name="task and step"))
    return rrb.Blueprint(rrb.Horizontal(rrb.Spatial3DView(origin="/world", name=view.title), right,
                                        column_shares=[3, 2]), collapse_panels=True)
