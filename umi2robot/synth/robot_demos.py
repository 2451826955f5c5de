"""Synthetic X2W robot data for co-training: teleoperation-like demos and DAgger rollouts.

The same task family as the synthetic UMI sessions (the folding motion), executed by the robot:
the hands' motion is retargeted onto X2W, the robot's own head and wrist cameras are rendered in
the same household scene from its forward kinematics, and actions/states come from the solved
joints. The robot's fingers carry no tags and its gripper body looks different from the UMI
gripper's: the appearance gap co-training has to bridge.

DAgger rollouts alternate policy and human segments: during a policy segment the arms drift away
from the demonstration (an imperfect policy), during the human segment that follows the operator
brings them back; `is_intervention` marks the human frames. Sub-task DAgger episodes come either
from a random drift (`dagger_subtasks`) or from where a real policy left the arms when the operator
took over (`takeovers`, collected by `umi2robot.interventions`).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from retarget.pipeline import RetargetConfig, Retargeter
from retarget.placement import PlacementConfig
from retarget.states import build_episode
from umi2robot.dataset import ShardWriter, assemble, robot_features
from umi2robot.dataset.features import ACTION_MASK, STATE_MASK
from umi2robot.embodiment import load_embodiment
from umi2robot.episodes import EpisodeCut, cut_episodes, step_labels
from umi2robot.fisheye import Fisheye
from umi2robot.geometry import invert
from umi2robot.outputs import check_output, claim_output
from umi2robot.robot_model import frame_poses
from umi2robot.session import Segment
from umi2robot.synth import textures
from umi2robot.synth.generate import THETA_MAX, fisheye_for
from umi2robot.synth.motion import SUBTASKS, fold_motion, garments
from umi2robot.synth.render import FisheyeRenderer
from umi2robot.synth.scene import GripperGeometry, build_scene, finger_quads, gripper_body
from umi2robot.trajectory import SIDES, TRACKED, BimanualTrajectory, HandTrack

FPS = 30
HEAD_THETA_MAX = np.deg2rad(50.0)  # the head camera's half field of view


@dataclass(frozen=True)
class RobotDemoConfig:
    episodes: int = 4  # teleoperation rollouts (each gives one episode per folded item)
    dagger_rollouts: int = 0
    seconds: float = 12.0
    resolution: int = 224
    seed: int = 0
    codec: str = "av1"
    policy_segment_s: tuple[float, float] = (1.0, 2.0)  # DAgger: policy segment length range
    human_segment_s: tuple[float, float] = (0.8, 1.5)
    drift_rad: float = 0.12  # DAgger: how far the arms drift during a policy segment
    # each rollout's garment shift (m, synth.motion.garments) drawn uniformly from this range: a
    # narrow range is a robot cell's narrow slice of the task family
    garment_shift: tuple[float, float] = (0.0, 0.0)
    # DAgger episodes of one sub-task each, (label, count) pairs: a DAgger budget allocated per
    # sub-task (cotrain.mixture.allocate_trajectories); each is one rollout cut to that sub-task
    dagger_subtasks: tuple[tuple[str, int], ...] = ()
    # DAgger episodes from a policy's own rollouts (umi2robot.interventions.Takeover.as_tuple): (rollout
    # seed, sub-task, frame into it, joint offsets in rad); the operator takes over at that frame, where
    # the policy had left the joints off the demonstration by the offsets, and brings them back
    takeovers: tuple[tuple[int, str, int, tuple[float, ...]], ...] = ()
    # the robot's base pose (x, y, yaw) at the table, as retarget.placement.PlacementConfig.stance
    stance: tuple[float, float, float] | None = None

    def __post_init__(self):
        lo, hi = self.garment_shift
        if lo > hi:
            raise ValueError(f"garment_shift {self.garment_shift}: give (low, high)")
        garments(lo), garments(hi)  # raise for shifts out of range
        unknown = ({label for label, _ in self.dagger_subtasks} | {t[1] for t in self.takeovers}) - set(SUBTASKS)
        if unknown:
            raise ValueError(f"dagger_subtasks/takeovers: unknown sub-tasks {sorted(unknown)}; the task's are {', '.join(SUBTASKS)}")

    def shift_for(self, seed: int) -> float:
        """The garment shift of the rollout with this seed."""
        lo, hi = self.garment_shift
        return float(np.random.default_rng([seed, 5]).uniform(lo, hi)) if hi > lo else float(lo)


def hand_trajectory(seed: int, seconds: float, garment_shift: float = 0.0
                    ) -> tuple[BimanualTrajectory, list[Segment], list[Segment]]:
    """The folding motion on the 30 Hz grid, as a perfectly tracked trajectory, with its annotations."""
    motion = fold_motion(np.random.default_rng([seed, 3]), seconds, garment_shift=garment_shift)
    t = np.arange(int(seconds * FPS)) / FPS
    hands = {}
    for side in SIDES:
        pos, rot, aperture = motion.hands[side].evaluate(t)
        T = np.tile(np.eye(4), (len(t), 1, 1))
        T[:, :3, :3], T[:, :3, 3] = rot.as_matrix(), pos
        hands[side] = HandTrack(T, aperture, np.full(len(t), TRACKED, dtype=object), np.ones(len(t)))
    items = [Segment(start=s, end=min(e, seconds), text=x) for s, e, x in motion.items if s < seconds - 0.5]
    steps = [Segment(start=s, end=min(e, seconds), text=x) for s, e, x in motion.steps if s < seconds - 0.1]
    return BimanualTrajectory(t, hands), items, steps


class RobotCameras:
    """Renders X2W's head and wrist cameras in the synthetic scene."""

    def __init__(self, seed: int, seconds: float, resolution: int, garment_shift: float = 0.0):
        cv2.setNumThreads(1)
        self.quads = build_scene(np.random.default_rng([seed, 1]), {"dictionary": "DICT_4X4_50", "id": 0, "size": 0.16},
                                 "default", seconds, garment_shift=garment_shift)
        self.wrist = FisheyeRenderer(fisheye_for(resolution), THETA_MAX)
        f = (resolution / 2 - 2) / HEAD_THETA_MAX
        c = (resolution - 1) / 2
        self.head = FisheyeRenderer(Fisheye(resolution, resolution, (f, f, c, c, 0.0, 0.0, 0.0, 0.0)), HEAD_THETA_MAX)
        self.geometry = GripperGeometry(body_sin_elevation=0.55)
        self.body = gripper_body(self.wrist.camera, self.geometry).astype(np.uint8)
        self.body_rgb = np.full((resolution, resolution, 3), (70, 72, 78), np.uint8)  # the robot's grey wrist
        plain = np.full((80, 80, 3), 40, np.uint8)  # robot fingers: no tags
        self.finger_textures = (plain, plain)
        self.padding = textures.tag_padding_ratio("DICT_4X4_50")

    def head_frame(self, T_world_cam: np.ndarray, t: float) -> np.ndarray:
        return self.head.render(invert(T_world_cam), self.quads, t)

    def wrist_frame(self, T_world_cam: np.ndarray, aperture: float, t: float) -> np.ndarray:
        fingers = finger_quads(self.geometry, aperture, self.finger_textures, 0.016, self.padding)
        img = self.wrist.render(invert(T_world_cam), self.quads + fingers, t)
        cv2.copyTo(self.body_rgb, self.body, dst=img)
        return img


def dagger_drift(n: int, joints_in_arms: np.ndarray, rng: np.random.Generator, config: RobotDemoConfig):
    """(N, J) joint offsets and the (N,) is_intervention flags of one rollout."""
    offset = np.zeros((n, len(joints_in_arms)))
    human = np.zeros(n, bool)
    k = 0
    policy = True
    while k < n:
        lo, hi = config.policy_segment_s if policy else config.human_segment_s
        length = min(n - k, max(2, int(rng.uniform(lo, hi) * FPS)))
        if policy:  # drift smoothly towards a random offset
            start = offset[k - 1] if k else np.zeros(len(joints_in_arms))
            goal = start + rng.normal(0, config.drift_rad, len(joints_in_arms)) * joints_in_arms
            offset[k:k + length] = start + (goal - start) * (1 - _fade(length))[:, None]
        else:  # the operator takes over and brings the arms back onto the demonstration
            start = offset[k - 1] if k else np.zeros(len(joints_in_arms))
            offset[k:k + length] = start * _fade(length)[:, None]
            human[k:k + length] = True
        k += length
        policy = not policy
    return offset, human


def correction(n: int, cuts: list[EpisodeCut], joints_in_arms: np.ndarray, rng: np.random.Generator,
               config: RobotDemoConfig) -> tuple[np.ndarray, np.ndarray]:
    """A sub-task's DAgger episode: the policy has left the arms off the demonstration by a random
    drift of up to `drift_rad` when the stretch starts, and the operator, in control for the whole
    stretch, brings them back onto it within a human segment's length. (N, J) joint offsets, (N,)
    is_intervention."""
    offset, human = np.zeros((n, len(joints_in_arms))), np.zeros(n, bool)
    for cut in cuts:
        back = min(len(cut), _recovery_frames(rng, config))
        offset[cut.start:cut.start + back] = rng.normal(0, config.drift_rad, len(joints_in_arms)) * joints_in_arms \
            * _fade(back)[:, None]
        human[cut.start:cut.end] = True
    return offset, human


def takeover_correction(joints: np.ndarray, cut: EpisodeCut, frame: int, offsets: np.ndarray, until: int,
                        rng: np.random.Generator, config: RobotDemoConfig) -> tuple[np.ndarray, np.ndarray]:
    """The operator's correction from a takeover `frame` frames into a sub-task's stretch `cut`, where
    the policy had left the joints off the demonstration by `offsets`: the demonstration's frames from
    there to the stretch's end or, while the operator still needs to bring the joints back (a human
    segment's length however little of the stretch is left: a policy lagging a quick lift strays on
    its last frames), on into what follows, up to frame `until` (the item's end), whose last frame is
    held only where the item ends first. An operator carries on with the task as they recover; a
    sub-task's last pose held instead would label the next sub-task's start "stand still" (with it,
    post-training cost fold's validation 0.79 -> 0.38; carrying on, 0.67). (rollout frames shown,
    (F, J) joints per frame)."""
    start = cut.start + frame
    back = _recovery_frames(rng, config)
    stop = min(until, start + max(back, cut.end - start))
    frames = np.concatenate([np.arange(start, stop), np.full(max(0, back - (stop - start)), stop - 1)])
    offset = np.zeros((len(frames), joints.shape[1]))
    offset[:back] = np.asarray(offsets, float) * _fade(back)[:, None]
    return frames, joints[frames] + offset


def _recovery_frames(rng: np.random.Generator, config: RobotDemoConfig) -> int:
    """How many frames the operator takes to bring the arms back onto the demonstration."""
    return max(2, int(rng.uniform(*config.human_segment_s) * FPS))


def _fade(n: int) -> np.ndarray:
    """1 → 0 over n frames, smoothly (zero velocity at both ends)."""
    s = np.linspace(0, 1, n)
    return 1 - (3 * s**2 - 2 * s**3)


def _first_stretch(cuts: list[EpisodeCut], labels: np.ndarray, subtask: str) -> list[EpisodeCut]:
    """The rollout's first stretch of frames labelled `subtask`, as one episode of its item's task."""
    where = np.flatnonzero(labels == subtask)
    if not len(where):
        return []
    start = end = int(where[0])
    while end < len(labels) and labels[end] == subtask:
        end += 1
    item = _item_at(cuts, start)
    return [EpisodeCut(start, end, item.task if item else "fold the garment")]


def _item_at(cuts: list[EpisodeCut], frame: int) -> EpisodeCut | None:
    """The item (task episode) that holds `frame`."""
    return next((c for c in cuts if c.start <= frame < c.end), None)


def _camera_frames(renderer, camera: str, frame: str, views: list[dict], apertures: dict[str, np.ndarray],
                   times: np.ndarray):
    """One camera's rendered frames, lazily, from arguments only (the writer consumes them later)."""
    for m, t in enumerate(times):
        T = views[m][frame]
        if camera == "head":
            yield renderer.head_frame(T, float(t))
        else:
            yield renderer.wrist_frame(T, float(apertures[camera.split("_")[0]][m]), float(t))


def write_robot_demos(out: str | Path, config: RobotDemoConfig = RobotDemoConfig(), robot: str = "x2w",
                      progress=None) -> dict:
    """Write the demos (source 'robot') and DAgger rollouts (source 'dagger') into one LeRobot dataset."""
    out = Path(out).resolve()
    check_output(out, "synth-robot")  # before any rendering: refused folders cost nothing
    emb = load_embodiment(robot)
    wrong = [len(t[3]) for t in config.takeovers if len(t[3]) != len(emb.joints)]
    if wrong:  # before anything is written or rendered
        raise ValueError(f"a takeover's offsets have {wrong[0]} joints; {robot} has {len(emb.joints)}")
    features = robot_features(emb)
    retargeter = Retargeter(emb, RetargetConfig(placement=PlacementConfig(stance=config.stance)))
    cams = emb.spec.cameras
    shard = claim_output(out.with_name(out.name + ".work"), "synth-robot-work") / "demos"
    writer = ShardWriter(shard, features, codec=config.codec)
    arm_joints = np.array([any(j in emb.spec.groups.get(g, []) for g in ("left_arm", "right_arm")) for j in emb.joints], float)
    gripper_index = {s: emb.joints.index(emb.spec.grippers[s].joint) for s in SIDES}
    rollouts = ([("robot", i, None, None) for i in range(config.episodes)]
                + [("dagger", i, None, None) for i in range(config.dagger_rollouts)]
                + [("dagger", i, label, None) for label, count in config.dagger_subtasks for i in range(count)]
                + [("dagger", i, t[1], t) for i, t in enumerate(config.takeovers)])
    try:
        for number, (source, i, subtask, takeover) in enumerate(rollouts):
            seed = (takeover[0] if takeover else
                    config.seed * 1000 + (i if source == "robot" else 500 + number - config.episodes))
            shift = config.shift_for(seed)
            trajectory, items, steps = hand_trajectory(seed, config.seconds, shift)
            result = retargeter.run(trajectory)
            joints, human = result.joints, np.zeros(len(trajectory), bool)
            lower, upper = retargeter.robot.lower_upper()
            labels = np.array(step_labels(trajectory.t, steps), dtype=object)
            cuts, _ = cut_episodes(trajectory.t, np.ones(len(trajectory), bool), items, "fold the garment")
            drift_rng = np.random.default_rng([seed, 17])
            if takeover:  # from the operator's takeover on, starting where the policy left the joints
                pieces = []
                for cut in _first_stretch(cuts, labels, subtask):
                    if cut.start + takeover[2] >= cut.end - 1:
                        continue
                    item = _item_at(cuts, cut.start)
                    k, moved = takeover_correction(joints, cut, takeover[2], np.array(takeover[3]),
                                                   item.end if item else len(joints), drift_rng, config)
                    moved = np.clip(moved, lower, upper)
                    ep = build_episode(retargeter.robot, moved, result.T_world_base[k], 1 / FPS)
                    pieces.append((cut.task, k, moved, ep.state, ep.action, np.ones(len(k), bool)))
            else:
                if subtask:
                    cuts = _first_stretch(cuts, labels, subtask)
                    offset, human = correction(len(joints), cuts, arm_joints, drift_rng, config)
                    joints = np.clip(joints + offset, lower, upper)
                elif source == "dagger":  # a rollout is one episode: its segments only make sense together
                    offset, human = dagger_drift(len(joints), arm_joints, drift_rng, config)
                    joints = np.clip(joints + offset, lower, upper)
                    cuts = [EpisodeCut(cuts[0].start, cuts[-1].end, cuts[0].task)] if cuts else []
                episode = build_episode(retargeter.robot, joints, result.T_world_base, 1 / FPS)
                pieces = [(cut.task, k, joints[k], episode.state[k], episode.action[k], human[k])
                          for cut in cuts for k in [np.arange(cut.start, cut.end)]]
            renderer = RobotCameras(seed, config.seconds, config.resolution, shift)
            for task, k, piece_joints, state, action, operator in pieces:
                n = len(k)
                qs = retargeter.robot.q_from_joints(piece_joints)
                # each camera's pose per frame, in the world, and its gripper's aperture (wrist cameras)
                views = [{c: result.T_world_base[j] @ p for c, p in
                          frame_poses(retargeter.robot, q, list(cams.values())).items()} for j, q in zip(k, qs)]
                apertures = {side: np.array([emb.aperture_for_joint(side, q, (lower[g], upper[g])) for q in piece_joints[:, g]])
                             for side, g in gripper_index.items()}
                columns = {"action": action, "observation.state": state,
                           ACTION_MASK: np.ones((n, emb.action.dim), bool),
                           STATE_MASK: np.ones((n, emb.state.dim), bool),
                           "annotation.step": labels[k], "source": [source] * n, "is_intervention": operator}
                videos = {f"observation.images.{c}": _camera_frames(renderer, c, cams[c], views, apertures, trajectory.t[k])
                          for c in ("head", "left_wrist", "right_wrist")}
                writer.add_episode(task, columns, videos, extra={"source": source, "rollout": i, "seed": seed,
                                                                  "rollout_start_frame": int(k[0]),
                                                                  "garment_shift": shift})
            if progress:
                progress()
        writer.close()
    except BaseException:
        writer.abort()
        raise
    return assemble([shard], out, features, kind="synth-robot", extra_meta={"written_by": "umi2robot synth-robot",
                                                        "config": {k: v for k, v in config.__dict__.items()}})
