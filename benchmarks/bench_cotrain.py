"""Does UMI co-training help when robot data is scarce? (issue: co-training runs from YAML)

    python benchmarks/bench_cotrain.py                       # robot amounts 2, 4, 8 rollouts; ~30-45 min on 2 cores
    python benchmarks/bench_cotrain.py --robot 2 4 --umi-sessions 6 --steps 600

Data: synthetic X2W robot demos (`synth-robot`, 12 s rollouts, 64 px head + wrist cameras), a
fixed held-out set of robot demos from other seeds (never trained on, never tuned on), and
synthetic UMI sessions converted from their ground truth (wrist cameras only, UMI gripper look).
For each robot amount, two runs with the same steps and batch (same compute): robot only, and
robot + UMI (half the samples from UMI). Printed: held-out robot action error over the 50-step
chunk (mean absolute, un-normalised) overall and for arms and grippers.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from common import header

from cotrain.train import train
from cotrain.train_config import load_train_config
from umi2robot.convert.batch import convert_batch
from umi2robot.convert.job import ConvertOptions
from umi2robot.synth.generate import SynthConfig, synthesize
from umi2robot.synth.robot_demos import RobotDemoConfig, write_robot_demos

SIZE = 64


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--robot", type=int, nargs="+", default=[2, 4, 8], help="robot rollouts per run")
    parser.add_argument("--umi-sessions", type=int, default=8)
    parser.add_argument("--seconds", type=float, default=12.0)
    parser.add_argument("--steps", type=int, default=800)
    parser.add_argument("--batch", type=int, default=16)
    parser.add_argument("--preset", default="small")
    args = parser.parse_args()
    header("co-training: robot only vs robot + UMI, held-out robot action error")
    start = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        write_robot_demos(tmp / "test", RobotDemoConfig(episodes=3, seconds=args.seconds, resolution=SIZE, seed=99, codec="h264"))
        for n in args.robot:
            write_robot_demos(tmp / f"robot{n}", RobotDemoConfig(episodes=n, seconds=args.seconds, resolution=SIZE, seed=1,
                                                                 codec="h264"))
        sessions = [synthesize(tmp / f"s{i}", SynthConfig(seed=100 + i, seconds=args.seconds, resolution=320))
                    for i in range(args.umi_sessions)]
        convert_batch(sessions, tmp / "umi", ConvertOptions(from_ground_truth=True, codec="h264", resolution=SIZE), workers=2)
        print(f"data made in {time.perf_counter() - start:.0f} s")
        print(f"| robot rollouts | UMI sessions | steps x batch | robot only: error (arms, grippers) | "
              f"robot + UMI: error (arms, grippers) | ratio |")
        print("|---|---|---|---|---|---|")
        for n in args.robot:
            row = []
            for with_umi in (False, True):
                datasets = [{"path": str(tmp / f"robot{n}"), "source": "robot"}]
                if with_umi:
                    datasets.append({"path": str(tmp / "umi"), "source": "umi"})
                config = load_train_config(None, data={
                    "datasets": datasets, "mixture": {"umi_share": 0.5 if with_umi else 0.0},
                    "model": {"preset": args.preset, "backbone": {"image_size": SIZE}}, "batch_size": args.batch,
                    "steps": args.steps, "checkpoint_dir": str(tmp / f"run{n}{with_umi}"), "log_every": 10**9,
                    "optimiser": {"lr": 3e-4, "warmup_steps": 50},
                    "eval": {"dataset": {"path": str(tmp / "test"), "source": "robot"}, "held_out_episodes": 0,
                             "max_frames": 64}})
                t0 = time.perf_counter()
                e = train(config, resume=False, log=lambda *a: None).evaluation
                arms = (e["chunk"]["left_arm"] + e["chunk"]["right_arm"]) / 2
                row.append((e["overall_chunk"], arms, e["chunk"]["grippers"], time.perf_counter() - t0))
            (a, a_arm, a_grip, ta), (b, b_arm, b_grip, tb) = row
            print(f"| {n} | {args.umi_sessions if True else 0} | {args.steps} x {args.batch} | {a:.4f} ({a_arm:.4f}, {a_grip:.4f}) "
                  f"[{ta:.0f} s] | {b:.4f} ({b_arm:.4f}, {b_grip:.4f}) [{tb:.0f} s] | {b / a:.2f} |", flush=True)
    print(f"total {time.perf_counter() - start:.0f} s")


if __name__ == "__main__":
    main()
