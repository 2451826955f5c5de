"""A small URDF writer: links with primitive geometry and consistent inertias, joints, frames.

The shipped robot models (`umi2robot/assets/*/*.urdf`) are generated from the scripts in
`umi2robot/assets/build_robots.py` with this writer, so dimensions, masses and limits live in one
readable place and the inertias always match the collision primitives.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field


@dataclass(frozen=True)
class Box:
    size: tuple[float, float, float]

    def inertia(self, m: float) -> tuple[float, float, float]:
        x, y, z = self.size
        return (m * (y * y + z * z) / 12, m * (x * x + z * z) / 12, m * (x * x + y * y) / 12)


@dataclass(frozen=True)
class Cylinder:
    """Axis along the local z of its origin."""

    radius: float
    length: float

    def inertia(self, m: float) -> tuple[float, float, float]:
        r, h = self.radius, self.length
        side = m * (3 * r * r + h * h) / 12
        return (side, side, m * r * r / 2)


@dataclass(frozen=True)
class Sphere:
    radius: float

    def inertia(self, m: float) -> tuple[float, float, float]:
        i = 2 * m * self.radius**2 / 5
        return (i, i, i)


Shape = Box | Cylinder | Sphere
Vec3 = tuple[float, float, float]


@dataclass
class Link:
    name: str
    mass: float = 0.0
    shape: Shape | None = None  # one primitive: used for visual, collision and inertia
    xyz: Vec3 = (0.0, 0.0, 0.0)  # primitive (and centre of mass) placement in the link frame
    rpy: Vec3 = (0.0, 0.0, 0.0)
    color: str = "0.7 0.7 0.7 1"


@dataclass
class Joint:
    name: str
    kind: str  # revolute | continuous | prismatic | fixed
    parent: str
    child: str
    xyz: Vec3 = (0.0, 0.0, 0.0)
    rpy: Vec3 = (0.0, 0.0, 0.0)
    axis: Vec3 = (0.0, 0.0, 1.0)
    lower: float = 0.0
    upper: float = 0.0
    velocity: float = 0.0
    effort: float = 0.0


@dataclass
class Robot:
    name: str
    links: list[Link] = field(default_factory=list)
    joints: list[Joint] = field(default_factory=list)

    def link(self, *args, **kwargs) -> Link:
        link = Link(*args, **kwargs)
        self.links.append(link)
        return link

    def joint(self, *args, **kwargs) -> Joint:
        joint = Joint(*args, **kwargs)
        self.joints.append(joint)
        return joint

    def frame(self, name: str, parent: str, xyz: Vec3, rpy: Vec3 = (0.0, 0.0, 0.0)) -> None:
        """A massless link on a fixed joint: pinocchio turns it into an operational frame."""
        self.link(name)
        self.joint(f"{name}_fixed", "fixed", parent, name, xyz=xyz, rpy=rpy)

    def to_xml(self) -> str:
        root = ET.Element("robot", name=self.name)
        for link in self.links:
            root.append(_link_xml(link))
        for joint in self.joints:
            root.append(_joint_xml(joint))
        ET.indent(root)
        return '<?xml version="1.0"?>\n' + ET.tostring(root, encoding="unicode") + "\n"


def _fmt(values) -> str:
    return " ".join(f"{v:.6g}" for v in values)


def _geometry_xml(shape: Shape) -> ET.Element:
    geometry = ET.Element("geometry")
    if isinstance(shape, Box):
        ET.SubElement(geometry, "box", size=_fmt(shape.size))
    elif isinstance(shape, Cylinder):
        ET.SubElement(geometry, "cylinder", radius=f"{shape.radius:.6g}", length=f"{shape.length:.6g}")
    else:
        ET.SubElement(geometry, "sphere", radius=f"{shape.radius:.6g}")
    return geometry


def _rotate_inertia(diag: Vec3, rpy: Vec3) -> tuple[float, ...]:
    """Inertia of a primitive placed with `rpy`, expressed in the link frame (ixx ixy ixz iyy iyz izz)."""
    r, p, y = rpy
    cr, sr, cp, sp, cy, sy = math.cos(r), math.sin(r), math.cos(p), math.sin(p), math.cos(y), math.sin(y)
    rot = [
        [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
        [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
        [-sp, cp * sr, cp * cr],
    ]
    full = [[sum(rot[i][k] * diag[k] * rot[j][k] for k in range(3)) for j in range(3)] for i in range(3)]
    return (full[0][0], full[0][1], full[0][2], full[1][1], full[1][2], full[2][2])


def _link_xml(link: Link) -> ET.Element:
    element = ET.Element("link", name=link.name)
    if link.mass > 0 and link.shape is not None:
        inertial = ET.SubElement(element, "inertial")
        ET.SubElement(inertial, "origin", xyz=_fmt(link.xyz), rpy="0 0 0")
        ET.SubElement(inertial, "mass", value=f"{link.mass:.6g}")
        keys = ("ixx", "ixy", "ixz", "iyy", "iyz", "izz")
        values = _rotate_inertia(link.shape.inertia(link.mass), link.rpy)
        ET.SubElement(inertial, "inertia", {k: f"{v:.6g}" for k, v in zip(keys, values)})
    if link.shape is not None:
        for tag in ("visual", "collision"):
            part = ET.SubElement(element, tag)
            ET.SubElement(part, "origin", xyz=_fmt(link.xyz), rpy=_fmt(link.rpy))
            part.append(_geometry_xml(link.shape))
            if tag == "visual":
                material = ET.SubElement(part, "material", name=f"{link.name}_color")
                ET.SubElement(material, "color", rgba=link.color)
    return element


def _joint_xml(joint: Joint) -> ET.Element:
    element = ET.Element("joint", name=joint.name, type=joint.kind)
    ET.SubElement(element, "parent", link=joint.parent)
    ET.SubElement(element, "child", link=joint.child)
    ET.SubElement(element, "origin", xyz=_fmt(joint.xyz), rpy=_fmt(joint.rpy))
    if joint.kind != "fixed":
        ET.SubElement(element, "axis", xyz=_fmt(joint.axis))
        limit = {"velocity": f"{joint.velocity:.6g}", "effort": f"{joint.effort:.6g}"}
        if joint.kind != "continuous":
            limit |= {"lower": f"{joint.lower:.6g}", "upper": f"{joint.upper:.6g}"}
        ET.SubElement(element, "limit", limit)
    return element
