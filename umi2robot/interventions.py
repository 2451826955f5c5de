"""DAgger from a policy's own failures on the synthetic task family: where an operator takes over.

    takeovers = collect_takeovers(policy, ClosedLoopConfig(seeds=(94000, 94001), stance=...), {"lift": 2, "fold": 1})
    write_robot_demos(out, RobotDemoConfig(..., takeovers=tuple(t.as_tuple() for t in takeovers)))

XR-2's corrections are human interventions during on-policy rollouts, so they start from states the
policy itself visits. Here the policy runs one sub-task of a demonstration in the kinematic X2W,
from the demonstration's state at its start, as `closed_loop` judges it; the operator takes over at
the first frame where either TCP is more than `stray_tol` from where the demonstration's is at the
same moment or, when that never happens before the sub-task's end, where it strayed furthest.
What `synth-robot` gets: that frame and the policy's joints there relative to the demonstration's,
from which it writes the operator bringing them back. The base is the demonstration's in the
correction; how far the policy had moved it is recorded beside (`base_stray_mm`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cotrain.runtime import RuntimeConfig, simulate_latency
from retarget.pipeline import RetargetConfig, Retargeter
from retarget.placement import PlacementConfig
from umi2robot.closed_loop import ClosedLoopConfig, KinematicX2W, Reference, references, runtime_for, tcp_world
from umi2robot.embodiment import load_embodiment
from umi2robot.trajectory import SIDES

STRAY_TOL = 0.05  # m: the operator's patience, a TCP this far from the demonstration's


@dataclass(frozen=True)
class Takeover:
    seed: int  # the demonstration (synth-robot rollout seed)
    subtask: str
    frame: int  # into the sub-task, where the operator took over
    offsets: tuple[float, ...]  # rad per joint: the policy's joints minus the demonstration's there
    stray_mm: float  # the worse TCP's distance from the demonstration's there
    strayed: bool  # False: it never strayed stray_tol; taken over where it strayed furthest
    base_stray_mm: float

    def as_tuple(self) -> tuple:
        """What `RobotDemoConfig.takeovers` holds."""
        return self.seed, self.subtask, self.frame, tuple(self.offsets)


def find_takeover(policy, robot, reference: Reference, segment: tuple[int, int, str], cameras,
                  stray_tol: float = STRAY_TOL, runtime: RuntimeConfig | None = None, index: int = 0) -> Takeover:
    """Roll the policy out on one sub-task of `reference` until it strays `stray_tol` (or the sub-task
    ends). The takeover is never on the sub-task's last frame: no frame of it would be left to correct,
    and `synth-robot` would drop it, so a split's budget would come out short where a policy never
    strays (a grasp). `index`: the reference's place in its list (observations' "episode", as in closed_loop)."""
    start, end, label = segment
    if end - start < 3:
        raise ValueError(f"sub-task {label!r} of seed {reference.seed} is {end - start} frame(s) long: nothing to take over")
    sim = KinematicX2W(robot, reference, start, cameras)
    demo_tcp = [tcp_world(robot, reference.joints[k], reference.T_world_base[k]) for k in range(start, end)]
    worst = {"frame": 0, "stray": -1.0}
    instruction = f"{reference.task}: {label}"

    def observe(n: int) -> dict:
        return {"images": sim.images(n), "state": sim.state(), "task": instruction, "step": start + n, "episode": index}

    def act(n: int, action: np.ndarray) -> bool:
        sim.step(action)
        frame = n + 1  # the frame the joints have now reached
        tcp = sim.tcp_world()
        stray = max(float(np.linalg.norm(tcp[s][:3, 3] - demo_tcp[frame][s][:3, 3])) for s in SIDES)
        if frame < end - start - 1 and stray > worst["stray"]:
            worst.update(frame=frame, stray=stray, joints=sim.joints[-1].copy(), base=sim.bases[-1].copy())
        return stray <= stray_tol

    simulate_latency(policy, observe, act, sim.hold_action(), end - start - 1, runtime or runtime_for(policy),
                     lambda _: 0.0)
    k = start + worst["frame"]
    return Takeover(reference.seed, label, int(worst["frame"]),
                    tuple(float(x) for x in worst["joints"] - reference.joints[k]), worst["stray"] * 1000,
                    worst["stray"] > stray_tol,
                    float(np.linalg.norm(worst["base"][:3, 3] - reference.T_world_base[k][:3, 3]) * 1000))


def collect_takeovers(policy, config: ClosedLoopConfig, counts: dict[str, int], stray_tol: float = STRAY_TOL,
                      refs: list[Reference] | None = None, progress=None) -> list[Takeover]:
    """`counts[sub-task]` takeovers of each sub-task, the k-th on the k-th demonstration of `config`
    (so two budgets drawn from the same demonstrations share their first takeovers)."""
    from umi2robot.synth.robot_demos import RobotCameras

    retargeter = Retargeter(load_embodiment(config.robot), RetargetConfig(placement=PlacementConfig(stance=config.stance)))
    refs = refs if refs is not None else references(config, retargeter)
    need = max(counts.values(), default=0)
    if need > len(refs):
        raise ValueError(f"{need} takeovers of one sub-task need {need} demonstrations; the config gives {len(refs)}")
    out = []
    for label, count in counts.items():
        for index, reference in enumerate(refs[:count]):
            segment = next((s for s in reference.subtasks if s[2] == label), None)
            if segment is None:
                raise ValueError(f"demonstration {reference.seed} has no sub-task {label!r}")
            cameras = RobotCameras(reference.seed, config.seconds, config.resolution, reference.garment_shift)
            out.append(find_takeover(policy, retargeter.robot, reference, segment, cameras, stray_tol, index=index))
            if progress:
                progress()
    return out
