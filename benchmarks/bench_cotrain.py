"""Does UMI co-training help when robot data is scarce? (issue: co-training runs from YAML)

    python benchmarks/bench_cotrain.py                       # robot amounts 2, 4, 8 rollouts; ~40 min on 2 cores
    python benchmarks/bench_cotrain.py --robot 2 4 --umi-sessions 6 --steps 600 --keep /tmp/cotrain

Data: synthetic X2W robot demos (`synth-robot`, 12 s rollouts, 64 px head + wrist cameras), a
fixed held-out set of robot demos from other seeds (never trained on, never tuned on), and
synthetic UMI sessions converted from their ground truth (wrist cameras only, UMI gripper look).
For each robot amount, two runs with the same steps and batch (same compute): robot only, and
robot + UMI (half the samples from UMI). Printed: held-out robot action error over the 50-step
chunk (mean absolute, un-normalised) overall and for arms and grippers, and the closed-loop
sub-task success in the kinematic X2W simulation on two held-out demonstrations (no latency)
with the worse hand's closest approach to each sub-task's goal.
`--keep DIR` keeps the data and checkpoints (bench_runtime.py --checkpoint reads them).
"""

from __future__ import annotations

import argparse
import shutil
import tempfile
import time
from pathlib import Path

from common import header

from cotrain.policy import Policy
from cotrain.train import train
from cotrain.train_config import load_train_config
from umi2robot.closed_loop import ClosedLoopConfig, evaluate_closed_loop
from umi2robot.convert.batch import convert_batch
from umi2robot.pipeline import PipelineConfig, VideoSettings
from umi2robot.synth.generate import SynthConfig, synthesize
from umi2robot.synth.robot_demos import RobotDemoConfig, write_robot_demos

SIZE = 64


def make_data(root: Path, robot_amounts: list[int], umi_sessions: int, seconds: float) -> None:
    write_robot_demos(root / "test", RobotDemoConfig(episodes=3, seconds=seconds, resolution=SIZE, seed=99, codec="h264"))
    for n in robot_amounts:
        write_robot_demos(root / f"robot{n}", RobotDemoConfig(episodes=n, seconds=seconds, resolution=SIZE, seed=1, codec="h264"))
    sessions = [synthesize(root / "sessions" / f"s{i}", SynthConfig(seed=100 + i, seconds=seconds, resolution=320))
                for i in range(umi_sessions)]
    convert_batch(sessions, root / "umi", PipelineConfig(trajectory="ground_truth", video=VideoSettings(codec="h264", resolution=SIZE)), workers=2)
    shutil.rmtree(root / "sessions")


def hold_still_error(test: Path, chunk: int = 50, max_frames: int = 64) -> float:
    """The trivial policy's held-out error: every target of the chunk = the current joint positions."""
    import numpy as np

    from cotrain.data import load_episodes
    from cotrain.train_config import DatasetEntry
    from cotrain.transforms import action_transform

    errors = []
    for ep in load_episodes(DatasetEntry(path=str(test), source="robot"), 16)[0]:
        hold_at = action_transform("delta", ep.embodiment).decode  # a zero delta = the joints where they are, wheels still
        for k in np.linspace(0, len(ep) - 1, min(len(ep), max_frames)).astype(int):
            hold = hold_at(np.zeros(ep.actions.shape[1]), ep.states[k])
            errors.append(np.abs(ep.actions[k:k + chunk] - hold).mean())
    return float(np.mean(errors))


def run_name(robot: int, with_umi: bool, args) -> str:
    pooled = with_umi and args.normalisation == "pooled"  # with one source, pooled statistics are per-source ones
    delta = args.actions == "delta"
    return f"run-robot{robot}{'-umi' if with_umi else ''}{'-pooled' if pooled else ''}{'-delta' if delta else ''}"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--robot", type=int, nargs="+", default=[2, 4, 8], help="robot rollouts per run")
    parser.add_argument("--umi-sessions", type=int, default=8)
    parser.add_argument("--seconds", type=float, default=12.0)
    parser.add_argument("--steps", type=int, default=1000)
    parser.add_argument("--batch", type=int, default=16)
    parser.add_argument("--preset", default="mini")
    parser.add_argument("--keep", type=Path, help="keep data and checkpoints here (reused when already there)")
    parser.add_argument("--normalisation", choices=["per-source", "pooled"], default="per-source",
                        help="statistics per embodiment and source, or pooled over the sources of an embodiment")
    parser.add_argument("--actions", choices=["absolute", "delta"], default="absolute",
                        help="what the model predicts: joint targets, or targets relative to the state's joints")
    args = parser.parse_args()
    header("co-training: robot only vs robot + UMI, held-out robot action error and closed-loop success")
    start = time.perf_counter()
    tmp_ctx = tempfile.TemporaryDirectory()
    root = args.keep or Path(tmp_ctx.name)
    root.mkdir(parents=True, exist_ok=True)
    if not (root / "umi" / "meta" / "info.json").exists():
        make_data(root, args.robot, args.umi_sessions, args.seconds)
    print(f"data ready in {time.perf_counter() - start:.0f} s; {args.preset} preset, {args.steps} steps x {args.batch}, "
          f"{args.normalisation} normalisation, {args.actions} actions")
    print(f"held-out error of holding still (the trivial policy): {hold_still_error(root / 'test'):.4f}")
    print("| robot rollouts | UMI sessions | robot only: error (arms, grippers) | robot + UMI: error (arms, grippers) | "
          "error ratio | closed-loop success: robot only → + UMI (worse hand's closest approach, median) |")
    print("|---|---|---|---|---|---|")
    closed_loop = ClosedLoopConfig(seeds=(99000, 99001), seconds=args.seconds, resolution=SIZE)
    for n in args.robot:
        row = []
        for with_umi in (False, True):
            datasets = [{"path": str(root / f"robot{n}"), "source": "robot"}]
            if with_umi:
                datasets.append({"path": str(root / "umi"), "source": "umi"})
            config = load_train_config(None, data={
                "datasets": datasets, "mixture": {"umi_share": 0.5 if with_umi else 0.0}, "actions": args.actions,
                "normalisation": {"per_source": args.normalisation == "per-source"},
                "model": {"preset": args.preset, "backbone": {"image_size": SIZE}}, "batch_size": args.batch,
                "steps": args.steps, "checkpoint_dir": str(root / run_name(n, with_umi, args)),
                "log_every": 10**9, "optimiser": {"lr": 3e-4, "warmup_steps": 50},
                "eval": {"dataset": {"path": str(root / "test"), "source": "robot"}, "held_out_episodes": 0,
                         "max_frames": 64}})
            t0 = time.perf_counter()
            result = train(config, resume=args.keep is not None, log=lambda *a: None)  # a kept, finished run is reused
            e = result.evaluation
            loop = evaluate_closed_loop(Policy.load(result.checkpoint), closed_loop)
            arms = (e["chunk"]["left_arm"] + e["chunk"]["right_arm"]) / 2
            row.append((e["overall_chunk"], arms, e["chunk"]["grippers"], loop, time.perf_counter() - t0))
        (a, a_arm, a_grip, la, ta), (b, b_arm, b_grip, lb, tb) = row
        print(f"| {n} | {args.umi_sessions} | {a:.4f} ({a_arm:.4f}, {a_grip:.4f}) [{ta:.0f} s] | "
              f"{b:.4f} ({b_arm:.4f}, {b_grip:.4f}) [{tb:.0f} s] | {b / a:.2f} | {la['overall']:.2f} → {lb['overall']:.2f} "
              f"(closest {la['closest_mm']:.0f} → {lb['closest_mm']:.0f} mm) |", flush=True)
    print(f"total {time.perf_counter() - start:.0f} s")
    tmp_ctx.cleanup()


if __name__ == "__main__":
    main()
