"""Writes the URDFs of the shipped robots: `python -m umi2robot.assets.build_robots`.

X2W (the XR-2 paper's robot, DESIGN.md §4): a three-wheel omnidirectional base, a 4-DoF waist
(yaw, lower pitch, upper pitch, roll: the two pitches let the torso crouch or bend to the floor),
a 2-DoF head with the head camera, two 7-DoF arms each with a 1-DoF parallel gripper, a wrist camera
and a TCP frame. Dimensions are human scale: shoulders at 1.15 m, reach ~0.7 m. The real URDF is not
public; these numbers are plausible, not measured.

DualArm: a different, fixed-base robot (a pedestal torso with two 6-DoF arms, no head joints, no
wheels). It exists to prove that no stage hard-codes X2W.

A test regenerates both files and compares them with the shipped ones.
"""

from __future__ import annotations

import math
from pathlib import Path

from umi2robot.urdf_builder import Box, Cylinder, Robot, Sphere

ASSETS = Path(__file__).parent
PI = math.pi

# The wrist camera and TCP frames use the camera convention (z out of the lens, y down in the
# image, towards the fingers) so that the UMI camera->TCP offset carries over unchanged.
# In the hand frame (z along the forearm towards the wrist, x "up" off the back of the hand):
# z_cam = -z_hand, y_cam = -x_hand, x_cam = -y_hand.
CAMERA_RPY_IN_HAND = (PI, 0.0, -PI / 2)
UMI_CAMERA_TO_TCP = (0.0, 0.086, 0.21965)  # metres, in the camera frame (DESIGN.md §5)


def _arm(robot: Robot, side: str, parent: str, shoulder_xyz, chain: list[tuple], upper: float, fore: float) -> None:
    """A human-like arm hanging along -z of `parent` at zero configuration.

    `chain` lists (joint suffix, axis, lower, upper, velocity, effort) from shoulder to wrist: three
    shoulder joints, the elbow after the upper arm, an optional forearm roll mid-forearm, and the
    wrist joints at the wrist point.
    """
    sign = 1.0 if side == "left" else -1.0
    has_roll = any(c[0] == "wrist_roll" for c in chain)
    elbow_to_next = 0.4 * fore if has_roll else fore
    grey = "0.3 0.3 0.35 1"
    # (shape, centre) of the link each joint moves, and the offset of the next joint.
    bodies = {
        # The upper arm's collision body starts below the shoulder housing, which never meets the chest.
        "shoulder_yaw": (Cylinder(0.045, upper - 0.12), -upper / 2 - 0.03, -upper),
        "elbow": (Cylinder(0.04, elbow_to_next - 0.04), -elbow_to_next / 2, -elbow_to_next),
        "wrist_roll": (Cylinder(0.035, fore - elbow_to_next - 0.04), -(fore - elbow_to_next) / 2,
                       -(fore - elbow_to_next)),
    }
    prev, xyz = parent, shoulder_xyz
    for suffix, axis, lo, hi, vel, eff in chain:
        name = f"{side}_{suffix}"
        if side == "right" and suffix in ("shoulder_roll", "shoulder_yaw"):
            lo, hi = -hi, -lo  # mirror image: rotations about x and z change sign
        link = f"{name}_link"
        shape, centre, next_offset = bodies.get(suffix, (Sphere(0.03), 0.0, 0.0))
        mass = {"shoulder_yaw": 2.0, "elbow": 1.2, "wrist_roll": 0.8}.get(suffix, 0.3)
        robot.link(link, mass, shape, xyz=(0, 0, centre), color=grey)
        robot.joint(name, "revolute", prev, link, xyz=xyz, axis=axis, lower=lo, upper=hi, velocity=vel, effort=eff)
        prev, xyz = link, (0.0, 0.0, next_offset)
    # Hand: palm box, one prismatic finger (aperture = 2 q: the mirror finger is mechanically
    # coupled and not modelled as a joint, so the joint count stays that of the real robot).
    hand = f"{side}_hand"
    robot.link(hand, 0.6, Box((0.05, 0.10, 0.09)), xyz=(0, 0, -0.055), color="0.15 0.15 0.15 1")
    robot.joint(f"{side}_hand_fixed", "fixed", prev, hand)
    finger = f"{side}_finger"
    robot.link(finger, 0.05, Box((0.02, 0.012, 0.07)), xyz=(0, 0, -0.035), color="0.8 0.5 0.1 1")
    robot.joint(f"{side}_gripper", "prismatic", hand, finger, xyz=(0, 0, -0.10), axis=(0, sign, 0),
                lower=0.0, upper=0.045, velocity=0.2, effort=60.0)
    camera_xyz = (0.086, 0.0, -0.16 + UMI_CAMERA_TO_TCP[2])
    robot.frame(f"{side}_wrist_camera", hand, xyz=camera_xyz, rpy=CAMERA_RPY_IN_HAND)
    robot.frame(f"{side}_tcp", hand, xyz=(0.0, 0.0, -0.16), rpy=CAMERA_RPY_IN_HAND)


ARM7 = [  # suffix, axis, lower, upper, velocity (rad/s), effort (N m)
    ("shoulder_pitch", (0, 1, 0), -3.1, 1.0, 3.0, 60.0),
    ("shoulder_roll", (1, 0, 0), -0.35, 2.8, 3.0, 60.0),
    ("shoulder_yaw", (0, 0, 1), -2.8, 2.8, 3.5, 30.0),
    ("elbow", (0, 1, 0), -2.6, 0.05, 3.5, 40.0),
    ("wrist_roll", (0, 0, 1), -2.9, 2.9, 4.0, 12.0),
    ("wrist_pitch", (0, 1, 0), -1.6, 1.6, 4.0, 12.0),
    ("wrist_yaw", (1, 0, 0), -1.0, 1.0, 4.0, 12.0),
]

ARM6 = [
    ("shoulder_pitch", (0, 1, 0), -3.1, 1.0, 2.5, 80.0),
    ("shoulder_roll", (1, 0, 0), -0.35, 2.8, 2.5, 80.0),
    ("shoulder_yaw", (0, 0, 1), -2.8, 2.8, 3.0, 40.0),
    ("elbow", (0, 1, 0), -2.6, 0.05, 3.0, 40.0),
    ("wrist_pitch", (0, 1, 0), -1.8, 1.8, 4.0, 12.0),
    ("wrist_yaw", (1, 0, 0), -1.2, 1.2, 4.0, 12.0),
]

X2W_WHEEL_ANGLES = (PI / 2, PI / 2 + 2 * PI / 3, PI / 2 + 4 * PI / 3)
X2W_WHEEL_RADIUS = 0.06
X2W_WHEEL_BASE_RADIUS = 0.22


def build_x2w() -> Robot:
    robot = Robot("x2w")
    robot.link("base_link", 35.0, Cylinder(0.27, 0.22), xyz=(0, 0, 0.19), color="0.85 0.85 0.88 1")
    for i, angle in enumerate(X2W_WHEEL_ANGLES):
        link = f"wheel_{i}_link"
        robot.link(link, 1.2, Cylinder(X2W_WHEEL_RADIUS, 0.035), rpy=(0.0, PI / 2, 0.0), color="0.1 0.1 0.1 1")
        r = X2W_WHEEL_BASE_RADIUS
        robot.joint(f"wheel_{i}", "continuous", "base_link", link,
                    xyz=(r * math.cos(angle), r * math.sin(angle), X2W_WHEEL_RADIUS),
                    rpy=(0.0, 0.0, angle), axis=(1, 0, 0), velocity=25.0, effort=20.0)
    robot.link("waist_yaw_link", 3.0, Cylinder(0.12, 0.05), xyz=(0, 0, 0.025))
    robot.joint("waist_yaw", "revolute", "base_link", "waist_yaw_link", xyz=(0, 0, 0.30),
                lower=-2.6, upper=2.6, velocity=1.5, effort=150.0)
    robot.link("lower_torso", 8.0, Box((0.18, 0.26, 0.40)), xyz=(0, 0, 0.20), color="0.85 0.85 0.88 1")
    robot.joint("waist_pitch_lower", "revolute", "waist_yaw_link", "lower_torso", xyz=(0, 0, 0.05),
                axis=(0, 1, 0), lower=-0.3, upper=1.4, velocity=1.5, effort=200.0)
    robot.link("upper_torso_pitch_link", 1.0, Sphere(0.05))
    robot.joint("waist_pitch_upper", "revolute", "lower_torso", "upper_torso_pitch_link", xyz=(0, 0, 0.40),
                axis=(0, 1, 0), lower=-1.5, upper=1.2, velocity=1.5, effort=150.0)
    # The chest narrows below the shoulders, so the upper arms can swing in front of the body.
    robot.link("torso", 12.0, Box((0.18, 0.22, 0.26)), xyz=(0, 0, 0.23), color="0.85 0.85 0.88 1")
    robot.joint("waist_roll", "revolute", "upper_torso_pitch_link", "torso", xyz=(0, 0, 0.05),
                axis=(1, 0, 0), lower=-0.5, upper=0.5, velocity=1.5, effort=100.0)
    robot.link("head_yaw_link", 0.5, Cylinder(0.03, 0.08), xyz=(0, 0, 0.04))
    robot.joint("head_yaw", "revolute", "torso", "head_yaw_link", xyz=(0, 0, 0.42),
                lower=-1.6, upper=1.6, velocity=3.0, effort=10.0)
    robot.link("head", 2.0, Sphere(0.10), xyz=(0.02, 0, 0.06), color="0.2 0.2 0.25 1")
    robot.joint("head_pitch", "revolute", "head_yaw_link", "head", xyz=(0, 0, 0.08),
                axis=(0, 1, 0), lower=-0.5, upper=1.2, velocity=3.0, effort=10.0)
    # Head camera looks forward: z_cam = x_head, x_cam = -y_head, y_cam = -z_head.
    robot.frame("head_camera", "head", xyz=(0.11, 0.0, 0.06), rpy=(-PI / 2, 0.0, -PI / 2))
    for side, y in (("left", 0.23), ("right", -0.23)):
        _arm(robot, side, "torso", (0.0, y, 0.35), ARM7, upper=0.30, fore=0.27)
    return robot


def build_dualarm() -> Robot:
    robot = Robot("dualarm")
    robot.link("base_link", 40.0, Box((0.4, 0.4, 0.8)), xyz=(0, 0, 0.4), color="0.5 0.5 0.55 1")
    robot.link("torso", 10.0, Box((0.2, 0.3, 0.35)), xyz=(0, 0, 0.175), color="0.5 0.5 0.55 1")
    robot.joint("torso_fixed", "fixed", "base_link", "torso", xyz=(0, 0, 0.8))
    robot.frame("head_camera", "torso", xyz=(0.12, 0.0, 0.45), rpy=(-PI / 2 - 0.6, 0.0, -PI / 2))
    for side, y in (("left", 0.22), ("right", -0.22)):
        _arm(robot, side, "torso", (0.0, y, 0.32), ARM6, upper=0.32, fore=0.30)
    return robot


ROBOTS = {"x2w": build_x2w, "dualarm": build_dualarm}


def urdf_path(name: str) -> Path:
    return ASSETS / name / f"{name}.urdf"


def main() -> None:
    for name, build in ROBOTS.items():
        urdf_path(name).write_text(build().to_xml())
        print(f"wrote {urdf_path(name)}")


if __name__ == "__main__":
    main()
