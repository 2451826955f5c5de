"""Whole-body IK with placo: two soft TCP frame tasks, look-at for the head, weighted regularisation.

Weights decide which joints move first: the arms' step is cheap, the waist's dearer, so the waist
only helps when the arms cannot reach; a weak posture task keeps the null space from drifting.
Joint and velocity limits (and optionally self-collision) are hard constraints of the QP, so a
target out of reach lowers accuracy, never feasibility.
"""

from __future__ import annotations

import json
import tempfile
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from umi2robot.collision import BoundingSpheres
from umi2robot.embodiment import Embodiment
from umi2robot.robot_model import meshes_as_convex_hulls


@dataclass(frozen=True)
class SolverConfig:
    position_weight: float = 1.0
    orientation_weight: float = 0.5  # per radian, against metres
    posture_weight: float = 1e-5  # pull towards home: keeps the null space from drifting
    posture_weights: dict | None = None  # group → posture weight where it differs (default below)
    step_weights: dict | None = None  # group → weight of its per-frame step (default below)
    look_at_weight: float = 1.0  # in the head's own solver: it never competes with the hands
    self_collisions: bool = True  # avoid self-collision on the embodiment's curated pairs (collision_margin)
    collision_margin: float = 0.011  # m, hard: a little over the 1 cm that the report checks
    collision_trigger: float = 0.05  # m, pairs closer than this enter the QP
    # m: the broad phase hands placo, once a frame, only the pairs whose bounding spheres are within
    # trigger + slack; the slack covers what two links can close in a frame (1.5 m/s at 30 Hz = 5 cm)
    collision_slack: float = 0.05
    broad_phase_pairs: int = 64  # with fewer geometry pairs placo measuring them all costs less than the bounds
    # A revolute joint closer than limit_zone to a limit is pulled back to the zone's edge, softly:
    # where the task has redundancy the arm uses it instead of riding the limit (issue 19).
    limit_zone: float = 0.05  # rad; 0 turns the cost off
    limit_weight: float = 5e-3  # per rad², against 1 per m² of TCP position
    far_target: float = 0.05  # m: a TCP target further than this pulls less (see WholeBodyIK._weigh_by_distance)
    # m/s or rad/s: a waist slower than this (TIAGo Pro's lift, 0.035 m/s) has its step weight raised by
    # the square of the ratio, so the arms reach before it does (X2W's waist, 1.5 rad/s: unchanged)
    waist_speed: float = 1.0
    iterations: int = 3  # QP steps per frame (the first frame converges fully)
    first_frame_iterations: int = 200
    dt: float = 1 / 30

    def weight_of(self, group: str) -> float:
        defaults = {"waist": 1e-3, "head": 1e-3}
        weights = {**defaults, **(self.step_weights or {})}
        return weights.get(group, 1e-4)  # arms and grippers move first

    def posture_weight_of(self, group: str) -> float:
        # The waist stays home unless the arms cannot reach: its posture pull is far stronger.
        weights = {"waist": 1e-4, **(self.posture_weights or {})}
        return weights.get(group, self.posture_weight)


def _urdf_for_placo(urdf: Path, collisions: bool) -> str:
    """The URDF without what placo would load and never use: visual meshes always (they are drawn
    elsewhere), collision meshes when self-collision is off (TIAGo Pro: 1.4 s → 0.01 s a solver)."""
    root = ET.parse(urdf).getroot()
    for link in root.iter("link"):
        for element in [*link.findall("visual"), *([] if collisions else link.findall("collision"))]:
            link.remove(element)
    return ET.tostring(root, encoding="unicode")


class WholeBodyIK:
    """One placo solver per episode (placo state is per episode working data, like pinocchio's Data)."""

    def __init__(self, embodiment: Embodiment, config: SolverConfig = SolverConfig(),
                 sides: tuple[str, ...] = ("left", "right"), held: tuple[str, ...] = ()):
        """sides: the TCPs to track (one, for a one-gripper recording); held: joints kept where
        `reset` puts them (the unrecorded arm at home)."""
        import placo

        self.embodiment, self.config = embodiment, config
        spec = embodiment.spec
        with_collisions = bool(config.self_collisions and spec.collision_pairs)
        self.robot = placo.RobotWrapper(str(embodiment.urdf_path), placo.Flags.ignore_collisions,
                                        _urdf_for_placo(embodiment.urdf_path, with_collisions))
        self.pairs = None  # the curated pairs, when self-collision is on; placo's model holds the near ones
        self.broad_phase = False  # set below: self-collision on and enough pairs for the bounds to pay
        if with_collisions:
            import pinocchio as pin

            meshes_as_convex_hulls(self.robot.collision_model)  # placo's own model: every QP step measures it
            # placo reads the pairs from a file only: a private folder, gone once they are loaded
            with tempfile.TemporaryDirectory(prefix="umi2robot-") as folder:
                pairs = Path(folder) / "collision_pairs.json"
                pairs.write_text(json.dumps([list(p) for p in spec.collision_pairs]))
                self.robot.load_collision_pairs(str(pairs))
            geometry = self.robot.collision_model
            # copies: the items of collisionPairs are views into the model's vector, which the broad
            # phase rewrites (views would then name the near pairs, not the curated ones)
            self.pairs = [pin.CollisionPair(p.first, p.second) for p in geometry.collisionPairs]
            self.spheres = BoundingSpheres.of(geometry)
            self.pin_model = self.robot.model
            self.pin_data, self.geometry_data = self.pin_model.createData(), pin.GeometryData(geometry)
            self.near = np.ones(len(self.pairs), bool)
            self.broad_phase = len(self.pairs) >= config.broad_phase_pairs
        self.q_offsets = np.array([self.robot.get_joint_offset(j) for j in embodiment.joints])
        self.solver = placo.KinematicsSolver(self.robot)
        self.solver.mask_fbase(True)
        self.solver.enable_joint_limits(True)
        self.solver.enable_velocity_limits(True)
        # Each QP step may use its share of the frame's velocity budget: the frame's total stays in the limits.
        self.solver.dt = config.dt / config.iterations
        self.tcp_tasks = {}
        for side, frame in spec.tcp_frames.items():
            if side not in sides:
                continue
            task = self.solver.add_frame_task(frame, np.eye(4))
            task.configure(f"{side}_tcp", "soft", config.position_weight, config.orientation_weight)
            self.tcp_tasks[side] = task
        self.tcp_scale: dict[str, float] = {}  # per side: its task weights' factor now (far targets pull less)
        home = {j: spec.home.get(j, 0.0) for j in embodiment.joints}
        self.step_tasks = []
        grouped = {j for names in spec.groups.values() for j in names}
        groups = dict(spec.groups)
        groups["other"] = [j for j in embodiment.joints if j not in grouped]
        for group, names in groups.items():
            names = [n for n in names if n in embodiment.joints]
            if names:
                posture = self.solver.add_joints_task()
                posture.set_joints({n: home[n] for n in names})
                posture.configure(f"posture_{group}", "soft", config.posture_weight_of(group))
                task = self.solver.add_joints_task()
                weight = config.weight_of(group)
                if group == "waist":  # a slow waist steps dearer: its step counts against its velocity budget
                    slowest = min(self.robot.model.velocityLimit[self.robot.get_joint_v_offset(n)] for n in names)
                    weight *= max(1.0, (config.waist_speed / max(slowest, 1e-6)) ** 2)
                task.configure(f"step_{group}", "soft", weight)
                self.step_tasks.append((task, names, [embodiment.joints.index(n) for n in names]))
        # The head looks at the hands' midpoint with its own small solver over the head joints
        # only, so gaze never trades against hand accuracy through the waist.
        self.look_at, self.head_solver = None, None
        head_joints = [j for j in spec.groups.get("head", []) if j in embodiment.joints]
        if head_joints and "head" in spec.cameras:
            for j in head_joints:
                self.solver.mask_dof(j)
            self.head_solver = placo.KinematicsSolver(self.robot)
            self.head_solver.mask_fbase(True)
            for j in embodiment.joints:
                if j not in head_joints:
                    self.head_solver.mask_dof(j)
            for j in embodiment.wheels:
                self.head_solver.mask_dof(j)
            self.head_solver.enable_joint_limits(True)
            self.head_solver.enable_velocity_limits(True)
            self.head_solver.dt = config.dt
            self.look_at = self.head_solver.add_axisalign_task(spec.cameras["head"], np.array([0.0, 0.0, 1.0]),
                                                               np.array([1.0, 0.0, 0.0]))
            self.look_at.configure("look_at", "soft", config.look_at_weight)
            self.head_solver.add_regularization_task(1e-4)
        unsolved = (*embodiment.mimics, *embodiment.spec.passive)  # followers are set, passive joints stay at 0
        for j in (*embodiment.wheels, *held, *unsolved):
            self.solver.mask_dof(j)
        if self.head_solver is not None:
            for j in unsolved:
                self.head_solver.mask_dof(j)
        # the limit margin: one task per revolute joint (placo's set_joints adds joints and never
        # drops one), weight 0 while its joint is outside the zone
        self.margin_tasks, margin = [], []
        if config.limit_zone > 0:
            lower, upper, revolute = embodiment.joint_limits()
            for i, j in enumerate(embodiment.joints):
                if j not in (*head_joints, *held) and revolute[i]:
                    task = self.solver.add_joints_task()
                    task.configure(f"limit_margin_{j}", "soft", 0.0)
                    self.margin_tasks.append((task, j))
                    margin.append(i)
        self.margin_index = np.array(margin, int)
        if margin:
            lo, hi = lower[self.margin_index], upper[self.margin_index]
            wide = hi - lo > 2 * config.limit_zone
            self.margin_low = np.where(wide, lo + config.limit_zone, (lo + hi) / 2)  # the zone's edges
            self.margin_high = np.where(wide, hi - config.limit_zone, (lo + hi) / 2)
        self.margin_active = np.zeros(len(margin), bool)
        if with_collisions:
            # in the head's own solver too, soft there: the head must not turn into a hand, but it
            # cannot move a hand that is already close, which a hard constraint would make infeasible.
            # Its weight dwarfs the look-at's (1 mm inside the margin costs what 0.1 rad of gaze does):
            # at 100, TIAGo Pro's head turned into an arm (d < 0) on 6 frames of a 60 s session
            for solver, priority, weight in ((self.solver, "hard", 100.0), (self.head_solver, "soft", 1e6)):
                if solver is None:
                    continue
                constraint = solver.add_avoid_self_collisions_constraint()
                constraint.configure("self_collisions", priority, weight)
                constraint.self_collisions_margin = config.collision_margin
                constraint.self_collisions_trigger = config.collision_trigger
        self.reset(embodiment.home_vector(), np.eye(4))

    def reset(self, joints: np.ndarray, T_world_base: np.ndarray) -> None:
        for name, value in zip(self.embodiment.joints, joints):
            self.robot.set_joint(name, float(value))
        self.robot.set_T_world_fbase(T_world_base)
        self.follow_mimics()

    def follow_mimics(self) -> None:
        """Put every URDF <mimic> follower where its leader says, then update the kinematics."""
        for follower, (leader, multiplier, offset) in self.embodiment.mimics.items():
            self.robot.set_joint(follower, multiplier * self.robot.get_joint(leader) + offset)
        self.robot.update_kinematics()

    def set_base(self, T_world_base: np.ndarray) -> None:
        self.robot.set_T_world_fbase(T_world_base)

    def joints(self) -> np.ndarray:
        return np.array(self.robot.state.q[self.q_offsets])

    def tcp_pose(self, side: str) -> np.ndarray:
        return self.robot.get_T_world_frame(self.embodiment.spec.tcp_frames[side])

    def step(self, targets: dict[str, np.ndarray], iterations: int | None = None) -> int:
        """Track the TCP targets (4x4, world) for one frame; returns the number of failed QP solves."""
        for side, T in targets.items():
            self.tcp_tasks[side].T_world_frame = T
            self._weigh_by_distance(side, T)
        failures = 0
        for i in range(iterations or self.config.iterations):
            if self.broad_phase and i % self.config.iterations == 0:
                self._select_near_pairs()
            current = self.joints()  # step tasks damp each QP step; they never pull back
            for task, names, index in self.step_tasks:
                task.set_joints(dict(zip(names, current[index].tolist())))
            self._pull_from_limits(current)
            try:
                self.solver.solve(True)
            except RuntimeError:  # placo raises QPError as RuntimeError
                failures += 1
            self.follow_mimics()
        if self.head_solver is not None:
            head = self.robot.get_T_world_frame(self.embodiment.spec.cameras["head"])[:3, 3]
            direction = np.mean([T[:3, 3] for T in targets.values()], axis=0) - head
            norm = np.linalg.norm(direction)
            if norm > 1e-6:  # AxisAlign turns NaN on a zero axis
                self.look_at.targetAxis_world = direction / norm
                try:
                    self.head_solver.solve(True)
                except RuntimeError:
                    failures += 1
                self.robot.update_kinematics()
        return failures

    def _select_near_pairs(self) -> None:
        """Broad phase: placo's collision model keeps only the pairs whose bounding spheres are within
        trigger + slack (placo measures every pair it holds at every QP step: 2 ms for TIAGo's 520)."""
        import pinocchio as pin

        c, geometry = self.config, self.robot.collision_model
        pin.updateGeometryPlacements(self.pin_model, self.pin_data, geometry, self.geometry_data, self.robot.state.q)
        near = self.spheres.lower_bounds(self.geometry_data) < c.collision_trigger + c.collision_slack
        if not np.array_equal(near, self.near):
            geometry.removeAllCollisionPairs()
            for k in np.flatnonzero(near):
                geometry.addCollisionPair(self.pairs[k])
            self.near = near

    def _weigh_by_distance(self, side: str, target: np.ndarray) -> None:
        """A target further than far_target from its TCP (a tracking spike, out of reach) pulls with
        weight x (far_target / distance)²: its pull stops growing with the distance, so it cannot drag
        the other hand through the shared waist."""
        c = self.config
        distance = float(np.linalg.norm(self.tcp_pose(side)[:3, 3] - target[:3, 3]))
        scale = 1.0 if distance <= c.far_target else (c.far_target / distance) ** 2
        if scale != self.tcp_scale.get(side, 1.0):
            self.tcp_tasks[side].configure(f"{side}_tcp", "soft", c.position_weight * scale, c.orientation_weight * scale)
            self.tcp_scale[side] = scale

    def _pull_from_limits(self, current: np.ndarray) -> None:
        """Joints inside the limit zone get a soft target at its edge; the others weight 0 (placo
        cannot drop a task safely), reconfigured only when a joint enters or leaves the zone."""
        if not len(self.margin_index):
            return
        q = current[self.margin_index]
        inside = (q < self.margin_low) | (q > self.margin_high)
        for k in np.flatnonzero(inside | self.margin_active):
            task, name = self.margin_tasks[k]
            if inside[k]:
                task.set_joints({name: float(np.clip(q[k], self.margin_low[k], self.margin_high[k]))})
            if inside[k] != self.margin_active[k]:
                task.configure(f"limit_margin_{name}", "soft", self.config.limit_weight if inside[k] else 0.0)
        self.margin_active = inside

    def converge(self, targets: dict[str, np.ndarray]) -> int:
        """Converge fully on the first frame: velocity limits off, many iterations."""
        for solver in filter(None, (self.solver, self.head_solver)):
            solver.enable_velocity_limits(False)
        self.step(targets, self.config.first_frame_iterations)  # no velocity limits: failures here are not the episode's
        for _ in range(20):
            self.step(targets, 1)  # let the head settle on the hands too
        for solver in filter(None, (self.solver, self.head_solver)):
            solver.enable_velocity_limits(True)
        return self.step(targets)
