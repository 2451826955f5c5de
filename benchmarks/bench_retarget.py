"""Retargeting accuracy and speed on synthetic ground-truth trajectories (issue: retarget/).

    python benchmarks/bench_retarget.py                 # 3 seeds x 60 s, ours with and without self-collision, vs pink
    python benchmarks/bench_retarget.py --seconds 20 --seeds 1

Targets: on reachable frames mean TCP error ≤ 0.2 mm, p95 ≤ 1 mm, orientation p95 ≤ 0.2 deg; no revolute
joint within 0.02 rad of a limit for more than 20 % of the frames (with the limit margin; also run without); no joint,
velocity or self-collision (1 cm) violations; ≥ 2000 frames/s per process including state building
without self-collision, ≥ 1000 with; ≥ 2x faster than pink at equal or lower error (same trajectories,
same base placement, matched weights, same iterations per frame).
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np
from common import header

from retarget.pipeline import RetargetConfig, Retargeter
from retarget.report import build_report
from retarget.solver import SolverConfig
from retarget.states import build_episode
from umi2robot.embodiment import load_embodiment
from umi2robot.geometry import invert, rotation_angle
from umi2robot.synth.generate import SynthConfig, synthesize
from umi2robot.trajectory import SIDES, load_trajectory


def errors_on_reached(targets, reached, valid):
    """Position (mm) and orientation (deg) errors of both hands on frames both reach (<1 cm, <5 deg)."""
    pos, ori = {}, {}
    for s in SIDES:
        pos[s] = np.linalg.norm(reached[s][:, :3, 3] - targets[s][:, :3, 3], axis=1) * 1000
        ori[s] = np.degrees(rotation_angle(np.swapaxes(reached[s][:, :3, :3], 1, 2) @ targets[s][:, :3, :3]))
    ok = valid & np.logical_and.reduce([(pos[s] < 10) & (ori[s] < 5) for s in SIDES])
    p = np.concatenate([pos[s][ok] for s in SIDES])
    o = np.concatenate([ori[s][ok] for s in SIDES])
    return {"reach": float(ok[valid].mean()), "mean_mm": float(p.mean()), "p95_mm": float(np.percentile(p, 95)),
            "ori_p95_deg": float(np.percentile(o, 95))}


def run_ours(emb, trajectory, self_collisions, limit_zone=SolverConfig.limit_zone):
    retargeter = Retargeter(emb, RetargetConfig(solver=SolverConfig(self_collisions=self_collisions, limit_zone=limit_zone)))
    start = time.perf_counter()
    result = retargeter.run(trajectory)
    total = time.perf_counter() - start
    # Steady-state throughput: the per-frame work (IK + states), without the once-per-episode placement.
    targets, valid = retargeter.robot_targets(trajectory)
    from retarget.placement import Placement

    placement = Placement(result.T_world_base, 1.0, False, "")
    start = time.perf_counter()
    joints, reached, failures, _ = retargeter.solve(targets, trajectory, placement)
    ik_seconds = time.perf_counter() - start
    episode = build_episode(retargeter.robot, joints, placement.T_world_base, 1 / 30)
    per_frame = time.perf_counter() - start
    return result, total, ik_seconds, per_frame


def run_pink(emb, robot, targets, T_world_base, valid, iterations, dt, posture_weight):
    """pink on the same fixed-base pinocchio model, targets in the base frame, matched task weights.

    pink weighs a task by cost^2 and placo by its weight, so the costs are the square roots of
    our weights; pink's damping is linear, like our per-frame step cost on the arms."""
    import pinocchio as pin
    import pink
    from pink.tasks import FrameTask, PostureTask

    configuration = pink.Configuration(robot.model, robot.model.createData(), robot.q_from_joints(emb.home_vector()))
    solver = SolverConfig()
    tasks = {s: FrameTask(emb.spec.tcp_frames[s], position_cost=solver.position_weight ** 0.5,
                          orientation_cost=solver.orientation_weight ** 0.5) for s in SIDES}
    posture = PostureTask(cost=posture_weight ** 0.5)
    posture.set_target(robot.q_from_joints(emb.home_vector()))
    all_tasks = [*tasks.values(), posture]
    base_inv = invert(T_world_base[0])
    n = len(valid)
    reached = {s: np.empty((n, 4, 4)) for s in SIDES}

    def solve(k, steps, step_dt):
        for s in SIDES:
            tasks[s].set_target(pin.SE3(base_inv @ targets[s][k]))
        for _ in range(steps):
            velocity = pink.solve_ik(configuration, all_tasks, step_dt, solver="daqp", damping=solver.weight_of("left_arm"),
                                     safety_break=False)
            configuration.integrate_inplace(velocity, step_dt)

    solve(0, 200, 1.0)  # converge the first frame, as ours does
    start = time.perf_counter()
    for k in range(n):
        solve(k, iterations, dt / iterations)
        for s in SIDES:
            reached[s][k] = T_world_base[0] @ configuration.get_transform_frame_to_world(emb.spec.tcp_frames[s]).np
    return reached, time.perf_counter() - start


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seconds", type=float, default=60.0)
    parser.add_argument("--seeds", type=int, default=3)
    args = parser.parse_args()
    header("retargeting onto X2W")
    emb = load_embodiment("x2w")
    rows = {"ours": [], "ours+collisions": [], "ours+collisions, no limit margin": [], "pink": []}
    with tempfile.TemporaryDirectory() as tmp:
        for seed in range(args.seeds):
            truth = synthesize(Path(tmp) / f"s{seed}", SynthConfig(seed=seed, seconds=args.seconds), render=False)
            trajectory = load_trajectory(truth / "ground_truth")
            n = len(trajectory)
            for label, collisions, zone in (("ours", False, SolverConfig.limit_zone),
                                            ("ours+collisions", True, SolverConfig.limit_zone),
                                            ("ours+collisions, no limit margin", True, 0.0)):
                result, total, ik_s, per_frame_s = run_ours(emb, trajectory, collisions, zone)
                e = errors_on_reached(result.targets, result.reached, result.valid)
                rep = result.report
                rows[label].append({**e, "fps": n / per_frame_s, "ik_fps": n / ik_s, "fps_with_placement": n / total,
                                    "violations": rep["joint_limit_violations"] + rep["velocity_limit_violations"],
                                    "collision_frames": rep["collision"]["frames_within_margin"],
                                    "at_limit": max(rep["time_at_limit"]["revolute"].values())})
                if label == "ours":
                    base, targets, valid = result.T_world_base, result.targets, result.valid
                    robot = Retargeter(emb).robot
            reached, pink_s = run_pink(emb, robot, targets, base, valid, SolverConfig().iterations, 1 / 30,
                                       SolverConfig().posture_weight)
            rows["pink"].append({**errors_on_reached(targets, reached, valid), "ik_fps": n / pink_s})
            print(f"seed {seed}: {n} frames")
            for label in rows:
                r = rows[label][-1]
                extra = (f", {r['fps']:.0f} frames/s with states ({r['fps_with_placement']:.0f} incl. placement), "
                         f"{r['violations']} limit violations, {r['collision_frames']} frames < 1 cm, "
                         f"worst joint {r['at_limit']:.0%} of frames within 0.02 rad of a limit") if "fps" in r else ""
                print(f"  {label:33s} reach {r['reach']:.1%}, mean {r['mean_mm']:.3f} mm, p95 {r['p95_mm']:.3f} mm, "
                      f"ori p95 {r['ori_p95_deg']:.3f} deg, IK {r['ik_fps']:.0f} frames/s{extra}")
    med = {label: {k: statistics.median(r[k] for r in rs) for k in rs[0]} for label, rs in rows.items()}
    print("\nmedians over seeds:")
    for label, m in med.items():
        print(f"  {label:33s} " + ", ".join(f"{k} {v:.3f}" if v < 100 else f"{k} {v:.0f}" for k, v in m.items()))
    ratio = med["ours"]["ik_fps"] / med["pink"]["ik_fps"]
    print(f"\ntime at limits (worst revolute joint, median over seeds): {med['ours+collisions']['at_limit']:.1%} with the "
          f"limit margin, {med['ours+collisions, no limit margin']['at_limit']:.1%} without (target <= 20 %)")
    print(f"\nspeed ratio ours/pink (IK loop, same trajectories and placement): {ratio:.1f}x (target >= 2x)")
    print(f"error ours vs pink: mean {med['ours']['mean_mm']:.3f} vs {med['pink']['mean_mm']:.3f} mm, "
          f"p95 {med['ours']['p95_mm']:.3f} vs {med['pink']['p95_mm']:.3f} mm")
    checks = {
        "mean <= 0.2 mm": med["ours"]["mean_mm"] <= 0.2, "p95 <= 1 mm": med["ours"]["p95_mm"] <= 1.0,
        "orientation p95 <= 0.2 deg": med["ours"]["ori_p95_deg"] <= 0.2,
        "no violations": all(r["violations"] == 0 and r["collision_frames"] == 0 for r in rows["ours+collisions"]),
        ">= 2000 frames/s without collisions": med["ours"]["fps"] >= 2000,
        ">= 1000 frames/s with collisions": med["ours+collisions"]["fps"] >= 1000,
        ">= 2x pink": ratio >= 2.0, "error <= pink": med["ours"]["mean_mm"] <= med["pink"]["mean_mm"],
    }
    for name, ok in checks.items():
        print(f"  {'PASS' if ok else 'MISS'}  {name}")


if __name__ == "__main__":
    main()
