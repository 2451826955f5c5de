"""Asynchronous runtime (issue: async inference runtime and closed-loop evaluation).

    python benchmarks/bench_runtime.py --checkpoint /tmp/cotrain/runs/umi0.75-pooled-seed0   # from bench_cotrain.py --keep
    python benchmarks/bench_runtime.py                                                # trains its own mini policy first

1. On the wall clock, with 0-300 ms of latency injected into each inference of the real model:
   the delay estimate (mean of the last R = 5 rounds, in 30 Hz steps) against the true delay, and
   the 30 Hz command-interval error of the async runtime (policy in its own thread at <= 10 Hz)
   against the baseline a naive loop gives: infer, send that chunk's first three actions, infer
   again (the robot waits during every inference).
2. Closed-loop sub-task success in the kinematic X2W simulation on held-out demonstrations under
   that latency, with and without action-prefix conditioning.
"""

from __future__ import annotations

import argparse
import dataclasses
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np
from common import header

from cotrain.policy import Policy
from cotrain.runtime import RealTimeRunner, RuntimeConfig, interval_errors
from umi2robot.closed_loop import ClosedLoopConfig, KinematicX2W, evaluate_closed_loop, references

SIZE = 64


def train_policy(root: Path) -> Path:
    from cotrain.train import train
    from cotrain.train_config import load_train_config
    from umi2robot.synth.robot_demos import RobotDemoConfig, write_robot_demos

    write_robot_demos(root / "robot", RobotDemoConfig(episodes=4, seconds=12.0, resolution=SIZE, seed=1, codec="h264"))
    config = load_train_config(None, data={
        "datasets": [{"path": str(root / "robot"), "source": "robot"}], "batch_size": 16, "steps": 600,
        "model": {"preset": "mini", "backbone": {"image_size": SIZE}}, "checkpoint_dir": str(root / "run"),
        "log_every": 10**9, "optimiser": {"lr": 3e-4, "warmup_steps": 50}, "eval": {"held_out_episodes": 0}})
    return train(config, resume=False, log=lambda *a: None).checkpoint


def an_observation(seed: int = 99000) -> tuple[dict, np.ndarray]:
    from retarget.pipeline import Retargeter
    from umi2robot.embodiment import load_embodiment
    from umi2robot.synth.robot_demos import RobotCameras

    config = ClosedLoopConfig(seeds=(seed,), resolution=SIZE)
    retargeter = Retargeter(load_embodiment("x2w"))
    ref = references(config, retargeter)[0]
    sim = KinematicX2W(retargeter.robot, ref, 0, RobotCameras(seed, config.seconds, SIZE))
    return {"images": sim.images(0), "state": sim.state(), "task": f"{ref.task}: reach"}, sim.hold_action()


def wall_clock(policy: Policy, observation: dict, hold: np.ndarray, latency_s: float, seconds: float) -> dict:
    """The async runtime and the naive loop with `latency_s` added to every inference."""
    def slow(obs, prefix):
        chunk = policy(obs, prefix)
        time.sleep(latency_s)
        return chunk

    runner = RealTimeRunner(slow, lambda: observation, lambda a: None, hold, RuntimeConfig(max_delay=policy.spec.max_delay))
    runner.run(seconds)
    rounds = runner.scheduler.rounds[5:] or runner.scheduler.rounds  # once the window holds real rounds
    est = np.array([r.estimated_delay for r in rounds])
    true = np.array([r.true_delay for r in rounds])
    period, sent = 1 / 30, []
    deadline, end = time.monotonic(), time.monotonic() + seconds
    while time.monotonic() < end:  # the naive loop: infer, send three actions, infer again
        chunk = slow(observation, None)
        for _ in chunk[:3]:
            deadline = max(deadline + period, time.monotonic())
            time.sleep(max(0.0, deadline - time.monotonic()))
            sent.append(time.monotonic())
    return {"rounds": len(rounds), "inference_ms": statistics.median(r.seconds for r in rounds) * 1e3,
            "true": float(true.mean()), "estimated": float(est.mean()), "mae": float(np.abs(est - true).mean()),
            "clamped": bool((true > policy.spec.max_delay).any()), "async": runner.jitter(),
            "naive": interval_errors(sent, period)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--checkpoint", type=Path, help="a trained checkpoint (run folder or step folder)")
    parser.add_argument("--seconds", type=float, default=10.0, help="wall-clock seconds per jitter / delay run")
    parser.add_argument("--latencies-ms", type=float, nargs="+", default=[0, 100, 200, 300])
    parser.add_argument("--seeds", type=int, nargs="+", default=[99000, 99001], help="held-out demonstrations")
    args = parser.parse_args()
    header("async runtime: jitter, delay estimate, success with and without prefix conditioning")
    with tempfile.TemporaryDirectory() as tmp:
        checkpoint = args.checkpoint or train_policy(Path(tmp))
        policy = Policy.load(checkpoint)
        print(f"policy: {checkpoint} (chunk {policy.spec.chunk}, max delay {policy.spec.max_delay})")
        observation, hold = an_observation()
        policy(observation, None)  # warm up

        print("\n| injected latency | rounds | inference (median) | true delay (steps) | estimate | mean abs error | "
              "30 Hz interval error, async: p99 / max | naive loop (baseline): p99 / max | ratio of max |")
        print("|---|---|---|---|---|---|---|---|---|")
        for latency in args.latencies_ms:
            d = wall_clock(policy, observation, hold, latency / 1000, args.seconds)
            a, n = d["async"], d["naive"]
            print(f"| {latency:g} ms | {d['rounds']} | {d['inference_ms']:.0f} ms | {d['true']:.2f} | {d['estimated']:.2f}"
                  f"{' (clamped to d_max)' if d['clamped'] else ''} | {d['mae']:.2f} | {a['p99_ms']:.1f} / {a['max_ms']:.1f} ms"
                  f" | {n['p99_ms']:.1f} / {n['max_ms']:.1f} ms | {n['max_ms'] / max(a['max_ms'], 1e-3):.1f}x |", flush=True)

        print("\n| injected latency | success: with prefix conditioning / without (naive async) | closest approach (median) "
              "| largest joint-command step | per sub-task (with / without) |")
        print("|---|---|---|---|---|")
        config = ClosedLoopConfig(seeds=tuple(args.seeds), resolution=SIZE)
        from retarget.pipeline import Retargeter
        from umi2robot.embodiment import load_embodiment

        refs = references(config, Retargeter(load_embodiment("x2w")))
        for latency in args.latencies_ms:
            at = dataclasses.replace(config, latency_s=latency / 1000)
            results = [evaluate_closed_loop(policy, at, RuntimeConfig(max_delay=policy.spec.max_delay, prefix=p), refs=refs)
                       for p in (True, False)]
            per = ", ".join(f"{k} {results[0]['per_subtask'][k]:.2f}/{results[1]['per_subtask'][k]:.2f}"
                            for k in results[0]["per_subtask"])
            w, wo = results
            print(f"| {latency:g} ms | {w['overall']:.2f} / {wo['overall']:.2f} | {w['closest_mm']:.0f} / {wo['closest_mm']:.0f} mm"
                  f" | {w['max_command_step_rad']:.3f} / {wo['max_command_step_rad']:.3f} rad | {per} |", flush=True)


if __name__ == "__main__":
    main()
