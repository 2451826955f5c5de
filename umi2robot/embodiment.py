"""Embodiment specs: one YAML per robot maps joint, frame and camera names to the learning layouts.

The spec is immutable once loaded (like a pinocchio `Model`); per-episode state lives elsewhere.
Nothing outside this module knows an index into an action or state vector: code asks a `Layout`
for a block or an item by name.

    emb = load_embodiment("x2w")
    vec, mask = emb.state.pack({"joint_position": q, "joint_velocity": qd})   # torques masked
    q = emb.state.unpack(vec)["joint_position"]
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path
from typing import Literal

import numpy as np
import yaml
from pydantic import Field, ValidationError, model_validator

from umi2robot.config_files import StrictModel, validation_problems

ASSETS = Path(__file__).parent / "assets"
POSE_ITEMS = ("x", "y", "z", "qx", "qy", "qz", "qw")
JOINT_KINDS = {"joint_position": "pos", "joint_velocity": "vel", "joint_effort": "effort"}
WHEEL_KINDS = {"wheel_position": "pos", "wheel_velocity": "vel", "wheel_effort": "effort"}


LIMIT_MARGIN_RAD, LIMIT_MARGIN_M = 0.02, 0.001  # "at a limit": this close to it (revolute / prismatic joints)


class EmbodimentError(ValueError):
    """A spec that cannot be used; the message lists every problem, one sentence each."""


# ---- the YAML schema -------------------------------------------------------------------------


class OmniBase(StrictModel):
    """Omni wheels on a circle, each rolling along its tangent; omni3: exactly three."""

    type: Literal["omni", "omni3"]
    wheel_radius: float = Field(gt=0)
    base_radius: float = Field(gt=0)
    wheel_angles: list[float] = Field(min_length=3)  # radians, wheel positions on the base, `wheels` order

    def wheel_positions(self) -> np.ndarray:
        a = np.asarray(self.wheel_angles)
        return self.base_radius * np.stack([np.cos(a), np.sin(a)], axis=1)

    def wheel_matrix(self) -> np.ndarray:
        a = np.asarray(self.wheel_angles)
        return np.stack([-np.sin(a), np.cos(a), np.full(len(a), self.base_radius)], axis=1) / self.wheel_radius


class MecanumBase(StrictModel):
    """Four mecanum wheels, rollers at 45° (an X seen from above); `wheels` in the order front-left,
    front-right, rear-left, rear-right, at (±half_length, ±half_width) from the base origin."""

    type: Literal["mecanum"]
    wheel_radius: float = Field(gt=0)
    half_length: float = Field(gt=0)
    half_width: float = Field(gt=0)

    def wheel_positions(self) -> np.ndarray:
        lx, ly = self.half_length, self.half_width
        return np.array([[lx, ly], [lx, -ly], [-lx, ly], [-lx, -ly]])

    def wheel_matrix(self) -> np.ndarray:
        k = self.half_length + self.half_width
        return np.array([[1, -1, -k], [1, 1, k], [1, 1, -k], [1, -1, k]]) / self.wheel_radius


class DifferentialBase(StrictModel):
    """Two wheels on one axle (`wheels`: left, right) track_width apart: no sideways motion
    (non-holonomic), a base twist's vy must be 0."""

    type: Literal["differential"]
    wheel_radius: float = Field(gt=0)
    track_width: float = Field(gt=0)

    def wheel_positions(self) -> np.ndarray:
        return np.array([[np.nan, self.track_width / 2], [np.nan, -self.track_width / 2]])  # x: anywhere on the axle

    def wheel_matrix(self) -> np.ndarray:
        half = self.track_width / 2
        return np.array([[1, 0, -half], [1, 0, half]]) / self.wheel_radius


class FixedBase(StrictModel):
    type: Literal["fixed"]


WHEEL_COUNT = {"omni3": 3, "mecanum": 4, "differential": 2, "fixed": 0}  # omni: len(wheel_angles)


class GripperSpec(StrictModel):
    joint: str
    aperture_range: tuple[float, float]  # metres at the joint's lower and upper limit


class BlockSpec(StrictModel):
    kind: Literal[
        "joint_position", "joint_velocity", "joint_effort",
        "wheel_position", "wheel_velocity", "wheel_effort", "ee_pose",
    ]
    side: Literal["left", "right"] | None = None  # ee_pose only

    @model_validator(mode="after")
    def _side_iff_pose(self):
        if (self.kind == "ee_pose") != (self.side is not None):
            raise ValueError("`side` is required for ee_pose blocks and allowed only there")
        return self


class EmbodimentSpec(StrictModel):
    name: str
    urdf: str
    base: OmniBase | MecanumBase | DifferentialBase | FixedBase = Field(discriminator="type")
    joints: list[str] = Field(min_length=1)
    wheels: list[str] = []
    passive: list[str] = []  # URDF joints that are neither driven nor followed: held at 0 (e.g. the wheels of a base used as fixed)
    groups: dict[str, list[str]]
    tcp_frames: dict[Literal["left", "right"], str]
    cameras: dict[str, str]
    grippers: dict[Literal["left", "right"], GripperSpec]
    umi_tcp_to_robot_tcp: list[float] = Field(min_length=7, max_length=7)
    home: dict[str, float]
    collision_pairs: list[tuple[str, str]] = []
    action: list[BlockSpec]
    state: list[BlockSpec]
    action_dim: int
    state_dim: int


# ---- layouts ---------------------------------------------------------------------------------


@dataclass(frozen=True)
class Block:
    name: str
    kind: str
    items: tuple[str, ...]  # item names, e.g. "left_elbow.pos" or "left_ee.qw"
    start: int

    @property
    def slice(self) -> slice:
        return slice(self.start, self.start + len(self.items))


@dataclass(frozen=True)
class Layout:
    """An ordered list of named blocks making up one flat vector (action or state)."""

    blocks: tuple[Block, ...]

    @property
    def dim(self) -> int:
        return sum(len(b.items) for b in self.blocks)

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(item for b in self.blocks for item in b.items)

    def block(self, name: str) -> Block:
        for b in self.blocks:
            if b.name == name:
                return b
        raise KeyError(f"no block {name!r} in this layout; blocks are {[b.name for b in self.blocks]}")

    def index(self, item: str) -> int:
        try:
            return self.names.index(item)
        except ValueError:
            raise KeyError(f"no item {item!r} in this layout") from None

    def pack(self, values: dict[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
        """Blocks by name → (vector(s), validity mask). Blocks not given are zero and masked False."""
        unknown = set(values) - {b.name for b in self.blocks}
        if unknown:
            raise KeyError(f"unknown blocks {sorted(unknown)}; blocks are {[b.name for b in self.blocks]}")
        lead = next((np.shape(v)[:-1] for v in values.values()), ())
        vec = np.zeros((*lead, self.dim))
        mask = np.zeros(self.dim, dtype=bool)
        for name, value in values.items():
            b = self.block(name)
            value = np.asarray(value, dtype=float)
            if value.shape[-1] != len(b.items):
                raise ValueError(f"block {name!r} has {len(b.items)} items, got an array of shape {value.shape}")
            vec[..., b.slice] = value
            mask[b.slice] = True
        return vec, mask

    def unpack(self, vec: np.ndarray) -> dict[str, np.ndarray]:
        vec = np.asarray(vec)
        if vec.shape[-1] != self.dim:
            raise ValueError(f"expected vectors of size {self.dim}, got shape {vec.shape}")
        return {b.name: vec[..., b.slice] for b in self.blocks}


def _build_layout(blocks: list[BlockSpec], joints: list[str], wheels: list[str]) -> Layout:
    out, start = [], 0
    for spec in blocks:
        if spec.kind in JOINT_KINDS:
            name, items = spec.kind, tuple(f"{j}.{JOINT_KINDS[spec.kind]}" for j in joints)
        elif spec.kind in WHEEL_KINDS:
            name, items = spec.kind, tuple(f"{w}.{WHEEL_KINDS[spec.kind]}" for w in wheels)
        else:
            name, items = f"{spec.side}_ee_pose", tuple(f"{spec.side}_ee.{p}" for p in POSE_ITEMS)
        out.append(Block(name, spec.kind, items, start))
        start += len(items)
    return Layout(tuple(out))


# ---- the embodiment --------------------------------------------------------------------------


@dataclass(frozen=True)
class Embodiment:
    spec: EmbodimentSpec
    path: Path  # the YAML file
    action: Layout
    state: Layout

    @property
    def name(self) -> str:
        return self.spec.name

    @property
    def urdf_path(self) -> Path:
        return (self.path.parent / self.spec.urdf).resolve()

    @property
    def joints(self) -> list[str]:
        return self.spec.joints

    @property
    def wheels(self) -> list[str]:
        return self.spec.wheels

    @cached_property
    def mimics(self) -> dict[str, tuple[str, float, float]]:
        """URDF <mimic> joints: follower → (leader in `joints`, multiplier, offset). Followed, not
        actuated: q_follower = multiplier · q_leader + offset, never an action or state dim."""
        joints, _ = _urdf_summary(self.urdf_path)
        return {n: j["mimic"] for n, j in joints.items() if j.get("mimic")}

    def joint_limits(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(lower, upper, revolute) in `joints` order, read off the URDF; revolute False: prismatic."""
        return self._limits

    @cached_property
    def _limits(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        joints, _ = _urdf_summary(self.urdf_path)
        lower = np.array([joints[j]["lower"] for j in self.joints])
        upper = np.array([joints[j]["upper"] for j in self.joints])
        return lower, upper, np.array([joints[j]["type"] == "revolute" for j in self.joints])

    def time_at_limit(self, joints: np.ndarray) -> np.ndarray:
        """(J,) fraction of the frames (N, J) each joint spends within LIMIT_MARGIN_RAD (revolute) or
        LIMIT_MARGIN_M (prismatic: the fingers, closed on an object by design) of a URDF limit."""
        lower, upper, revolute = self.joint_limits()
        if len(joints) == 0:
            return np.zeros(len(self.joints))
        margin = np.where(revolute, LIMIT_MARGIN_RAD, LIMIT_MARGIN_M)
        return ((joints < lower + margin) | (joints > upper - margin)).mean(axis=0)

    def home_vector(self) -> np.ndarray:
        """Home joint positions in `joints` order (joints not listed in `home` are at 0)."""
        return np.array([self.spec.home.get(j, 0.0) for j in self.spec.joints])

    def joint_for_aperture(self, side: str, aperture: np.ndarray, limits: tuple[float, float]) -> np.ndarray:
        """Gripper joint position that gives `aperture` (m), clipped to the joint's range."""
        lo_ap, hi_ap = self.spec.grippers[side].aperture_range
        frac = (np.asarray(aperture, dtype=float) - lo_ap) / (hi_ap - lo_ap)
        return limits[0] + np.clip(frac, 0.0, 1.0) * (limits[1] - limits[0])

    def aperture_for_joint(self, side: str, q: np.ndarray, limits: tuple[float, float]) -> np.ndarray:
        """The inverse of `joint_for_aperture`: the aperture (m) a gripper joint position gives."""
        lo_ap, hi_ap = self.spec.grippers[side].aperture_range
        frac = (np.asarray(q, dtype=float) - limits[0]) / (limits[1] - limits[0])
        return lo_ap + np.clip(frac, 0.0, 1.0) * (hi_ap - lo_ap)

    def wheel_velocities(self, v_base: np.ndarray) -> np.ndarray:
        """Base twist (vx, vy, wz) in the base frame → wheel angular velocities (rad/s), `wheels` order."""
        return np.asarray(v_base, dtype=float) @ self._wheel_matrix().T

    def base_twist(self, wheel_velocity: np.ndarray) -> np.ndarray:
        """The inverse (least squares for more wheels than 3 dofs; vy = 0 for a differential base):
        wheel angular velocities (rad/s) → base twist (vx, vy, wz)."""
        return np.asarray(wheel_velocity, dtype=float) @ np.linalg.pinv(self._wheel_matrix()).T

    def _wheel_matrix(self) -> np.ndarray:
        base = self.spec.base
        if isinstance(base, FixedBase):
            raise EmbodimentError(f"{self.path}: robot {self.name!r} has a fixed base and no wheels")
        return base.wheel_matrix()


def _urdf_summary(urdf: Path) -> tuple[dict[str, dict], set[str]]:
    """Joint name → {type, parent, child, lower, upper, xyz, rpy, mimic}, and the set of link names,
    read without pinocchio."""
    root = ET.parse(urdf).getroot()
    joints = {}
    for j in root.findall("joint"):  # the robot's own: <ros2_control> and <transmission> have <joint> children too
        limit = j.find("limit")
        lower = float(limit.get("lower", -math.inf)) if limit is not None else -math.inf
        upper = float(limit.get("upper", math.inf)) if limit is not None else math.inf
        if j.get("type") == "continuous":
            lower, upper = -math.inf, math.inf
        origin = j.find("origin")
        xyz = [float(v) for v in origin.get("xyz", "0 0 0").split()] if origin is not None else [0.0, 0.0, 0.0]
        rpy = [float(v) for v in origin.get("rpy", "0 0 0").split()] if origin is not None else [0.0, 0.0, 0.0]
        mimic = j.find("mimic")
        follows = None if mimic is None else (mimic.get("joint"), float(mimic.get("multiplier", 1.0)),
                                                 float(mimic.get("offset", 0.0)))
        joints[j.get("name")] = {"type": j.get("type"), "parent": j.find("parent").get("link"),
                                 "child": j.find("child").get("link"), "lower": lower, "upper": upper, "xyz": xyz,
                                 "rpy": rpy, "mimic": follows}
    return joints, {link.get("name") for link in root.findall("link")}


def _joint_positions(joints: dict[str, dict]) -> dict[str, tuple[float, float]]:
    """Each joint's (x, y) in the URDF root link's frame at zero joint positions (origins composed
    down the tree: a wheel may hang from a suspension link); joints: `_urdf_summary`'s."""
    from scipy.spatial.transform import Rotation

    by_child, out = {}, {}
    for name, j in joints.items():
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = Rotation.from_euler("xyz", j["rpy"]).as_matrix(), j["xyz"]
        by_child[j["child"]] = (name, j["parent"], T)

    def pose_of(link: str, depth: int = 0) -> np.ndarray:
        if link not in by_child or depth > 200:
            return np.eye(4)
        _, parent, T = by_child[link]
        return pose_of(parent, depth + 1) @ T

    for child, (name, parent, T) in by_child.items():
        p = pose_of(parent) @ T
        out[name] = (float(p[0, 3]), float(p[1, 3]))
    return out


def _check_against_urdf(spec: EmbodimentSpec, urdf: Path, action: Layout, state: Layout) -> list[str]:
    problems: list[str] = []
    joints, links = _urdf_summary(urdf)
    movable = {n for n, j in joints.items() if j["type"] in ("revolute", "prismatic", "continuous")}
    for name in spec.joints:
        if name not in joints:
            problems.append(f"joint {name!r} is not in the URDF {urdf.name}")
        elif joints[name]["type"] not in ("revolute", "prismatic"):
            problems.append(f"joint {name!r} is {joints[name]['type']} in the URDF; controlled joints must be revolute or prismatic")
    for name in spec.wheels:
        if joints.get(name, {}).get("type") != "continuous":
            problems.append(f"wheel {name!r} is not a continuous joint of the URDF {urdf.name}")
    if len(set(spec.joints)) != len(spec.joints) or set(spec.joints) & set(spec.wheels):
        problems.append("joint and wheel names must be unique")
    for name in spec.joints:
        if joints.get(name, {}).get("mimic"):
            problems.append(f"joint {name!r} is a <mimic> of {joints[name]['mimic'][0]!r} in the URDF: it follows, "
                            "leave it out of `joints`")
    followers = {n for n, j in joints.items() if j.get("mimic")}
    for name in sorted(followers):
        leader = joints[name]["mimic"][0]
        if leader not in spec.joints:
            problems.append(f"URDF joint {name!r} mimics {leader!r}, which is not in `joints`")
    for name in spec.passive:
        if name not in movable:
            problems.append(f"passive joint {name!r} is not a movable joint of the URDF {urdf.name}")
    unlisted = movable - set(spec.joints) - set(spec.wheels) - set(spec.passive) - followers
    if unlisted:
        problems.append(f"URDF joints {sorted(unlisted)} are neither in `joints`, `wheels` nor `passive`")
    base = spec.base
    count = WHEEL_COUNT.get(base.type, len(getattr(base, "wheel_angles", [])))
    if len(spec.wheels) != count:
        problems.append(f"a {base.type} base needs {count} wheels in `wheels`, it lists {len(spec.wheels)}")
    elif count:
        where = _joint_positions(joints)  # in the root link's frame: wheels may hang from suspension links
        for name, expected in zip(spec.wheels, base.wheel_positions()):
            x, y = where.get(name, (math.nan, math.nan))
            off = abs(y - expected[1]) if math.isnan(expected[0]) else math.dist((x, y), expected)
            if not off <= 1e-3:
                shown = "on the axle at y = " + f"{expected[1]:.3f}" if math.isnan(expected[0]) else \
                    f"({expected[0]:.3f}, {expected[1]:.3f})"
                problems.append(f"wheel {name!r} sits at ({x:.3f}, {y:.3f}) in the URDF, not where the base's "
                                f"dimensions put it, {shown}")
    for group, names in spec.groups.items():
        missing = set(names) - set(spec.joints) - set(spec.wheels)
        if missing:
            problems.append(f"group {group!r} names unknown joints {sorted(missing)}")
    frames = {**{f"tcp_frames.{k}": v for k, v in spec.tcp_frames.items()},
              **{f"cameras.{k}": v for k, v in spec.cameras.items()}}
    for where, frame in frames.items():
        if frame not in links:
            problems.append(f"{where} names frame {frame!r}, which is not a link of the URDF {urdf.name}")
    for side, gripper in spec.grippers.items():
        if gripper.joint not in spec.joints:
            problems.append(f"grippers.{side}.joint {gripper.joint!r} is not one of `joints`")
    for name, value in spec.home.items():
        j = joints.get(name)
        if j is None or name not in spec.joints:
            problems.append(f"home names {name!r}, which is not one of `joints`")
        elif not j["lower"] <= value <= j["upper"]:
            problems.append(f"home value {value} of {name!r} is outside its limits [{j['lower']}, {j['upper']}]")
    for a, b in spec.collision_pairs:
        for link in (a, b):
            if link not in links:
                problems.append(f"collision pair ({a}, {b}) names {link!r}, which is not a link of the URDF")
    q = np.asarray(spec.umi_tcp_to_robot_tcp[3:])
    if abs(np.linalg.norm(q) - 1.0) > 1e-6:
        problems.append("umi_tcp_to_robot_tcp must end in a unit quaternion (qx qy qz qw)")
    for label, layout, expected in (("action", action, spec.action_dim), ("state", state, spec.state_dim)):
        if layout.dim != expected:
            problems.append(f"the {label} layout has {layout.dim} dimensions but {label}_dim says {expected}")
        if len({b.name for b in layout.blocks}) != len(layout.blocks):
            problems.append(f"the {label} layout repeats a block")
    return problems


def resolve_embodiment_path(robot: str | Path) -> Path:
    """`x2w` (a shipped robot) or a path to an embodiment YAML."""
    path = Path(robot)
    if path.suffix in (".yaml", ".yml"):
        return path
    shipped = ASSETS / str(robot) / f"{robot}.yaml"
    if not shipped.exists():
        names = sorted(p.name for p in ASSETS.iterdir() if (p / f"{p.name}.yaml").exists())
        raise EmbodimentError(f"unknown robot {robot!r}: give a shipped robot ({', '.join(names)}) or an embodiment YAML path")
    return shipped


def load_embodiment(robot: str | Path = "x2w") -> Embodiment:
    """Load and validate an embodiment; raises `EmbodimentError` listing every problem."""
    path = resolve_embodiment_path(robot)
    if not path.exists():
        raise EmbodimentError(f"{path}: embodiment file does not exist")
    try:
        raw = yaml.safe_load(path.read_text())
        spec = EmbodimentSpec.model_validate(raw)
    except yaml.YAMLError as e:
        raise EmbodimentError(f"{path}: not valid YAML ({e})") from None
    except ValidationError as e:
        raise EmbodimentError(f"{path}: {validation_problems(e)}") from None
    urdf = (path.parent / spec.urdf).resolve()
    if not urdf.exists():
        raise EmbodimentError(f"{path}: its URDF {urdf} does not exist")
    action = _build_layout(spec.action, spec.joints, spec.wheels)
    state = _build_layout(spec.state, spec.joints, spec.wheels)
    try:
        problems = _check_against_urdf(spec, urdf, action, state)
    except ET.ParseError as e:
        raise EmbodimentError(f"{urdf}: not a readable URDF ({e})") from None
    if problems:
        raise EmbodimentError(f"{path} does not match {urdf.name}: " + "; ".join(problems))
    return Embodiment(spec, path, action, state)
