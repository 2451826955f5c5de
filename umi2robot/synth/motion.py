"""Bimanual garment-folding motion: keyframes joined by minimum-jerk segments, evaluable at any time.

World = table-tag frame (z up, table top at z = 0); the demonstrator stands at -y facing +y, so
the left hand works at -x. Orientation is built from (yaw, tilt, roll): the gripper approach axis
(camera/TCP z) points down and tilts towards +y, the far side of the table.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.spatial.transform import Rotation, Slerp

SIDES = ("left", "right")
GARMENTS = [  # name, colour (RGB), centre xy (m), size xy (m)
    ("red shirt", (200, 40, 40), (-0.29, 0.02), (0.30, 0.34)),
    ("blue towel", (40, 80, 190), (0.29, 0.02), (0.30, 0.28)),
    ("green sweater", (40, 150, 70), (0.0, 0.29), (0.36, 0.20)),
]


def garments(shift: float = 0.0) -> list[tuple[str, tuple[int, int, int], tuple[float, float], tuple[float, float]]]:
    """The table's garments, every one moved `shift` m across the table (+x: to the demonstrator's
    right): the task family's one layout parameter. A robot standing at one station at the table
    (retarget.placement.PlacementConfig.stance) has to reach that much further for them."""
    if not -0.2 <= shift <= 0.2:
        raise ValueError(f"garment shift {shift} m must be from -0.2 to 0.2 (the garments stay on the table)")
    return [(name, colour, (cx + shift, cy), size) for name, colour, (cx, cy), size in GARMENTS]


REST = {"left": np.array([-0.2, -0.3, 0.22]), "right": np.array([0.2, -0.3, 0.22])}


def orientation(yaw: float, tilt: float, roll: float) -> Rotation:
    """Gripper pointing down (z_tcp = -z_world), tilted by `tilt` towards +y, yawed, rolled about its axis."""
    base = Rotation.from_matrix(np.array([[1, 0, 0], [0, -1, 0], [0, 0, -1]], float))
    return Rotation.from_euler("z", yaw) * Rotation.from_euler("x", tilt) * base * Rotation.from_euler("z", roll)


@dataclass
class Keyframe:
    t: float
    position: np.ndarray
    rotation: Rotation
    aperture: float


@dataclass
class HandTrajectory:
    keys: list[Keyframe]
    tremor: np.ndarray  # (K, 4): amplitude (m), frequency (Hz), phase, axis index

    def evaluate(self, t: np.ndarray) -> tuple[np.ndarray, Rotation, np.ndarray]:
        """Positions (N, 3), rotations, apertures (N,) at times t (held constant outside the keys)."""
        t = np.clip(np.asarray(t, dtype=float), self.keys[0].t, self.keys[-1].t)
        times = np.array([k.t for k in self.keys])
        seg = np.clip(np.searchsorted(times, t, side="right") - 1, 0, len(self.keys) - 2)
        t0, t1 = times[seg], times[seg + 1]
        s = np.clip((t - t0) / np.maximum(t1 - t0, 1e-9), 0, 1)
        blend = s**3 * (10 - 15 * s + 6 * s * s)  # minimum jerk: zero velocity and acceleration at keys
        p = np.array([k.position for k in self.keys])
        a = np.array([k.aperture for k in self.keys])
        pos = p[seg] + blend[:, None] * (p[seg + 1] - p[seg])
        ap = a[seg] + blend * (a[seg + 1] - a[seg])
        for amp, freq, phase, axis in self.tremor:
            pos[:, int(axis)] += amp * np.sin(2 * np.pi * freq * t + phase)
        rot = Rotation.concatenate([k.rotation for k in self.keys])
        slerp = Slerp(times, rot)
        rotations = slerp(times[seg] + blend * (t1 - t0))
        return pos, rotations, ap


@dataclass
class Motion:
    hands: dict[str, HandTrajectory]
    items: list[tuple[float, float, str]] = field(default_factory=list)  # (start, end, text), true time
    steps: list[tuple[float, float, str]] = field(default_factory=list)
    duration: float = 0.0


class _Builder:
    def __init__(self, rng: np.random.Generator, speed: float, hands: str = "together"):
        self.rng, self.speed, self.t, self.hands = rng, speed, 0.0, hands
        self.keys = {s: [Keyframe(0.0, REST[s].copy(), self._rot(s, 0.6), 0.08)] for s in SIDES}

    def _rot(self, side: str, tilt: float, roll: float = 0.0) -> Rotation:
        yaw = (0.25 if side == "left" else -0.25) + self.rng.normal(0, 0.05)
        return orientation(yaw, tilt + self.rng.normal(0, 0.04), roll + self.rng.normal(0, 0.05))

    def move(self, targets: dict[str, tuple[np.ndarray, Rotation, float]], min_duration: float = 0.35) -> None:
        """The hands move (together, or as `hands` says); duration from the longer path at a human peak speed."""
        if self.hands == "one_hand_still":
            targets = {s: v for s, v in targets.items() if s == "left"}
        elif self.hands == "turns" and len(targets) > 1:
            for side in SIDES:
                self.move({side: targets[side]}, min_duration)
            return
        if targets:
            self._move(targets, min_duration)

    def _move(self, targets: dict[str, tuple[np.ndarray, Rotation, float]], min_duration: float) -> None:
        dist = max(np.linalg.norm(targets[s][0] - self.keys[s][-1].position) for s in targets)
        peak = self.rng.uniform(0.5, 0.9) * self.speed  # m/s
        self.t += max(min_duration, 1.875 * dist / peak)
        for s, (p, r, a) in targets.items():
            self.keys[s].append(Keyframe(self.t, p, r, a))
        for s in set(SIDES) - set(targets):
            last = self.keys[s][-1]
            self.keys[s].append(Keyframe(self.t, last.position, last.rotation, last.aperture))

    def pause(self, seconds: float) -> None:
        self._move({s: (k[-1].position, k[-1].rotation, k[-1].aperture) for s, k in self.keys.items()}, seconds)


HAND_STYLES = ("together", "turns", "one_hand_still")
SUBTASKS = ("reach", "grasp", "lift", "fold one side over", "release", "retreat")  # fold_motion's steps, in order


def fold_motion(rng: np.random.Generator, seconds: float, speed: float = 1.0,
                look_at_board: tuple[float, float] | None = None, hands: str = "together",
                workspace_scale: tuple[float, float] = (1.0, 1.0), look_at_wall: tuple[float, float] | None = None,
                garment_shift: float = 0.0) -> Motion:
    """Cycle through the garments: reach, grasp, lift, fold one side over, release, retreat.
    hands: both move together; or take turns (the left does each move, then the right); or the
    right steadies, still, while the left works (what defeats a clock sync by the hands' motion).
    workspace_scale: every hand position's x and y scaled about the table centre (the tag) by
    these factors, heights and timing kept (the scene's garments scale alike). garment_shift: see
    `garments` (the scene's garments must be built with the same). look_at_board /
    look_at_wall: within that time range, once, the left camera stares at a plain board close by /
    the right one raised to look across the room at its far wall for 2 s."""
    if hands not in HAND_STYLES:
        raise ValueError(f"hands {hands!r}: one of {', '.join(HAND_STYLES)}")
    layout = garments(garment_shift)
    b = _Builder(rng, speed, hands)
    motion = Motion({})
    b.pause(0.8)
    cycle = 0
    while b.t < seconds - 1.0:
        name, _, (cx, cy), (w, h) = layout[cycle % len(layout)]
        start = b.t
        jitter = lambda: rng.normal(0, 0.01, 3) * [1, 1, 0]  # noqa: E731
        near = {"left": np.array([cx - w / 2 + 0.04, cy - h / 2 + 0.04, 0.0]),
                "right": np.array([cx + w / 2 - 0.04, cy - h / 2 + 0.04, 0.0])}
        above = {s: near[s] + [0, 0, 0.09] + jitter() for s in SIDES}
        steps = []
        t_step = b.t
        b.move({s: (above[s], b._rot(s, 0.45), 0.085) for s in SIDES})
        b.move({s: (near[s] + [0, 0, 0.012], b._rot(s, 0.35), 0.085) for s in SIDES})
        steps.append((t_step, b.t, "reach"))
        t_step = b.t
        b.move({s: (near[s] + [0, 0, 0.012], b._rot(s, 0.35), rng.uniform(0.0, 0.012)) for s in SIDES}, 0.45)
        steps.append((t_step, b.t, "grasp"))
        t_step = b.t
        lift = {s: near[s] + [0, 0.05, 0.14] for s in SIDES}
        b.move({s: (lift[s], b._rot(s, 0.7, 0.2 if s == "left" else -0.2), b.keys[s][-1].aperture) for s in SIDES})
        steps.append((t_step, b.t, "lift"))
        t_step = b.t
        far = {s: near[s] + [0, h * 0.75, 0.03] for s in SIDES}
        b.move({s: (far[s], b._rot(s, 0.9, 0.3 if s == "left" else -0.3), b.keys[s][-1].aperture) for s in SIDES})
        steps.append((t_step, b.t, "fold one side over"))
        t_step = b.t
        b.move({s: (far[s], b._rot(s, 0.9), 0.08) for s in SIDES}, 0.4)
        steps.append((t_step, b.t, "release"))
        t_step = b.t
        b.move({s: (REST[s] + jitter(), b._rot(s, 0.6), 0.08) for s in SIDES})
        if look_at_board and look_at_board[0] <= b.t < look_at_board[1]:
            # Hard case: the left camera stares at a plain board from close by, then comes back.
            board = (np.array([-0.1, 0.38, 0.2]), orientation(0.0, np.pi / 2, 0.0), 0.08)
            b.move({"left": board})
            b.pause(2.0)
            b.move({"left": (REST["left"], b._rot("left", 0.6), 0.08)})
        if look_at_wall and look_at_wall[0] <= b.t < look_at_wall[1]:
            # Hard case: the right camera, raised, looks level across the room at the plain far wall
            wall = (np.array([0.3, 0.0, 0.4]), orientation(0.0, np.pi / 2, 0.0), 0.08)
            b.move({"right": wall})
            b.pause(2.0)
            b.move({"right": (REST["right"], b._rot("right", 0.6), 0.08)})
            look_at_wall = None
        b.pause(rng.uniform(0.2, 0.6))
        steps.append((t_step, b.t, "retreat"))
        motion.items.append((start, b.t, f"fold the {name}"))
        motion.steps.extend(steps)
        cycle += 1
    b.pause(max(0.5, seconds - b.t + 0.5))  # hold still until the end (and a little past it)
    for keys in b.keys.values():
        for key in keys:
            key.position = key.position * [*workspace_scale, 1.0]
    for s in SIDES:
        tremor = np.column_stack([rng.uniform(0.0005, 0.0015, 3), rng.uniform(0.3, 1.5, 3),
                                  rng.uniform(0, 2 * np.pi, 3), np.arange(3)])
        motion.hands[s] = HandTrajectory(b.keys[s], tremor)
    motion.duration = seconds
    return motion


def gripper_calibration_motion(rng: np.random.Generator, seconds: float, max_aperture: float = 0.088) -> Motion:
    """UMI's gripper-calibration clip: each hand held still in front of the table while its fingers
    close fully and open fully, over and over."""
    b = _Builder(rng, 1.0)
    b.pause(0.3)
    closed = True
    while b.t < seconds - 0.5:
        b.move({s: (b.keys[s][-1].position, b.keys[s][-1].rotation, 0.0 if closed else max_aperture) for s in SIDES}, 0.6)
        b.pause(0.25)
        closed = not closed
    b.pause(max(0.5, seconds - b.t + 0.5))
    motion = Motion({s: HandTrajectory(b.keys[s], np.zeros((0, 4))) for s in SIDES})
    motion.duration = seconds
    return motion


def mapping_motion(rng: np.random.Generator, seconds: float, side: str = "left") -> Motion:
    """UMI's mapping video: one gripper carried slowly along an arc in front of the table, its camera
    looking at the table tag from 0.45–0.6 m; the other hand rests. Slow (≤ 0.25 m/s) so the map
    has parallax without blur."""
    b = _Builder(rng, 1.0)
    sweeps = max(1, int(seconds // 4))
    phis = np.linspace(-np.pi / 2 - 0.8, -np.pi / 2 + 0.8, 5)
    path = np.concatenate([phis if k % 2 == 0 else phis[::-1] for k in range(sweeps)])
    step = (seconds - 1.0) / len(path)
    b.pause(0.5)
    for i, phi in enumerate(path):
        radius, height = 0.32 + 0.06 * np.sin(i), 0.36 + 0.05 * np.cos(1.7 * i)
        position = np.array([radius * np.cos(phi), radius * np.sin(phi), height]) + rng.normal(0, 0.01, 3)
        look = orientation(phi + np.pi / 2, np.arctan2(radius, height), rng.normal(0, 0.1))  # at the tag
        b.move({side: (position, look, 0.08)}, step)
    b.pause(max(0.5, seconds - b.t + 0.5))
    motion = Motion({s: HandTrajectory(b.keys[s], np.zeros((0, 4))) for s in SIDES})
    motion.duration = seconds
    return motion
