"""A LeRobot dataset of end-effector poses and gripper widths (UMI-style data published by others)
as gripper trajectories, named by a small YAML:

    hands:
      right:
        position: observation.state[0:3]      # a feature and the items that hold x, y, z
        rotation: observation.state[3:6]      # axis_angle (3), quaternion_xyzw / quaternion_wxyz (4), euler_xyz (3, rad)
        rotation_format: axis_angle
        width: observation.state[6]           # gripper opening (the aperture)
        image: observation.images.wrist       # optional: its wrist camera
    units: m                                  # or mm (positions and widths)
    world_from_data: [0, 0, 0, 0, 0, 0, 1]    # the table frame (z up) ← the poses' frame; default: the same

The poses must be of the gripper's TCP (UMI's convention: camera axes, z along the fingers);
`world_from_data` moves them into a z-up frame on the table, which is what retargeting places the
robot's base against (umi2robot.umi_zarr says the same of UMI's own buffers).
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np
import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError

from umi2robot.dataset.reader import DatasetError, LeRobotV3
from umi2robot.geometry import pose7_to_matrix
from umi2robot.trajectory import BimanualTrajectory, measured_trajectory, nearest_rows

ROTATION_SIZES = {"axis_angle": 3, "quaternion_xyzw": 4, "quaternion_wxyz": 4, "euler_xyz": 3}
_REFERENCE = re.compile(r"^([\w.\-]+)\[(\d+)(?::(\d+))?\]$")


class EeDatasetError(ValueError):
    """A dataset or spec that cannot be read as gripper trajectories; one sentence naming it."""


class HandSpec(BaseModel):
    model_config = ConfigDict(extra="forbid")
    position: str
    rotation: str
    rotation_format: Literal["axis_angle", "quaternion_xyzw", "quaternion_wxyz", "euler_xyz"] = "axis_angle"
    width: str
    image: str | None = None


class EeSpec(BaseModel):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)
    hands: dict[Literal["left", "right"], HandSpec] = Field(min_length=1, max_length=2)
    units: Literal["m", "mm"] = "m"
    world_from_data: list[float] = Field(default=[0, 0, 0, 0, 0, 0, 1], min_length=7, max_length=7)


def load_spec(path: str | Path) -> EeSpec:
    path = Path(path)
    try:
        return EeSpec.model_validate(yaml.safe_load(path.read_text()))
    except (OSError, yaml.YAMLError) as e:
        raise EeDatasetError(f"{path}: not readable ({str(e).splitlines()[0]})") from None
    except ValidationError as e:
        where = "; ".join(f"{'.'.join(map(str, err['loc']))}: {err['msg']}" for err in e.errors())
        raise EeDatasetError(f"{path}: {where}") from None


def _columns(reference: str, features: dict, size: int, where: str) -> tuple[str, slice]:
    match = _REFERENCE.match(reference.strip())
    if match is None:
        raise EeDatasetError(f"{where}: {reference!r} is not feature[i] or feature[a:b]")
    name, a, b = match.group(1), int(match.group(2)), match.group(3)
    columns = slice(a, int(b) if b is not None else a + 1)
    if name not in features:
        raise EeDatasetError(f"{where}: the dataset has no feature {name!r}")
    width = int(np.prod(features[name]["shape"]))
    if columns.stop > width or columns.stop - columns.start != size:
        raise EeDatasetError(f"{where}: {reference} must name {size} of the {width} items of {name}")
    return name, columns


@dataclass
class EeDataset:
    """Episodes of a LeRobot v3 dataset as trajectories; the same methods as umi_zarr.ReplayBuffer."""

    path: Path
    spec: EeSpec
    reader: object  # umi2robot.dataset.reader.LeRobotV3
    fields: dict  # side → {position|rotation|width: (feature, slice)}

    @property
    def episodes(self) -> list:
        return self.reader.episodes

    @property
    def fps(self) -> float:
        return float(self.reader.fps)

    @property
    def image_sides(self) -> list[str]:
        return [s for s, h in self.spec.hands.items() if h.image]

    def trajectory(self, k: int) -> BimanualTrajectory:
        from scipy.spatial.transform import Rotation

        columns = self.reader.episode(k)
        scale = 0.001 if self.spec.units == "mm" else 1.0
        world = pose7_to_matrix(np.asarray(self.spec.world_from_data, float))
        t_rows = np.asarray(columns["timestamp"], float) - float(columns["timestamp"][0])
        measured = {}
        for side, hand in self.spec.hands.items():
            def get(what):
                name, cols = self.fields[side][what]
                return np.asarray(columns[name], float).reshape(len(t_rows), -1)[:, cols]

            rot = get("rotation")
            fmt = hand.rotation_format
            rotation = (Rotation.from_rotvec(rot) if fmt == "axis_angle" else Rotation.from_euler("xyz", rot)
                        if fmt == "euler_xyz" else Rotation.from_quat(rot if fmt == "quaternion_xyzw" else rot[:, [1, 2, 3, 0]]))
            T = np.zeros((len(t_rows), 4, 4))
            T[:, :3, :3], T[:, :3, 3], T[:, 3, 3] = rotation.as_matrix(), get("position") * scale, 1
            T = world @ T
            width = get("width").reshape(-1) * scale
            if not (np.isfinite(T).all() and np.isfinite(width).all()):
                raise EeDatasetError(f"{self.path}: episode {k}: NaN or infinite poses or widths for the {side} hand")
            measured[side] = (T, width)
        return measured_trajectory(t_rows, measured)

    def frames(self, k: int, side: str, times: np.ndarray):
        """The side's camera frames nearest each time (s from the episode's first frame)."""
        video = self.reader.video_frames(self.spec.hands[side].image, k)
        for row in nearest_rows(times, self.fps, len(video)):
            yield video[row]


def open_ee_dataset(path: str | Path, spec: EeSpec | str | Path) -> EeDataset:
    """Check the spec against the dataset's features before anything is read or written."""
    path = Path(path)
    spec = spec if isinstance(spec, EeSpec) else load_spec(spec)
    try:
        reader = LeRobotV3(path)
    except (DatasetError, FileNotFoundError, OSError, ValueError) as e:
        raise EeDatasetError(f"{path}: not a LeRobot v3 dataset ({e})") from None
    features = reader.features
    fields = {}
    for side, hand in spec.hands.items():
        where = f"hands.{side}"
        fields[side] = {"position": _columns(hand.position, features, 3, f"{where}.position"),
                        "rotation": _columns(hand.rotation, features, ROTATION_SIZES[hand.rotation_format],
                                             f"{where}.rotation"),
                        "width": _columns(hand.width, features, 1, f"{where}.width")}
        if hand.image is not None and features.get(hand.image, {}).get("dtype") != "video":
            raise EeDatasetError(f"{where}.image: the dataset has no video feature {hand.image!r}")
    images = [h.image is not None for h in spec.hands.values()]
    if any(images) and not all(images):
        raise EeDatasetError("give an image for every hand or for none (one dataset, one set of cameras)")
    return EeDataset(path, spec, reader, fields)
