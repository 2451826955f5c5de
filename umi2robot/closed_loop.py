"""Closed-loop evaluation on the synthetic task family: a kinematic X2W and the synthetic renderer.

    result = evaluate_closed_loop(policy, ClosedLoopConfig(seeds=(99000, 99001), latency_s=0.2))
    result["per_subtask"]        # {"reach": 1.0, "grasp": 0.5, ...}: what `dagger-alloc --file` reads

An evaluation episode is one folded item of a held-out demonstration (`synth-robot`'s generator
with a seed never trained on): the robot starts where the demonstration starts, the policy sees the
robot's head and wrist cameras and its 89-D state, and its 25-D commands move the joints (rate
limited to the URDF's velocity limits) and the omnidirectional base. By default each sub-task is
attempted on its own from the demonstration's state at its start (so a failed grasp does not hide
how well the policy folds); `chained` runs the item as a deployed robot would, each sub-task from
wherever the policy left the robot at the end of the last, so errors carry over. A sub-task succeeds
when both TCPs come within `position_tol` of where the demonstration's TCPs end it and both grippers
within `aperture_tol` of its apertures, before the demonstration's duration for it plus `slack_s`.
Reported with it: how close the worse hand came (mm), how far it started from the demonstration's
start (mm, 0 unless chained) and the largest step between two joint commands. The instruction is
"<item>: <sub-task>", as in training.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cotrain.runtime import RuntimeConfig, simulate_latency
from retarget.pipeline import RetargetConfig, Retargeter
from retarget.placement import PlacementConfig
from retarget.states import build_episode, integrate_base
from umi2robot.embodiment import load_embodiment
from umi2robot.episodes import cut_episodes, step_labels
from umi2robot.robot_model import frame_poses
from umi2robot.trajectory import SIDES

FPS = 30


@dataclass(frozen=True)
class ClosedLoopConfig:
    seeds: tuple[int, ...] = (99000, 99001)  # held-out demonstrations (bench_cotrain's test set)
    seconds: float = 12.0
    resolution: int = 64
    max_items: int = 1  # items (garments) evaluated per seed
    position_tol: float = 0.03  # m
    aperture_tol: float = 0.015  # m
    slack_s: float = 1.0
    robot: str = "x2w"
    garment_shifts: tuple[float, ...] = ()  # m, per seed (synth.motion.garments); empty: 0 for every seed
    stance: tuple[float, float, float] | None = None  # the base's given pose (PlacementConfig.stance); None: searched
    # how long each inference takes, simulated: the runtime commits the actions it spans and hands them to
    # the policy as its chunk's prefix (XR-2's asynchronous execution); 0: every chunk from the observation alone
    latency_s: float = 0.0
    # each sub-task from where the policy left the robot (the first from the demonstration's start), not
    # from the demonstration's state at its start: the whole item as a deployed robot runs it
    chained: bool = False

    def __post_init__(self):
        if self.garment_shifts and len(self.garment_shifts) != len(self.seeds):
            raise ValueError(f"{len(self.garment_shifts)} garment shifts for {len(self.seeds)} seeds: give one per seed")
        if self.latency_s < 0:
            raise ValueError(f"latency {self.latency_s} s: an inference cannot take negative time")

    def shift_of(self, i: int) -> float:
        return float(self.garment_shifts[i]) if self.garment_shifts else 0.0

    def steps_for(self, frames: int) -> int:
        """How many steps an attempt at a sub-task of `frames` frames gets: its duration plus the slack."""
        return frames + int(self.slack_s * FPS)

    def succeeded(self, distance: float, aperture_error: float) -> bool:
        """The judge's test: the worse hand within `position_tol` of the goal, the worse gripper within
        `aperture_tol` of its aperture."""
        return distance < self.position_tol and aperture_error < self.aperture_tol


@dataclass
class Reference:
    """A held-out demonstration, cut to one item."""

    seed: int
    task: str
    joints: np.ndarray  # (N, J)
    T_world_base: np.ndarray  # (N, 4, 4)
    actions: np.ndarray  # (N, A)
    subtasks: list[tuple[int, int, str]]  # (start, end) frames within the item, label
    t0: float  # the item's start time in the demonstration (the renderer's clock)
    garment_shift: float = 0.0


def references(config: ClosedLoopConfig, retargeter) -> list[Reference]:
    from umi2robot.synth.robot_demos import hand_trajectory

    out = []
    for n, seed in enumerate(config.seeds):
        shift = config.shift_of(n)
        trajectory, items, steps = hand_trajectory(seed, config.seconds, shift)
        result = retargeter.run(trajectory)
        episode = build_episode(retargeter.robot, result.joints, result.T_world_base, 1 / FPS)
        labels = step_labels(trajectory.t, steps)
        cuts, _ = cut_episodes(trajectory.t, np.ones(len(trajectory), bool), items, "fold the garment")
        for cut in cuts[:config.max_items]:
            k = slice(cut.start, cut.end)
            item_labels = labels[k]
            segments, start = [], 0
            for i in range(1, len(item_labels) + 1):
                if i == len(item_labels) or item_labels[i] != item_labels[start]:
                    if item_labels[start]:
                        segments.append((start, i, item_labels[start]))
                    start = i
            out.append(Reference(seed, cut.task, result.joints[k], result.T_world_base[k], episode.action[k], segments,
                                 float(trajectory.t[cut.start]), shift))
    return out


class KinematicX2W:
    """Joints follow their targets at up to the URDF velocity limits; the base integrates the wheels."""

    def __init__(self, robot, reference: Reference, start: int, cameras):
        self.robot, self.emb, self.cameras = robot, robot.embodiment, cameras
        self.lower, self.upper = self.robot.lower_upper()
        self.v_max = self.robot.velocity_limits()
        self.joints = [reference.joints[start].copy()]
        self.bases = [reference.T_world_base[start].copy()]
        self.wheel_position = np.zeros(len(self.emb.wheels))
        self.t0 = reference.t0 + start / FPS

    def carry_on(self, reference: Reference, start: int) -> None:
        """The next sub-task from where the robot stands: only the scene's clock moves to the
        demonstration's frame `start` (the garments lie as they did there)."""
        self.t0 = reference.t0 + start / FPS

    def hold_action(self) -> np.ndarray:
        action, _ = self.emb.action.pack({"joint_position": self.joints[-1][None],
                                          "wheel_velocity": np.zeros((1, len(self.emb.wheels)))})
        return action[0]

    def step(self, action: np.ndarray) -> None:
        blocks = self.emb.action.unpack(np.asarray(action)[None])
        q, dt = self.joints[-1], 1 / FPS
        target = np.clip(blocks["joint_position"][0], self.lower, self.upper)
        self.joints.append(q + np.clip(target - q, -self.v_max * dt, self.v_max * dt))

        wheels = blocks["wheel_velocity"][0]
        self.bases.append(integrate_base(self.bases[-1], self.emb.base_twist(wheels), dt)[-1])
        self.wheel_position = self.wheel_position + wheels * dt

    def state(self) -> np.ndarray:
        window = min(3, len(self.joints))
        episode = build_episode(self.robot, np.array(self.joints[-window:]), np.array(self.bases[-window:]), 1 / FPS)
        state = episode.state[-1].copy()
        state[self.emb.state.block("wheel_position").slice] = self.wheel_position
        return np.where(episode.state_mask, state, np.nan)

    def tcp_world(self) -> dict[str, np.ndarray]:
        return tcp_world(self.robot, self.joints[-1], self.bases[-1])

    def apertures(self) -> dict[str, float]:
        return apertures(self.robot, self.joints[-1])

    def images(self, n: int) -> dict[str, np.ndarray]:
        cams = self.emb.spec.cameras
        poses = frame_poses(self.robot, self.robot.q_from_joints(self.joints[-1][None])[0], list(cams.values()))
        t = self.t0 + n / FPS
        out = {}
        for slot, frame in cams.items():
            T = self.bases[-1] @ poses[frame]
            if slot == "head":
                out[slot] = self.cameras.head_frame(T, t)
            else:
                side = slot.split("_")[0]
                out[slot] = self.cameras.wrist_frame(T, self.apertures()[side], t)
        return out


def carried_on(sim: KinematicX2W | None, robot, reference: Reference, start: int, cameras) -> KinematicX2W:
    """`sim` carried on into the sub-task that starts at frame `start` (a chained run), or, with None,
    a fresh simulation from the demonstration's state there."""
    if sim is None:
        return KinematicX2W(robot, reference, start, cameras)
    sim.carry_on(reference, start)
    return sim


def tcp_world(robot, joints: np.ndarray, T_world_base: np.ndarray) -> dict[str, np.ndarray]:
    frames = [robot.embodiment.spec.tcp_frames[s] for s in SIDES]
    poses = frame_poses(robot, robot.q_from_joints(joints[None])[0], frames)
    return {s: T_world_base @ poses[f] for s, f in zip(SIDES, frames)}


def apertures(robot, joints: np.ndarray) -> dict[str, float]:
    emb = robot.embodiment
    lower, upper = robot.lower_upper()
    out = {}
    for s in SIDES:
        g = emb.joints.index(emb.spec.grippers[s].joint)
        out[s] = float(emb.aperture_for_joint(s, joints[g], (lower[g], upper[g])))
    return out


def runtime_for(policy) -> RuntimeConfig:
    """The runtime a policy runs under in simulation: its checkpoint's d_max (a scripted policy: 10)."""
    return RuntimeConfig(max_delay=getattr(getattr(policy, "spec", None), "max_delay", 10))


def evaluate_closed_loop(policy, config: ClosedLoopConfig = ClosedLoopConfig(), runtime: RuntimeConfig | None = None,
                         progress=None, refs: list[Reference] | None = None, cameras_for=None) -> dict:
    """Success per sub-task over the held-out items, `config.latency_s` injected into every inference.

    `cameras_for(seed, seconds, resolution, garment_shift)` builds a demonstration's cameras (default:
    `RobotCameras`, afresh); a caller judging many policies on the same demonstrations may pass a
    cached one, as a render depends only on its arguments."""
    from umi2robot.synth.robot_demos import RobotCameras

    cameras_for = cameras_for or RobotCameras

    retargeter = Retargeter(load_embodiment(config.robot), RetargetConfig(placement=PlacementConfig(stance=config.stance)))
    robot = retargeter.robot
    runtime = runtime or runtime_for(policy)
    per_subtask: dict[str, list[bool]] = {}
    attempts, delays, items = [], [], []
    for index, reference in enumerate(refs if refs is not None else references(config, retargeter)):
        cameras = cameras_for(reference.seed, config.seconds, config.resolution, reference.garment_shift)
        sim, done = None, []
        for start, end, label in reference.subtasks:
            sim = carried_on(sim if config.chained else None, robot, reference, start, cameras)
            demo_start = tcp_world(robot, reference.joints[start], reference.T_world_base[start])
            start_offset = max(np.linalg.norm(sim.tcp_world()[s][:3, 3] - demo_start[s][:3, 3]) for s in SIDES)
            goal_tcp = {s: T[:3, 3] for s, T in tcp_world(robot, reference.joints[end - 1], reference.T_world_base[end - 1]).items()}
            goal_aperture = apertures(robot, reference.joints[end - 1])
            instruction = f"{reference.task}: {label}"
            success, closest = [], [np.inf]

            def observe(n: int) -> dict:
                return {"images": sim.images(n), "state": sim.state(), "task": instruction, "step": start + n,
                        "episode": index}

            def act(n: int, action: np.ndarray) -> bool:
                sim.step(action)
                tcp, ap = sim.tcp_world(), sim.apertures()
                distance = max(np.linalg.norm(tcp[s][:3, 3] - goal_tcp[s]) for s in SIDES)
                closest[0] = min(closest[0], distance)
                if config.succeeded(distance, max(abs(ap[s] - goal_aperture[s]) for s in SIDES)):
                    success.append(n + 1)
                    return False
                return True

            steps = config.steps_for(end - start)
            log = simulate_latency(policy, observe, act, sim.hold_action(), steps, runtime, lambda _: config.latency_s)
            per_subtask.setdefault(label, []).append(bool(success))
            done.append(bool(success))
            joints = sim.emb.action.unpack(log.commands)["joint_position"]
            attempts.append({"seed": reference.seed, "task": reference.task, "subtask": label, "success": bool(success),
                             "closest_mm": float(closest[0] * 1000), "start_offset_mm": float(start_offset * 1000),
                             "steps": len(log.commands),
                             "demonstration_steps": end - start, "held_steps": log.held_steps,
                             "max_command_step_rad": float(np.abs(np.diff(joints, axis=0)).max()) if len(joints) > 1 else 0.0})
            delays += [(r.estimated_delay, r.true_delay) for r in log.rounds]
            if progress:
                progress()
        items.append(all(done))
    rates = {k: float(np.mean(v)) for k, v in per_subtask.items()}
    return {"per_subtask": rates, "overall": float(np.mean([x for v in per_subtask.values() for x in v])) if rates else 0.0,
            # continuous companions of the success rate: how close the worse hand came to the goal (median
            # over attempts), and the largest joint-command step between two 30 Hz commands
            "closest_mm": float(np.median([a["closest_mm"] for a in attempts])) if attempts else float("nan"),
            "max_command_step_rad": max((a["max_command_step_rad"] for a in attempts), default=0.0),
            # the share of items whose every sub-task succeeded: with `chained`, the whole task done
            "all_subtasks": float(np.mean(items)) if items else 0.0, "chained": config.chained,
            "attempts": attempts, "latency_s": config.latency_s, "prefix": runtime.prefix,
            "delay_error_steps": float(np.mean([abs(a - b) for a, b in delays])) if delays else 0.0}


class ReplayPolicy:
    """The demonstration's own actions, chunk by chunk (indexed by the observation's step): an upper
    bound for the judge, and a check that the simulation reproduces the demonstration."""

    def __init__(self, references: list[Reference], chunk: int = 50):
        self.references, self.chunk = references, chunk

    def __call__(self, observation: dict, prefix: np.ndarray) -> np.ndarray:
        actions = self.references[observation["episode"]].actions
        n = observation["step"]
        return actions[np.clip(np.arange(n, n + self.chunk), 0, len(actions) - 1)]
