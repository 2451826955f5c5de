"""Retargeting accuracy and speed on synthetic ground-truth trajectories (issue: retarget/), onto X2W
and, in the same run, onto TIAGo Pro from example-robot-data (a URDF we did not write).

    python benchmarks/bench_retarget.py                 # 3 seeds x 60 s: X2W (ours with and without self-collision, vs pink), then TIAGo Pro
    python benchmarks/bench_retarget.py --seconds 20 --seeds 1 --robots tiago_pro

X2W targets: on reachable frames mean TCP error ≤ 0.2 mm, p95 ≤ 1 mm, orientation p95 ≤ 0.2 deg; no
revolute joint within 0.02 rad of a limit for more than 20 % of the frames (with the limit margin; also
run without); no joint, velocity or self-collision (1 cm) violations; ≥ 2000 frames/s per process
including state building without self-collision, ≥ 1000 with; ≥ 2x faster than pink at equal or lower
error (same trajectories, same base placement, matched weights, same iterations per frame). The
errors over every valid frame (reached or not) and the worst frame are printed beside them.

TIAGo Pro (skipped, said, when example-robot-data is not installed; its URDF unchanged, its YAML
written by `embodiment init`): on sessions whose workspace is scaled to the robot (SynthConfig.
workspace_scale (1.0, 0.7): its arms reach as wide as X2W's but less deep into the table; the
unscaled sessions run too, so what the scaling buys is in the same output), over every valid
frame: mean TCP error ≤ 1 mm, p95 ≤ 3 mm, no limit violations, no contact (d ≤ 0) between any non-adjacent links (every pair, not
only the curated ones; pairs already touching at home, by the URDF's design, are listed and left out),
≥ 300 frames/s with self-collision on.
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
from retarget.solver import SolverConfig
from retarget.states import build_episode
from umi2robot.embodiment import load_embodiment
from umi2robot.geometry import invert, rotation_angle
from umi2robot.robot_model import load_robot_model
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


def errors_on_valid(targets, reached, valid):
    """Position error (mm) over every valid frame, reached or not: mean, p95 and the worst."""
    p = np.concatenate([np.linalg.norm(reached[s][valid, :3, 3] - targets[s][valid, :3, 3], axis=1) * 1000
                        for s in targets])
    return {"all_mean_mm": float(p.mean()), "all_p95_mm": float(np.percentile(p, 95)), "all_max_mm": float(p.max())}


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
    solved = retargeter.solve(targets, trajectory, placement)
    joints = solved.joints
    ik_seconds = time.perf_counter() - start
    build_episode(retargeter.robot, joints, placement.T_world_base, 1 / 30)
    per_frame = time.perf_counter() - start
    return result, total, ik_seconds, per_frame


def run_pink(emb, robot, targets, T_world_base, valid, iterations, dt, posture_weight):
    """pink on the same fixed-base pinocchio model, targets in the base frame, matched task weights.

    pink weighs a task by cost^2 and placo by its weight, so the costs are the square roots of
    our weights; pink's damping is linear, like our per-frame step cost on the arms."""
    import pink
    import pinocchio as pin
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


def bench_x2w(args) -> None:
    print("\n## X2W")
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
                e = {**errors_on_reached(result.targets, result.reached, result.valid),
                     **errors_on_valid(result.targets, result.reached, result.valid)}
                rep = result.report
                rows[label].append({**e, "fps": n / per_frame_s, "ik_fps": n / ik_s, "fps_with_placement": n / total,
                                    "violations": rep["joint_limit_violations"] + rep["velocity_limit_violations"],
                                    "collision_frames": rep["collision"]["frames_within_margin"],
                                    "at_limit": max(rep["time_at_limit"]["revolute"].values())})
                if label == "ours":
                    base, targets, valid = result.T_world_base, result.targets, result.valid
                    robot = load_robot_model(emb)
            reached, pink_s = run_pink(emb, robot, targets, base, valid, SolverConfig().iterations, 1 / 30,
                                       SolverConfig().posture_weight)
            rows["pink"].append({**errors_on_reached(targets, reached, valid), "ik_fps": n / pink_s})
            print(f"seed {seed}: {n} frames")
            for label in rows:
                r = rows[label][-1]
                extra = (f", {r['fps']:.0f} frames/s with states ({r['fps_with_placement']:.0f} incl. placement), "
                         f"{r['violations']} limit violations, {r['collision_frames']} frames < 1 cm, "
                         f"worst joint {r['at_limit']:.0%} of frames within 0.02 rad of a limit") if "fps" in r else ""
                every = (f"; every valid frame: mean {r['all_mean_mm']:.3f}, p95 {r['all_p95_mm']:.3f}, "
                         f"worst {r['all_max_mm']:.2f} mm") if "all_mean_mm" in r else ""
                print(f"  {label:33s} reach {r['reach']:.1%}, mean {r['mean_mm']:.3f} mm, p95 {r['p95_mm']:.3f} mm, "
                      f"ori p95 {r['ori_p95_deg']:.3f} deg (reached frames){every}, IK {r['ik_fps']:.0f} frames/s{extra}")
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


TIAGO_TCPS = {"left": "gripper_left_base_link", "right": "gripper_right_base_link"}
# SynthConfig.workspace_scale for TIAGo Pro's sessions (the unscaled ones run too): as wide as X2W's,
# 30 % less deep. Its arms reach across the table like X2W's but less far into it at table height; a
# uniform 0.7 also brings the hands so close that its bulky wrists meet (p95 3.3 mm, measured).
TIAGO_WORKSPACE = (1.0, 0.7)


def tiago_urdf() -> Path | None:
    """TIAGo Pro's URDF from example-robot-data, its package:// meshes made findable; None when not installed."""
    import os
    from importlib import metadata

    try:
        share = Path(metadata.distribution("example-robot-data").locate_file("cmeel.prefix/share"))
    except metadata.PackageNotFoundError:
        return None
    os.environ["ROS_PACKAGE_PATH"] = str(share)
    return share / "example-robot-data" / "robots" / "tiago_pro_description" / "robots" / "tiago_pro.urdf"


def contact_model(robot):
    """The robot with every pair of non-adjacent links in its collision model, less the pairs already
    in contact at home (the URDF's own design, e.g. finger linkages), and those pairs' names: what
    'no contact anywhere' is measured on."""
    import pinocchio as pin

    from retarget.embodiment_init import with_every_non_adjacent_pair

    every = with_every_non_adjacent_pair(robot)
    geometry = every.collision_model
    data, geometry_data = every.model.createData(), pin.GeometryData(geometry)
    pin.computeDistances(every.model, data, geometry, geometry_data, every.q_from_joints(robot.embodiment.home_vector()))
    touching = {k for k, r in enumerate(geometry_data.distanceResults) if r.min_distance <= 0}
    names = [f"{geometry.geometryObjects[geometry.collisionPairs[k].first].name}/"
             f"{geometry.geometryObjects[geometry.collisionPairs[k].second].name}" for k in sorted(touching)]
    kept = [(p.first, p.second) for k, p in enumerate(geometry.collisionPairs) if k not in touching]
    geometry.removeAllCollisionPairs()
    for a, b in kept:
        geometry.addCollisionPair(pin.CollisionPair(a, b))
    return every, names


def bench_tiago(args) -> None:
    print("\n## TIAGo Pro (example-robot-data, its URDF unchanged, its YAML from `embodiment init`)")
    urdf = tiago_urdf()
    if urdf is None:
        print("skipped: example-robot-data is not installed (pip install --no-deps example-robot-data==6.0.0)")
        return
    from retarget.embodiment_init import init_embodiment, write_embodiment_yaml
    from umi2robot.collision import min_distances

    rows = {(1.0, 1.0): [], TIAGO_WORKSPACE: []}
    with tempfile.TemporaryDirectory() as tmp:
        start = time.perf_counter()
        spec, notes = init_embodiment(urdf, TIAGO_TCPS, "tiago_pro")
        emb = load_embodiment(write_embodiment_yaml(spec, notes, Path(tmp) / "tiago_pro.yaml", urdf))
        print(f"embodiment init: {time.perf_counter() - start:.1f} s, {len(emb.joints)} joints, {len(emb.mimics)} mimic "
              f"joints followed, base {emb.spec.base.type}, {len(emb.spec.collision_pairs)} collision pairs")
        every_pair, touching_at_home = contact_model(load_robot_model(emb))
        for seed in range(args.seeds):
            for scale in rows:
                config = SynthConfig(seed=seed, seconds=args.seconds, workspace_scale=scale)
                trajectory = load_trajectory(synthesize(Path(tmp) / f"s{seed}_{scale[1]}", config, render=False) / "ground_truth")
                result, total, _, per_frame_s = run_ours(emb, trajectory, True)
                rep = result.report
                contacts = int((min_distances(every_pair, result.joints) <= 0).sum())
                rows[scale].append({**errors_on_valid(result.targets, result.reached, result.valid),
                                    "feasible": rep["feasible_fraction"], "fps": len(trajectory) / per_frame_s,
                                    "fps_with_placement": len(trajectory) / total,
                                    "violations": rep["joint_limit_violations"] + rep["velocity_limit_violations"],
                                    "contact_frames": contacts, "base": rep["base"]["placement"]})
                r = rows[scale][-1]
                print(f"seed {seed}, workspace {scale[0]} x {scale[1]}: feasible {r['feasible']:.1%}, every valid frame: mean "
                      f"{r['all_mean_mm']:.3f} mm, p95 {r['all_p95_mm']:.3f} mm, worst {r['all_max_mm']:.1f} mm; "
                      f"{r['violations']} limit violations, {r['contact_frames']} frames with links in contact; "
                      f"{r['fps']:.0f} frames/s with states ({r['fps_with_placement']:.0f} incl. placement); {r['base']}")
    if touching_at_home:
        print(f"left out of the contact check, touching at home: {', '.join(touching_at_home)}")
    med = {scale: {k: statistics.median(r[k] for r in rs) for k in rs[0] if k != "base"} for scale, rs in rows.items()}
    print("\nmedians over seeds:")
    for scale, m in med.items():
        print(f"  workspace {scale[0]} x {scale[1]}: " + ", ".join(f"{k} {v:.3f}" for k, v in m.items()))
    m = med[TIAGO_WORKSPACE]
    checks = {"mean <= 1 mm (every valid frame)": m["all_mean_mm"] <= 1.0, "p95 <= 3 mm": m["all_p95_mm"] <= 3.0,
              "no limit violations": all(r["violations"] == 0 for r in rows[TIAGO_WORKSPACE]),
              "no contact between non-adjacent links": all(r["contact_frames"] == 0 for r in rows[TIAGO_WORKSPACE]),
              ">= 300 frames/s with self-collision": m["fps"] >= 300}
    for name, ok in checks.items():
        print(f"  {'PASS' if ok else 'MISS'}  {name}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seconds", type=float, default=60.0)
    parser.add_argument("--seeds", type=int, default=3)
    parser.add_argument("--robots", default="x2w,tiago_pro", help="comma-separated: x2w, tiago_pro (default both)")
    args = parser.parse_args()
    header("retargeting onto X2W and TIAGo Pro")
    robots = args.robots.split(",")
    unknown = set(robots) - {"x2w", "tiago_pro"}
    if unknown:
        parser.error(f"unknown robot(s) {', '.join(sorted(unknown))}: choose x2w, tiago_pro")
    if "x2w" in robots:
        bench_x2w(args)
    if "tiago_pro" in robots:
        bench_tiago(args)


if __name__ == "__main__":
    main()
