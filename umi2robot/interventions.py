"""DAgger from a policy's own failures on the synthetic task family: where an operator takes over.

    takeovers = collect_takeovers(policy, ClosedLoopConfig(seeds=(94000, 94001), stance=...), {"lift": 2, "fold": 1})
    write_robot_demos(out, RobotDemoConfig(..., takeovers=tuple(t.as_tuple() for t in takeovers)))

XR-2's corrections are human interventions during on-policy rollouts, so they start from states the
policy itself visits. Here the policy runs one sub-task of a demonstration in the kinematic X2W,
from the demonstration's state at its start and for as long as `closed_loop` gives it, and the
operator watches where the hands go, not the clock: they take over at the first frame where the
hands are more than `stray_tol` from anywhere on the demonstration's path for that sub-task
(`strayed`), or, where the policy stays on the path but the time runs out short of the sub-task's
end, there (`stalled`), or, where it finishes without straying, where it was furthest off
(`furthest`, so a budget is spent whatever the policy does). A policy that lags the recording is
not failing; one that wanders off or stops short is, and those are the states a correction must
start from (a reach's robot-only policies lag from its first half second and wander off in its
second half). What `synth-robot` gets: how far along the demonstration the policy had got there
(the demonstration frame its hands and grippers were nearest) and its joints relative to that
frame's, from which it writes the operator bringing them back and carrying on. The base is the
demonstration's in the correction; how far the policy had moved it is recorded beside
(`base_stray_mm`).

With `ClosedLoopConfig.chained`, as in XR-2's deployments, each collection demonstration is one long
rollout: the policy runs the sub-tasks in order from wherever it left the robot, the operator takes
over those the budget asks of that demonstration, completes them and hands back at the
demonstration's next sub-task, and the policy's own attempts carry on where they end.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from cotrain.runtime import RuntimeConfig, simulate_latency
from retarget.pipeline import RetargetConfig, Retargeter
from retarget.placement import PlacementConfig
from umi2robot.closed_loop import ClosedLoopConfig, KinematicX2W, Reference, apertures, carried_on, references, runtime_for, tcp_world
from umi2robot.embodiment import load_embodiment
from umi2robot.trajectory import SIDES

STRAY_TOL = 0.05  # m: the operator's patience, a TCP this far from anywhere on the demonstration's path
REASONS = ("strayed", "stalled", "furthest")


@dataclass(frozen=True)
class Takeover:
    seed: int  # the demonstration (synth-robot rollout seed)
    subtask: str
    frame: int  # into the sub-task: the demonstration frame the policy had got to where the operator took over
    offsets: tuple[float, ...]  # rad per joint: the policy's joints minus the demonstration's at `frame`
    stray_mm: float  # the worse TCP's distance from the demonstration's path there
    reason: str  # one of REASONS
    base_stray_mm: float

    def as_tuple(self) -> tuple:
        """What `RobotDemoConfig.takeovers` holds."""
        return self.seed, self.subtask, self.frame, tuple(self.offsets)


def find_takeover(policy, robot, reference: Reference, segment: tuple[int, int, str], cameras,
                  stray_tol: float = STRAY_TOL, runtime: RuntimeConfig | None = None, index: int = 0,
                  judge: ClosedLoopConfig = ClosedLoopConfig(), sim: KinematicX2W | None = None) -> Takeover:
    """Roll the policy out on one sub-task of `reference` for the time `judge` gives it, until its hands
    stray `stray_tol` off the demonstration's path or it does the sub-task (`judge`'s tolerances and
    inference latency). How far along it has got is the demonstration frame nearest its hands and
    grippers (each measured against the judge's tolerance for it), never the sub-task's last frame:
    nothing of the sub-task would be left to correct, and `synth-robot` would drop it, so a split's
    budget would come out short.
    `index`: the reference's place in its list (observations' "episode", as in closed_loop).
    `sim`: a simulation to carry on from where it stands (a chained rollout; left where the policy
    leaves it); None: from the demonstration's state at the sub-task's start."""
    start, end, label = segment
    if end - start < 3:
        raise ValueError(f"sub-task {label!r} of seed {reference.seed} is {end - start} frame(s) long: nothing to take over")
    sim = carried_on(sim, robot, reference, start, cameras)
    path = np.array([[tcp_world(robot, reference.joints[k], reference.T_world_base[k])[s][:3, 3] for s in SIDES]
                     for k in range(start, end)])  # (frames, hands, 3)
    grips = np.array([[apertures(robot, reference.joints[k])[s] for s in SIDES] for k in range(start, end)])
    seen = {"worst": None, "now": None, "done": False}
    instruction = f"{reference.task}: {label}"

    def observe(n: int) -> dict:
        return {"images": sim.images(n), "state": sim.state(), "task": instruction, "step": start + n, "episode": index}

    def act(n: int, action: np.ndarray) -> bool:
        sim.step(action)
        tcp, grip = sim.tcp_world(), sim.apertures()
        hands = np.linalg.norm(path - np.array([tcp[s][:3, 3] for s in SIDES])[None], axis=2).max(axis=1)
        fingers = np.abs(grips - np.array([grip[s] for s in SIDES])[None]).max(axis=1)
        along = int(np.argmin(np.maximum(hands / judge.position_tol, fingers / judge.aperture_tol)))
        seen["now"] = {"frame": min(along, end - start - 2), "stray": float(hands.min()),
                       "joints": sim.joints[-1].copy(), "base": sim.bases[-1].copy()}
        if seen["worst"] is None or seen["now"]["stray"] > seen["worst"]["stray"]:
            seen["worst"] = seen["now"]
        seen["done"] = judge.succeeded(float(hands[-1]), float(fingers[-1]))
        return seen["now"]["stray"] <= stray_tol and not seen["done"]

    simulate_latency(policy, observe, act, sim.hold_action(), judge.steps_for(end - start), runtime or runtime_for(policy),
                     lambda _: judge.latency_s)
    reason = ("strayed" if seen["now"]["stray"] > stray_tol else "furthest" if seen["done"] else "stalled")
    at = seen["worst"] if reason == "furthest" else seen["now"]
    k = start + at["frame"]
    return Takeover(reference.seed, label, int(at["frame"]),
                    tuple(float(x) for x in at["joints"] - reference.joints[k]), at["stray"] * 1000, reason,
                    float(np.linalg.norm(at["base"][:3, 3] - reference.T_world_base[k][:3, 3]) * 1000))


def collect_takeovers(policy, config: ClosedLoopConfig, counts: dict[str, int], stray_tol: float = STRAY_TOL,
                      refs: list[Reference] | None = None, progress=None, cameras_for=None) -> list[Takeover]:
    """`counts[sub-task]` takeovers of each sub-task, the k-th on the k-th demonstration of `config`
    (so two budgets drawn from the same demonstrations share their first takeovers). `cameras_for`:
    as `evaluate_closed_loop`'s; by default each demonstration's cameras are built once a call, as
    every sub-task taken over there renders the same scene."""
    from umi2robot.synth.robot_demos import RobotCameras

    cameras_for = cameras_for or functools.lru_cache(maxsize=None)(RobotCameras)

    retargeter = Retargeter(load_embodiment(config.robot), RetargetConfig(placement=PlacementConfig(stance=config.stance)))
    refs = refs if refs is not None else references(config, retargeter)
    need = max(counts.values(), default=0)
    if need > len(refs):
        raise ValueError(f"{need} takeovers of one sub-task need {need} demonstrations; the config gives {len(refs)}")
    missing = [(r.seed, label) for label, count in counts.items() for r in (refs if config.chained else refs[:count])
               if count and label not in {s[2] for s in r.subtasks}]
    if missing:
        raise ValueError(f"demonstration {missing[0][0]} has no sub-task {missing[0][1]!r}")
    out = []
    if config.chained:
        # each sub-task's takeovers on the demonstrations after the last sub-task's, round the list: on a
        # demonstration the operator's sub-tasks then follow the policy's, whose errors they inherit (the
        # first k demonstrations for every sub-task would leave those all the operator's, the rest all the policy's)
        taken, cursor = set(), 0
        for label in [s[2] for s in refs[0].subtasks] if refs else []:  # no demonstrations: nothing asked of any
            taken |= {(label, (cursor + k) % len(refs)) for k in range(counts.get(label, 0))}
            cursor += counts.get(label, 0)
        for index, reference in enumerate(refs):
            cameras = cameras_for(reference.seed, config.seconds, config.resolution, reference.garment_shift)
            sim = None
            mine = [k for k, segment in enumerate(reference.subtasks) if (segment[2], index) in taken]
            for segment in reference.subtasks[:max(mine) + 1] if mine else []:  # up to its last takeover
                label = segment[2]
                if (label, index) in taken:  # the operator's: they complete it and hand back at the next
                    out.append(find_takeover(policy, retargeter.robot, reference, segment, cameras, stray_tol,
                                             index=index, judge=config, sim=sim))
                    sim = None
                    if progress:
                        progress()
                else:  # the policy's own attempt, never taken over, carried on from where it ends
                    sim = carried_on(sim, retargeter.robot, reference, segment[0], cameras)
                    find_takeover(policy, retargeter.robot, reference, segment, cameras, np.inf, index=index,
                                  judge=config, sim=sim)
        # in the order the unchained collection gives: by sub-task, then demonstration
        seeds = [r.seed for r in refs]
        return sorted(out, key=lambda t: (list(counts).index(t.subtask), seeds.index(t.seed)))
    for label, count in counts.items():
        for index, reference in enumerate(refs[:count]):
            segment = next(s for s in reference.subtasks if s[2] == label)
            cameras = cameras_for(reference.seed, config.seconds, config.resolution, reference.garment_shift)
            out.append(find_takeover(policy, retargeter.robot, reference, segment, cameras, stray_tol, index=index,
                                     judge=config))
            if progress:
                progress()
    return out
