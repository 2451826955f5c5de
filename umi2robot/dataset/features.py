"""Feature specs of our datasets, as LeRobot's info.json declares them.

One spec per embodiment and source family: `umi_features` (retargeted UMI sessions: a wrist
camera per recorded gripper, the UMI-native TCP poses and apertures kept) and `robot_features` (teleoperation and DAgger
data: head camera too, `is_intervention`). Both carry the action/state masks: a dimension a source
cannot supply is False in the mask, never a silent zero.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from umi2robot.embodiment import LIMIT_MARGIN_M, LIMIT_MARGIN_RAD, Embodiment

# Columns every LeRobot dataset has; the reader and the assembler fill them.
INDEX_COLUMNS = {
    "timestamp": {"dtype": "float32", "shape": [1], "names": None},
    "frame_index": {"dtype": "int64", "shape": [1], "names": None},
    "episode_index": {"dtype": "int64", "shape": [1], "names": None},
    "index": {"dtype": "int64", "shape": [1], "names": None},
    "task_index": {"dtype": "int64", "shape": [1], "names": None},
}
SOURCES = ("umi", "robot", "dagger")
# Outside LeRobot's `action*` / `observation*` families, which its trainer takes as policy inputs
# and normalises (a bool mask cannot be): LeRobot 0.6.1 skips other keys, our reader keeps them.
ACTION_MASK, STATE_MASK = "mask.action", "mask.observation.state"
LEGACY_MASKS = {ACTION_MASK: "action_mask", STATE_MASK: "observation.state_mask"}  # datasets before 0.7
POSE_NAMES = ["x", "y", "z", "qx", "qy", "qz", "qw"]


@dataclass
class FeatureSet:
    """Per-frame data features (name → dtype/shape/names) and the camera keys stored as video."""

    data: dict[str, dict]
    cameras: list[str]  # full keys, e.g. observation.images.left_wrist
    robot_type: str
    fps: int = 30
    action_limits: dict = field(default_factory=dict)  # "lower", "upper", "margin": (A,), NaN off the joint targets


    def video_key(self, camera: str) -> str:
        return f"observation.images.{camera}"


def _common(emb: Embodiment) -> dict[str, dict]:
    return {
        "action": {"dtype": "float32", "shape": [emb.action.dim], "names": list(emb.action.names)},
        "observation.state": {"dtype": "float32", "shape": [emb.state.dim], "names": list(emb.state.names)},
        ACTION_MASK: {"dtype": "bool", "shape": [emb.action.dim], "names": list(emb.action.names)},
        STATE_MASK: {"dtype": "bool", "shape": [emb.state.dim], "names": list(emb.state.names)},
        "annotation.step": {"dtype": "string", "shape": [1], "names": None},
        "source": {"dtype": "string", "shape": [1], "names": None},
    }


def umi_features(emb: Embodiment, sides: tuple[str, ...] = ("left", "right"), cameras: bool = True) -> FeatureSet:
    """sides: the grippers recorded (one for a one-gripper recording: that camera and hand only);
    cameras: False for pose-only data (a dataset of end-effector poses without images)."""
    data = _common(emb)
    for side in sides:
        data[f"umi.{side}.tcp_pose"] = {"dtype": "float32", "shape": [7], "names": POSE_NAMES}
        data[f"umi.{side}.aperture"] = {"dtype": "float32", "shape": [1], "names": None}
        data[f"umi.{side}.aperture_confidence"] = {"dtype": "float32", "shape": [1], "names": None}
        data[f"umi.{side}.interpolated"] = {"dtype": "bool", "shape": [1], "names": None}
        # posed, but less precisely than a tracked frame may be (slam's sigma over its bound)
        data[f"umi.{side}.uncertain"] = {"dtype": "bool", "shape": [1], "names": None}
    data["retarget.base_pose"] = {"dtype": "float32", "shape": [7], "names": POSE_NAMES}  # robot base in the UMI world
    return FeatureSet(data, [f"observation.images.{s}_wrist" for s in sides] if cameras else [], emb.name,
                      action_limits=action_limits(emb))


def robot_features(emb: Embodiment) -> FeatureSet:
    data = _common(emb)
    data["is_intervention"] = {"dtype": "bool", "shape": [1], "names": None}
    cameras = [f"observation.images.{c}" for c in ("head", "left_wrist", "right_wrist")]
    return FeatureSet(data, cameras, emb.name, action_limits=action_limits(emb))


def action_limits(emb: Embodiment) -> dict[str, np.ndarray]:
    """The URDF limits of each action dim that is a joint target, and the margin within which the
    dataset's stats count it "at a limit" (the wheel velocities have none: NaN)."""
    lower, upper, revolute = emb.joint_limits()
    out = {k: np.full(emb.action.dim, np.nan) for k in ("lower", "upper", "margin")}
    targets = emb.action.block("joint_position")
    for d in range(targets.slice.start, targets.slice.stop):
        j = emb.joints.index(emb.action.names[d].rsplit(".", 1)[0])
        out["lower"][d], out["upper"][d] = lower[j], upper[j]
        out["margin"][d] = LIMIT_MARGIN_RAD if revolute[j] else LIMIT_MARGIN_M
    return out
