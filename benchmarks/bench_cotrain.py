"""What UMI data is for: a co-training experiment about coverage (issue 23).

    python benchmarks/bench_cotrain.py --keep /tmp/cotrain          # the whole experiment, ~54 min on 2 cores
    python benchmarks/bench_cotrain.py --seeds 1 --steps 200 --shares 0 0.5 --dagger-budget 0   # a quick look
    python benchmarks/bench_cotrain.py --validation-only --steps 1500 --keep /tmp/cotrain-1500  # choosing a setting
    python benchmarks/bench_cotrain.py --shares 0.5 --dagger-rounds 3 --keep /tmp/cotrain-dagger  # DAgger as XR-2 ran it
    python benchmarks/bench_cotrain.py --device cuda --steps 30000 --preset small --image-size 64   # on a GPU

The task family (fixed before the first run; docs/cotrain_experiment.md): fold the garments on the
table, the garments moved s metres across it (`synth.motion.garments`), s from -0.15 to 0.15.
Every episode, robot or UMI, is retargeted onto X2W standing at one station at the table
(`PlacementConfig.stance`), so where the garments lie is where the arms must reach.

- robot demos (`synth-robot`, head + wrist cameras, the robot's grey wrist): 8 rollouts, s in
  the robot cell's narrow slice -0.15 to -0.09 (the garments on its left);
- UMI sessions (ground-truth trajectories, wrist cameras only, the UMI gripper with tagged
  fingers): 16 sessions, s spread evenly over the whole family;
- held-out evaluation (seeds never trained on): 3 demonstrations inside the slice (the control),
  3 outside it (s 0.06–0.15); closed loop in the kinematic X2W (`umi2robot.closed_loop`), each
  sub-task from the demonstration's state, each inference taking a 10 Hz round (`--latency-ms`, the
  actions sent meanwhile its chunk's prefix), plus the offline action error on the same episodes;
  and, for power, 12 more demonstrations inside and 12 outside (added after the second run from
  nothing, no policy or setting changed for them);
- validation sets (8 demonstrations inside the slice, 8 outside), never a test set: what the
  settings were chosen on, and (inside) what the DAgger budget rule reads its success from.

Runs (the same steps and batch each, i.e. the same compute; three training seeds each): UMI share
0 (robot only), 0.25, 0.5, 0.75 (`--shares 0 0.1 0.25 0.5 0.75` adds a tenth). Then XR-2's
DAgger stage on each share-0.5 policy, the co-trained one (`--dagger-from S`: share S): rolled out on
8 collection demonstrations inside the slice, an operator takes over each sub-task where the policy
strays 5 cm from the demonstration (`umi2robot.interventions`; `synth-robot` writes the correction
from the policy's joints there, over a human's recovery time), and the policy is post-trained on
its demos and B (24) of its corrections (1:1 by trajectory count) for the same steps whichever way
B is split: by XR-2's rule from those policies' validation success, uniformly, or not at all
(demos only). With
`--dagger-rounds R` (XR-2 ran 3) this repeats: each round on fresh collection demonstrations, from
the last round's policy, on every correction so far, the rule reading its own last policies'
validation success.
Judged each round inside the slice and, on the weakest sub-task alone, on 12 more held-out items.
`--dagger-chained` runs the DAgger stage on whole items, as a deployed robot runs the task: each
sub-task from where the last left the robot, in validation, the operator's rollouts and the judge.
Printed: tables (mean and min–max over seeds), the machine and the command, and each of the issue's
targets met or not (`cotrain_targets.py`, which also judges a kept results.json again); written:
results.json and cotrain_experiment.png in the output folder.
"""

from __future__ import annotations

import argparse
import dataclasses
import functools
import json
import multiprocessing
import os
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path

import numpy as np
from common import header
from cotrain_targets import pooled, print_verdicts

from cotrain.config import PRESETS, model_config_from
from cotrain.data import CAMERA_SLOTS, SOURCES, load_episodes
from cotrain.mixture import allocate_trajectories, dagger_allocation
from cotrain.policy import Policy
from cotrain.train import resolved_device, train
from cotrain.train_config import DEVICES, DatasetEntry, KeyMap, load_train_config
from cotrain.transforms import KINDS as ACTION_KINDS
from retarget.pipeline import RetargetConfig, Retargeter
from retarget.placement import PlacementConfig
from umi2robot.closed_loop import ClosedLoopConfig, evaluate_closed_loop, references
from umi2robot.convert.batch import convert_batch
from umi2robot.embodiment import load_embodiment
from umi2robot.interventions import REASONS, Takeover
from umi2robot.pipeline import PipelineConfig, VideoSettings
from umi2robot.synth.generate import SynthConfig, synthesize
from umi2robot.synth.motion import SUBTASKS
from umi2robot.synth.robot_demos import RobotCameras, RobotDemoConfig, write_robot_demos

SECONDS = 12.0
STANCE = (0.0, -0.65, float(np.pi / 2))  # X2W's station at the table: where the searched placement puts it at w = 1
FAMILY = (-0.15, 0.15)  # garment shifts (m) the task family spans, every one feasible for X2W at the stance
ROBOT_SLICE = (-0.15, -0.09)
OUTSIDE = (0.06, 0.15)
# what the policies see of the 89-D state: no joint velocities or efforts (with them a policy crawls in
# closed loop, continuing the motion it sees; validation success inside 0.25 with them, 0.33-0.58 without)
SEEN_STATE = ("joint_position", "left_ee_pose", "right_ee_pose", "wheel_position")
SETS = {  # name: (RobotDemoConfig seed, episodes, garment shift range)
    "inside": (97, 3, ROBOT_SLICE),
    "outside": (99, 3, OUTSIDE),
    # what DAgger's budget rule reads; with the next, what the settings were chosen on (2 items a side at
    # first, 8 since the normalisation was chosen: 2 items a seed gave the rule 6 attempts a sub-task)
    "validation": (96, 8, ROBOT_SLICE),
    "validation-outside": (95, 8, OUTSIDE),
    # DAgger's target is one sub-task (the weakest on validation); 3 items a seed cannot tell one success
    # from two, so the DAgger runs are also judged on that sub-task alone over 12 more held-out items
    "weakest": (98, 12, ROBOT_SLICE),
    # 3 items a seed make a seed's success a coarse figure (one attempt is 0.06): the share runs are
    # also judged on 12 more held-out demonstrations outside and inside the slice (added after the
    # second run from nothing, which changed no policy or setting)
    "outside-more": (92, 12, OUTSIDE),
    "inside-more": (91, 12, ROBOT_SLICE),
    # DAgger's collection: demonstrations the base policies are rolled out on for the operator's
    # takeovers (the k-th takeover of a sub-task on the k-th; more of them, the first 8 the same, where a
    # split gives a sub-task more than 8)
    "collection": (94, 8, ROBOT_SLICE),
}
WITH_DATASETS = ("inside", "outside")  # the test sets also written as datasets, for the offline action error


def demo_config(seed: int, episodes: int, shifts: tuple[float, float], size: int, **extra) -> RobotDemoConfig:
    return RobotDemoConfig(episodes=episodes, seconds=SECONDS, resolution=size, seed=seed, codec="h264",
                           garment_shift=shifts, stance=STANCE, **extra)


def station_retargeter() -> Retargeter:
    """X2W's retargeter at the table's station, as every episode and reference of the experiment uses it."""
    return Retargeter(load_embodiment("x2w"), RetargetConfig(placement=PlacementConfig(stance=STANCE)))


def station_references(loop: ClosedLoopConfig) -> list:
    """A closed-loop config's demonstrations retargeted at the station (in a worker process)."""
    return references(loop, station_retargeter())


def closed_loop_config(name: str, size: int, latency_s: float, episodes: int | None = None,
                       seed: int | None = None) -> ClosedLoopConfig:
    """A set's demonstrations as a closed-loop config, each inference taking `latency_s` (`episodes`:
    that many instead of the set's own; `seed`: another set of demonstrations like it)."""
    own, count, shifts = SETS[name]
    seed, episodes = own if seed is None else seed, episodes or count
    demos = demo_config(seed, episodes, shifts, size)
    seeds = tuple(seed * 1000 + i for i in range(episodes))  # the rollout seeds write_robot_demos uses
    return ClosedLoopConfig(seeds=seeds, seconds=SECONDS, resolution=size, garment_shifts=tuple(demos.shift_for(s) for s in seeds),
                            stance=STANCE, latency_s=latency_s)


def _start_worker(threads: int | None) -> None:
    """A pool worker: gone with its parent, and on `threads` torch threads where given. A worker that
    only evaluates or collects takeovers trains nothing that would set them, and two such workers on
    torch's default (every core each) ran several times slower than one thread each."""
    from umi2robot.processes import exit_with_parent

    exit_with_parent()
    if threads:
        import torch

        torch.set_num_threads(threads)


def worker_pool(workers: int, threads: int | None = None) -> ProcessPoolExecutor:
    """`workers` spawned processes (fork would inherit the parent's busy thread pools) for the runs."""
    return ProcessPoolExecutor(max(1, workers), mp_context=multiprocessing.get_context("spawn"),
                               initializer=_start_worker, initargs=(threads,))


def write_demo_sets(jobs: list[tuple[Path, RobotDemoConfig]], workers: int) -> None:
    """The robot datasets not written yet, `workers` at a time."""
    todo = [job for job in jobs if not (job[0] / "meta" / "info.json").exists()]
    with worker_pool(min(workers, len(todo))) as pool:
        list(pool.map(write_robot_demos, [out for out, _ in todo], [config for _, config in todo]))


def make_data(root: Path, args) -> None:
    """Robot demos, the test sets as datasets (for the offline error) and, where a run reads them, the UMI sessions."""
    size = args.image_size
    write_demo_sets([(root / "robot", demo_config(1, args.robot_rollouts, ROBOT_SLICE, size))]
                    + [(root / f"test-{name}", demo_config(*SETS[name], size)) for name in WITH_DATASETS],
                    args.workers)
    if any(share > 0 for share in args.shares) and not (root / "umi" / "meta" / "info.json").exists():
        shifts = np.linspace(*FAMILY, args.umi_sessions)
        configs = [SynthConfig(seed=100 + i, seconds=SECONDS, resolution=64, garment_shift=float(w)) for i, w in enumerate(shifts)]
        # a session a worker, its two cameras one after the other: a session's own two render processes
        # cost about what they saved (8.1 s a session alone, 7.5 s on two), and the same frames come out
        with worker_pool(min(args.workers, len(configs))) as pool:
            sessions = list(pool.map(functools.partial(synthesize, workers=1),
                                     [root / "sessions" / f"s{i}" for i in range(len(configs))], configs))
        pipeline = PipelineConfig(trajectory="ground_truth", video=VideoSettings(codec="h264", resolution=size),
                                  retarget=RetargetConfig(placement=PlacementConfig(stance=STANCE)))
        convert_batch(sessions, root / "umi", pipeline, workers=args.workers)


@functools.lru_cache(maxsize=None)
def test_episodes(dataset: Path, image_size: int) -> list:
    """A test set's episodes, decoded once per process (every run of a worker evaluates on them)."""
    return load_episodes(DatasetEntry(path=str(dataset), source="robot"), image_size)[0]


def offline_error(policy: Policy, dataset: Path, frames_per_episode: int = 24) -> dict:
    """Held-out action error (mean absolute joint-target error over the chunk, rad) of the policy
    and of holding still, on a robot dataset's frames."""
    episodes = test_episodes(dataset, policy.spec.image_size)
    emb = load_embodiment(policy.embodiment.layout)
    joints, state_joints = emb.action.block("joint_position").slice, emb.state.block("joint_position").slice
    errors, still = [], []
    for ep in episodes:
        for k in np.linspace(0, len(ep) - 1, min(len(ep), frames_per_episode)).astype(int):
            chunk = policy({"images": {slot: frames[k] for slot, frames in ep.images.items()}, "state": ep.states[k],
                            "task": f"{ep.task}: {ep.subtasks[k]}"})
            truth = ep.actions[k:k + len(chunk), joints]
            errors.append(np.abs(chunk[:len(truth), joints] - truth).mean())
            still.append(np.abs(ep.states[k, state_joints][None] - truth).mean())
    return {"policy": float(np.mean(errors)), "hold_still": float(np.mean(still))}


def model_overrides(args) -> dict:
    """What the command line sets of the preset's model: checked before any data is made, then trained."""
    return {"backbone": {"image_size": args.image_size, "keypoints": args.keypoints},
            "expert": {"chunk": args.chunk, "sources": len(SOURCES) if args.source_token else 0}}


def train_run(root: Path, name: str, datasets: list[dict], mixture: dict, seed: int, args, post: dict | None = None) -> Path:
    """A run from scratch, or (`post`: init_from, steps, lr) post-training from a checkpoint."""
    post = post or {"init_from": None, "steps": args.steps, "lr": args.lr}
    # the default key map's cameras, those chosen; a dataset's absent ones are skipped when it loads
    cameras = {slot: key for slot, key in KeyMap().cameras.items() if slot in args.cameras}
    datasets = [{**entry, "keys": {"cameras": cameras}} for entry in datasets]
    config = load_train_config(None, data={
        "datasets": datasets, "mixture": mixture, "actions": args.actions, "seed": seed, "init_from": post["init_from"],
        "model": {"preset": args.preset, **model_overrides(args)},
        "batch_size": args.batch, "steps": post["steps"], "checkpoint_dir": str(root / "runs" / name), "log_every": 10**9,
        "optimiser": {"lr": post["lr"], "warmup_steps": 50 if post["init_from"] is None else 20},
        "eval": {"held_out_episodes": 0}, "device": args.device,
        "state_blocks": None if args.state_blocks == ["all"] else args.state_blocks,
        "normalisation": {"per_source": args.normalisation == "per-source"},
        "threads": args.threads, "state_noise": args.state_noise if post["init_from"] is None else 0.0})
    return train(config, resume=True, log=lambda *a: None).checkpoint  # a kept, finished run is reused


@functools.lru_cache(maxsize=None)
def scene_cameras(seed: int, seconds: float, resolution: int, garment_shift: float) -> RobotCameras:
    """A demonstration's cameras, built once a worker: every policy a worker judges meets the same
    scenes, and building one's textures (0.8 s) was a fifth of judging it. About 30 MB each, and a
    worker meets 40 at most (the share runs' sets)."""
    return RobotCameras(seed, seconds, resolution, garment_shift)


def evaluate(checkpoint: Path, root: Path, refs: dict, loops: dict, names: tuple[str, ...]) -> dict:
    policy = Policy.load(checkpoint)
    out = {}
    for name in names:
        # the flow's noise afresh per set: a set's figures must not depend on which sets ran before it
        policy.generator.manual_seed(0)
        loop = evaluate_closed_loop(policy, loops[name], refs=refs[name], cameras_for=scene_cameras)
        closest = {s: float(np.median([a["closest_mm"] for a in loop["attempts"] if a["subtask"] == s]))
                   for s in loop["per_subtask"]}  # the worse hand's closest approach to the sub-task's goal
        out[name] = {"success": loop["overall"], "per_subtask": loop["per_subtask"], "closest_mm": loop["closest_mm"],
                     "closest_mm_per_subtask": closest, "attempts": len(loop["attempts"]),
                     "all_subtasks": loop["all_subtasks"], "chained": loop["chained"]}
        if name in WITH_DATASETS:
            out[name]["error"] = offline_error(policy, root / f"test-{name}")
    return out


def run_job(job: dict) -> dict:
    """One run in a worker process: train (or take the job's finished checkpoint), then evaluate on the named sets."""
    t0 = time.perf_counter()
    checkpoint = job.get("checkpoint") or train_run(job["root"], job["name"], job["datasets"], job["mixture"], job["seed"],
                                                    job["args"], job.get("post"))
    result = evaluate(checkpoint, job["root"], job["refs"], job["loops"], job["sets"])
    return {**result, "checkpoint": str(checkpoint), "seconds": time.perf_counter() - t0}


def run_all(jobs: list[dict], args, describe) -> list[dict]:
    """The runs, `args.workers` at a time (each on `args.threads` threads), in job order."""
    results: list[dict | None] = [None] * len(jobs)
    with worker_pool(args.workers, args.threads) as pool:
        futures = {pool.submit(run_job, job): i for i, job in enumerate(jobs)}
        for future in as_completed(futures):
            i = futures[future]
            results[i] = future.result()
            print(f"  {describe(jobs[i], results[i])} [{results[i]['seconds']:.0f} s]", flush=True)
    return results


def spread(values: list[float], digits: int = 2) -> str:
    return f"{np.mean(values):.{digits}f} ({min(values):.{digits}f}–{max(values):.{digits}f})"


def plot(results: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    dagger = results.get("dagger")
    shares = sorted(results["shares"], key=float)
    sweep = len(shares) > 1 or not dagger  # one share and DAgger (`--shares 0`): the DAgger panels alone
    panels = sweep + 2 * bool(dagger)
    fig, axes = plt.subplots(1, panels, figsize=(5.4 * panels, 4.2), squeeze=False)
    a = axes[0][0]
    items = SETS["outside"][1] + SETS["outside-more"][1]
    for name, colour in (("outside", "tab:red"), ("inside", "tab:blue")) if sweep else ():
        runs = [[pooled(r, (name, f"{name}-more")) for r in results["shares"][s]] for s in shares]
        x = [float(s) for s in shares]
        mean = [np.mean(v) for v in runs]
        a.errorbar(x, mean, yerr=[[m - min(v) for m, v in zip(mean, runs)], [max(v) - m for m, v in zip(mean, runs)]],
                   marker="o", capsize=4, color=colour, label=f"{name} the robot slice")
    if sweep:
        a.axhline(0, color="grey", lw=1, ls=":", label="holding still")
        a.set(xlabel="UMI share of the training samples", ylabel=f"closed-loop sub-task success, {items} held-out items",
              title="robot demos narrow, UMI wide: success vs UMI share", ylim=(-0.05, 1.05))
        a.legend()
    if dagger:
        rules = (("demos only", "post-trained on demos only", "tab:cyan", -0.1), ("uniform", "+ corrections, uniform", "tab:grey", 0),
                 ("budget rule", "+ corrections, budget rule", "tab:green", 0.1))
        groups = (("weakest", f"{dagger['weakest']} alone, {SETS['weakest'][1]} more items"), ("inside", "every sub-task, inside"))
        for axis, (group, title) in zip(axes[0][int(sweep):], groups):
            for rule, label, colour, dx in rules:
                rounds = [dagger["before"]["runs"]] + [r["runs"] for r in dagger[rule]["rounds"]]
                values = [[run[group]["success"] for run in runs] for runs in rounds]
                mean = [np.mean(v) for v in values]
                x = np.arange(len(values)) + dx
                axis.errorbar(x, mean, yerr=[[m - min(v) for m, v in zip(mean, values)], [max(v) - m for m, v in zip(mean, values)]],
                              marker="o", capsize=3, color=colour, label=label)
                for k, v in enumerate(values):  # each seed
                    axis.plot(np.full(len(v), x[k]), v, "k.", ms=3)
            axis.set_xticks(range(dagger["rounds"] + 1))
            axis.set(xlabel=f"DAgger round (0: the {dagger['before']['name']} policy)", ylabel="closed-loop success", ylim=(-0.05, 1.05),
                     title=f"DAgger{', chained' if dagger.get('chained') else ''}, {title}:\n{dagger['budget']} takeovers a round")
            axis.legend(fontsize=7, loc="upper left")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seeds", type=int, default=3, help="training seeds per run (default: 3)")
    parser.add_argument("--shares", type=float, nargs="+", default=[0.0, 0.25, 0.5, 0.75], help="UMI shares swept (default: 0 0.25 0.5 0.75)")
    parser.add_argument("--dagger-budget", type=int, default=24, help="DAgger corrections per policy (0: no DAgger runs)")
    parser.add_argument("--dagger-rounds", type=int, default=1,
                        help="DAgger rounds, each collecting the budget anew and post-training on every correction so far "
                             "(default: 1)")
    parser.add_argument("--dagger-from", type=float, default=0.5,
                        help="the UMI share whose policies DAgger post-trains, one of --shares (default: 0.5, the "
                             "co-trained policy, as XR-2 post-trains its own; 0: robot only, the default until the "
                             "thirteenth run)")
    parser.add_argument("--dagger-chained", action="store_true",
                        help="DAgger as a deployed robot runs the task: the budget rule reads, the operator takes over in, "
                             "and the policies are judged on whole items chained, each sub-task from where the last left "
                             "the robot (default: each sub-task from the demonstration's state at its start)")
    parser.add_argument("--post-steps", type=int, default=500, help="DAgger post-training steps a round (default: 500)")
    parser.add_argument("--post-lr", type=float, default=1e-3, help="DAgger post-training learning rate (default: 1e-3)")
    parser.add_argument("--robot-rollouts", type=int, default=8, help="robot demonstrations in the cell's slice (default: 8)")
    parser.add_argument("--umi-sessions", type=int, default=16,
                        help="UMI sessions across the family (default: 16, twice the robot rollouts, as XR-2 has about "
                             "twice the hours; chosen on validation over 8)")
    parser.add_argument("--steps", type=int, default=3000, help="training steps per run (default: 3000, chosen on validation)")
    parser.add_argument("--batch", type=int, default=32, help="samples per step (default: 32)")
    parser.add_argument("--lr", type=float, default=3e-3, help="peak learning rate, cosine (default: 3e-3)")
    parser.add_argument("--preset", choices=tuple(PRESETS), default="tiny", help="model preset (default: tiny)")
    parser.add_argument("--image-size", type=int, default=64,
                        help="camera images, pixels a side (default: 64; with --state-noise 0.1 the default since the "
                             "thirteenth run, docs/cotrain_experiment.md)")
    parser.add_argument("--keypoints", type=int, default=0,
                        help="spatial-softmax keypoints a camera, as tokens beside the patches (default: 0, none)")
    parser.add_argument("--cameras", nargs="+", choices=CAMERA_SLOTS, default=list(CAMERA_SLOTS),
                        help="the camera slots the policies are trained on and read, of those a dataset has (UMI: the "
                             f"wrists) (default: {' '.join(CAMERA_SLOTS)})")
    parser.add_argument("--chunk", type=int, default=16, help="actions per chunk (default: 16)")
    parser.add_argument("--normalisation", choices=("per-source", "pooled"), default="pooled",
                        help="statistics pooled over robot and UMI (chosen on validation: docs/cotrain_experiment.md), or "
                             "per source, UMI its own (default: pooled)")
    parser.add_argument("--actions", choices=ACTION_KINDS, default="absolute",
                        help="joint targets absolute (chosen on validation: docs/cotrain_experiment.md), or delta: "
                             "relative to the state's joint positions, grippers absolute (default: absolute)")
    parser.add_argument("--source-token", action="store_true",
                        help="give the model which source a sample comes from, robot or UMI, beside the embodiment "
                             "token; the policies are served as the robot")
    parser.add_argument("--umi-share-decay", type=float, default=0.0,
                        help="over this last fraction of the steps the UMI share falls linearly to 0: co-train, then end "
                             "on the robot's own data at the same compute (default: 0, a constant share)")
    parser.add_argument("--state-noise", type=float, default=0.1,
                        help="std of Gaussian noise on the training samples' normalised state, the base runs only "
                             "(default: 0.1; 0: none)")
    parser.add_argument("--state-blocks", nargs="+", default=list(SEEN_STATE),
                        help=f"the state blocks the policies see, or 'all' (default: {' '.join(SEEN_STATE)})")
    parser.add_argument("--latency-ms", type=float, default=100.0,
                        help="each inference's simulated time in the closed loop and the operator's rollouts: the runtime "
                             "commits the actions it spans as the chunk's prefix (default: 100, a 10 Hz round; chosen "
                             "on validation over 0)")
    parser.add_argument("--device", choices=DEVICES, default="cpu", help="cpu, cuda, or auto (default: cpu)")
    parser.add_argument("--threads", type=int, default=None, help="torch CPU threads per run (default: the cores / workers)")
    parser.add_argument("--workers", type=int, default=2, help="runs at a time, each in its own process (default: 2)")
    parser.add_argument("--keep", type=Path, help="keep data, checkpoints and results here (reused when already there; "
                                                  "a folder made with other training settings is refused)")
    parser.add_argument("--validation-only", action="store_true",
                        help="train the share runs and judge them on the validation sets alone (how settings are chosen: "
                             "no test set is touched, no DAgger)")
    args = parser.parse_args()
    args.cameras = [slot for slot in CAMERA_SLOTS if slot in args.cameras]  # one order: a kept folder's settings compare
    if args.latency_ms < 0:
        parser.error(f"--latency-ms must be 0 or more (got {args.latency_ms:g})")
    if args.state_noise < 0:
        parser.error(f"--state-noise must be 0 or more (got {args.state_noise:g})")
    if not 0 <= args.umi_share_decay <= 1:
        parser.error(f"--umi-share-decay must lie in [0, 1] (got {args.umi_share_decay:g})")
    try:  # the model's sizes (--image-size, --keypoints, --chunk) checked before any data is made
        model_config_from(args.preset, model_overrides(args))
    except ValueError as e:
        parser.error(str(e))
    if args.dagger_budget and not args.validation_only and args.dagger_from not in args.shares:  # no DAgger runs then
        parser.error(f"--dagger-from {args.dagger_from:g} is not among --shares ({' '.join(f'{x:g}' for x in args.shares)})")
    if args.dagger_rounds < 1:
        parser.error(f"--dagger-rounds must be 1 or more (got {args.dagger_rounds}); --dagger-budget 0 skips DAgger")
    try:  # resolved now: the CPU thread split below needs it, and a missing GPU is said before any data is made
        args.device = resolved_device(args.device)
    except ValueError as e:
        parser.error(str(e))
    header("co-training for coverage: robot demos in a narrow slice, UMI sessions across the task family")
    start = time.perf_counter()
    tmp = tempfile.TemporaryDirectory()
    root = args.keep or Path(tmp.name)
    root.mkdir(parents=True, exist_ok=True)
    from_nothing = not any(root.iterdir())  # else data or runs may be reused (kept, or copied in): no figure for the hour
    check_kept(root, args)
    make_data(root, args)
    loops = {name: closed_loop_config(name, args.image_size, args.latency_ms / 1000) for name in SETS}
    with worker_pool(args.workers) as pool:  # the sets' demonstrations retargeted, a set a worker
        refs = dict(zip(loops, pool.map(station_references, loops.values())))
    print(f"data ready in {time.perf_counter() - start:.0f} s; {args.preset} preset at {args.image_size} px, chunk "
          f"{args.chunk}, {args.steps} steps x {args.batch}, lr {args.lr}, {args.actions} actions, state {' '.join(args.state_blocks)}, "
          f"normalisation {args.normalisation}{', source token' if args.source_token else ''}"
          f"{f', {args.keypoints} keypoints a camera' if args.keypoints else ''}"
          f"{', cameras ' + ' '.join(args.cameras) if args.cameras != list(CAMERA_SLOTS) else ''}"
          f"{f', state noise {args.state_noise:g}' if args.state_noise else ''}"
          f"{f', UMI share falling to 0 over the last {args.umi_share_decay:g}' if args.umi_share_decay else ''}, "
          f"device {args.device}", flush=True)
    if args.threads is None and args.workers > 1 and args.device == "cpu":
        args.threads = max(1, (os.cpu_count() or 1) // args.workers)
    robot = {"path": str(root / "robot"), "source": "robot"}
    umi = {"path": str(root / "umi"), "source": "umi"}
    common = {"root": root, "args": args, "refs": refs, "loops": loops}
    pooled_name = "-pooled" if args.normalisation == "pooled" else ""
    jobs = [{**common, "share": share, "seed": seed, "name": f"umi{share:g}{pooled_name if share else ''}-seed{seed}",
             "mixture": {"umi_share": share, "umi_share_decay": args.umi_share_decay},
             "datasets": [robot, umi] if share > 0 else [robot],
             # validation: what DAgger's budget rule reads (the policies it post-trains)
             "sets": ("inside", "outside", "outside-more", "inside-more") + (("validation",) if share == args.dagger_from else ())}
            for share in args.shares for seed in range(args.seeds)]
    if args.validation_only:
        validation_runs([{**job, "sets": ("validation", "validation-outside")} for job in jobs], root, args)
        print(f"total {time.perf_counter() - start:.0f} s")
        return
    done = run_all(jobs, args, lambda j, r: f"UMI share {j['share']:g}, seed {j['seed']}: outside "
                                            f"{r['outside']['success']:.2f} (12 more items {r['outside-more']['success']:.2f}), "
                                            f"inside {r['inside']['success']:.2f} ({r['inside-more']['success']:.2f})")
    results: dict = {"shares": {}, "settings": {k: str(v) if isinstance(v, Path) else v for k, v in vars(args).items()}}
    for job, result in zip(jobs, done):
        results["shares"].setdefault(f"{job['share']:g}", []).append(result)
    print("\n| UMI share | closed-loop success outside the slice | inside (control) | action error outside, rad "
          "(holding still) | inside (holding still) |")
    print("|---|---|---|---|---|")
    for share, runs in results["shares"].items():
        cells = [spread([r[n]["success"] for r in runs]) for n in ("outside", "inside")]
        errors = [f"{spread([r[n]['error']['policy'] for r in runs], 3)} ({runs[0][n]['error']['hold_still']:.3f})"
                  for n in ("outside", "inside")]
        print(f"| {share} | {cells[0]} | {cells[1]} | {errors[0]} | {errors[1]} |")
    more = SETS["outside-more"][1]
    print(f"\n| UMI share | success outside the slice, {more} more items | all {SETS['outside'][1] + more} | inside, "
          f"{more} more items | all {SETS['inside'][1] + more} |")
    print("|---|---|---|---|---|")
    for share, runs in results["shares"].items():
        cells = [spread(v) for n in ("outside", "inside") for v in
                 ([r[f"{n}-more"]["success"] for r in runs], [pooled(r, (n, f"{n}-more")) for r in runs])]
        print(f"| {share} | {' | '.join(cells)} |")
    print(f"\n| UMI share | success per sub-task outside the slice ({', '.join(SUBTASKS)}) | outside, {more} more items "
          f"| inside | inside, {more} more items |")
    print("|---|---|---|---|---|")
    for share, runs in results["shares"].items():
        per = [" / ".join(f"{np.mean([r[n]['per_subtask'].get(s, 0.0) for r in runs]):.2f}" for s in SUBTASKS)
               for n in ("outside", "outside-more", "inside", "inside-more")]
        print(f"| {share} | {' | '.join(per)} |")
    print("\n| UMI share | reach outside the slice: closest approach, mm | inside | every sub-task outside | inside |")
    print("|---|---|---|---|---|")
    for share, runs in results["shares"].items():
        cells = [spread([r[n]["closest_mm_per_subtask"]["reach"] for r in runs], 0) for n in ("outside", "inside")]
        cells += [spread([r[n]["closest_mm"] for r in runs], 0) for n in ("outside", "inside")]
        print(f"| {share} | {' | '.join(cells)} |")
    if args.dagger_budget:
        results["dagger"] = dagger_runs(robot, results["shares"][f"{args.dagger_from:g}"], common, args)
    results["seconds"], results["from_nothing"] = time.perf_counter() - start, from_nothing
    (root / "results.json").write_text(json.dumps(results, indent=1))
    plot(results, root / "cotrain_experiment.png")
    print_verdicts(results)
    print(f"\nwritten: {root / 'results.json'}, {root / 'cotrain_experiment.png'}; total {results['seconds']:.0f} s")
    tmp.cleanup()


# what a run's training depends on besides its share and seed: a kept folder's runs are reused by name
# latency_ms too: the operator's takeovers, so the DAgger runs' corrections, depend on it
TRAINING_SETTINGS = ("actions", "steps", "batch", "lr", "preset", "image_size", "chunk", "normalisation", "state_blocks",
                     "robot_rollouts", "umi_sessions", "post_steps", "post_lr", "device", "latency_ms", "source_token",
                     "umi_share_decay", "keypoints", "cameras", "state_noise")
# what a folder kept before a setting existed was run with
UNRECORDED = {"latency_ms": 0.0, "actions": "delta", "source_token": False, "umi_share_decay": 0.0, "keypoints": 0,
              "cameras": list(CAMERA_SLOTS), "state_noise": 0.0}


def check_kept(root: Path, args) -> None:
    """Refuse a kept folder whose runs were trained with other settings (they would be reused as these)."""
    path = root / "bench_cotrain_settings.json"
    mine = json.loads(json.dumps({k: getattr(args, k) for k in TRAINING_SETTINGS}))
    if path.exists():
        theirs = {**UNRECORDED, **json.loads(path.read_text())}
        other = [f"{k} {theirs.get(k)} (now {v})" for k, v in mine.items() if theirs.get(k) != v]
        if other:
            raise SystemExit(f"{root} holds runs trained with other settings: {', '.join(other)}; give another --keep folder")
    elif (root / "runs").exists():
        raise SystemExit(f"{root} holds runs whose training settings were not recorded; give another --keep folder")
    elif any(root.iterdir()) and not (root / "robot").exists():
        raise SystemExit(f"{root} is not empty and was not written by bench_cotrain; give an empty or new --keep folder")
    else:
        path.write_text(json.dumps(mine, indent=1))


def validation_runs(jobs: list[dict], root: Path, args) -> None:
    """The share runs judged on the validation sets alone: success inside and outside, per sub-task."""
    done = run_all(jobs, args, lambda j, r: f"UMI share {j['share']:g}, seed {j['seed']}: validation inside "
                                            f"{r['validation']['success']:.2f}, outside {r['validation-outside']['success']:.2f}")
    shares: dict = {}
    for job, result in zip(jobs, done):
        shares.setdefault(f"{job['share']:g}", []).append(result)
    n_in, n_out = SETS["validation"][1], SETS["validation-outside"][1]
    print(f"\n{args.steps} steps x {args.batch}, lr {args.lr}, {args.preset} at {args.image_size} px")
    print(f"| UMI share | validation success inside ({n_in} items) | outside ({n_out}) | per sub-task inside ({', '.join(SUBTASKS)}) |")
    print("|---|---|---|---|")
    for share, runs in shares.items():
        per = " / ".join(f"{np.mean([r['validation']['per_subtask'].get(s, 0.0) for r in runs]):.2f}" for s in SUBTASKS)
        print(f"| {share} | {spread([r['validation']['success'] for r in runs])} | "
              f"{spread([r['validation-outside']['success'] for r in runs])} | {per} |")
    (root / "results-validation.json").write_text(json.dumps({"shares": shares, "settings": {
        k: str(v) if isinstance(v, Path) else v for k, v in vars(args).items()}}, indent=1))


def _collect(job: dict) -> list[dict]:
    """One policy's takeovers on the collection demonstrations (in a worker process)."""
    from umi2robot.interventions import collect_takeovers

    policy = Policy.load(job["checkpoint"])
    return [dataclasses.asdict(t) for t in collect_takeovers(policy, job["loop"], job["counts"], refs=job["refs"], cameras_for=scene_cameras)]


def collect_round(policies: dict, counts: dict, number: int, common: dict, args) -> dict:
    """Round `number`'s takeovers of each policy (`policies`: key -> checkpoint; `counts`: key -> per
    sub-task): a checkpoint that several keys share (the first round's base policy, which every
    split starts from) is rolled out once, for the most either split asks of a sub-task. Chained,
    each key is rolled out on its own: which sub-tasks the operator takes over on a demonstration
    changes where the policy starts the others."""
    group = {key: (key, checkpoint) if args.dagger_chained else checkpoint for key, checkpoint in policies.items()}
    union: dict = {}
    for key in policies:
        mine = union.setdefault(group[key], {})
        for i, s in enumerate(SUBTASKS):
            mine[s] = max(mine.get(s, 0), int(counts[key][i]))
    union = {g: {s: n for s, n in u.items() if n} for g, u in union.items()}
    checkpoint_of = {group[key]: checkpoint for key, checkpoint in policies.items()}
    need = max(max(u.values(), default=0) for u in union.values())
    # fresh collection demonstrations each round (a deployment meets new scenes), the first round's the collection set
    loop = closed_loop_config("collection", args.image_size, args.latency_ms / 1000, max(need, SETS["collection"][1]),
                              seed=SETS["collection"][0] + 100 * (number - 1))
    collection = (common["refs"]["collection"] if number == 1 and need <= SETS["collection"][1]
                  else references(loop, station_retargeter()))
    loop = dataclasses.replace(loop, chained=args.dagger_chained)
    with worker_pool(args.workers, args.threads) as pool:
        collected = dict(zip(union, pool.map(_collect, [{"checkpoint": checkpoint_of[g], "loop": loop, "refs": collection,
                                                         "counts": u} for g, u in union.items()])))
    return {key: collected[group[key]] for key in policies}


def dagger_runs(robot: dict, base: list[dict], common: dict, args) -> dict:
    """XR-2's DAgger stage on `base`, the share runs at `args.dagger_from` (0: robot only), for
    `args.dagger_rounds` rounds: each round every policy is rolled out on fresh
    collection demonstrations, an operator takes over where it strays (`umi2robot.interventions`), and it
    is post-trained from where it stands on its demos and every correction so far (dataset aggregation),
    1:1 by trajectory count. The round's budget is split by XR-2's rule from that policy's per-sub-task
    validation success (mean over seeds; ties: the earlier sub-task is the weaker), against the same
    budget split uniformly, and against post-training on the demos alone for the same steps (equal
    compute). Judged each round inside the slice and on the weakest sub-task (the base policies' on
    validation) over 12 more items. `args.dagger_chained`: validation, the takeovers and the judging
    all on whole items chained (`ClosedLoopConfig.chained`), the weakest sub-task's success read
    within them."""
    root = common["root"]
    before = "robot only" if args.dagger_from == 0 else f"UMI share {args.dagger_from:g}"
    # a base other than robot only, or chained, in the names, so no kept run is taken for another's
    prefix = ("" if args.dagger_from == 0 else f"from{args.dagger_from:g}-") + ("chained-" if args.dagger_chained else "")

    def validation_success(runs: list[dict]) -> list[float]:
        return [float(np.mean([r["validation"]["per_subtask"].get(s, 0.0) for r in runs])) for s in SUBTASKS]

    seeds = range(len(base))
    refs = common["refs"]
    if args.dagger_chained:  # the base policies judged chained: what the rule reads, and every rule's round 0
        common = {**common, "loops": {n: dataclasses.replace(loop, chained=True) for n, loop in common["loops"].items()}}
        judged = ("weakest", "validation", "inside")
        done = run_all([{**common, "rule": before, "seed": seed, "checkpoint": run["checkpoint"], "sets": judged}
                        for seed, run in enumerate(base)], args,
                       lambda j, r: f"{before}, seed {j['seed']}, chained: whole items done on the {len(refs['weakest'])} "
                                    f"more {r['weakest']['all_subtasks']:.2f}, validation {r['validation']['all_subtasks']:.2f}")
        base = [{**run, **{name: r[name] for name in judged}} for run, r in zip(base, done)]
    success = validation_success(base)
    weakest = SUBTASKS[int(np.argmin(success))]

    def on_weakest(result: dict) -> dict:
        """Chained, the weakest sub-task's success within the whole items (what the target reads), and
        the whole items done beside it."""
        if not args.dagger_chained:
            return result
        whole = result["weakest"]
        return {**result, "weakest": {**whole, "success": whole["per_subtask"].get(weakest, 0.0),
                                      "attempts": len(refs["weakest"]), "whole_items": whole["all_subtasks"]}}

    out = {"from_share": args.dagger_from, "budget": args.dagger_budget, "rounds": args.dagger_rounds,
           "chained": args.dagger_chained, "validation_success": dict(zip(SUBTASKS, success)),
           "weakest": weakest, "post_steps": args.post_steps, "post_lr": args.post_lr}
    if not args.dagger_chained:
        refs = {**refs, "weakest": [dataclasses.replace(r, subtasks=[x for x in r.subtasks if x[2] == weakest])
                                    for r in refs["weakest"]]}
        # the base policies themselves on the extra items: every rule's round 0
        done = run_all([{**common, "refs": refs, "rule": before, "seed": seed, "checkpoint": run["checkpoint"],
                         "sets": ("weakest",)} for seed, run in enumerate(base)], args,
                       lambda j, r: f"{before}, seed {j['seed']}: {weakest} on the {len(refs['weakest'])} more items "
                                    f"{r['weakest']['success']:.2f}")
        base = [{**run, "weakest": r["weakest"]} for run, r in zip(base, done)]
    common = {**common, "refs": refs}
    splits = {"budget rule": lambda s: allocate_trajectories(dagger_allocation(s), args.dagger_budget),
              "uniform": lambda s: allocate_trajectories(np.full(len(SUBTASKS), 1 / len(SUBTASKS)), args.dagger_budget)}
    out["before"] = {"name": before, "counts": [0] * len(SUBTASKS), "runs": [on_weakest(run) for run in base]}
    current = {(rule, seed): base[seed]["checkpoint"] for rule in (*splits, "demos only") for seed in seeds}
    read = {rule: success for rule in splits}  # the validation success each rule's next split reads
    corrections = {(rule, seed): [] for rule in splits for seed in seeds}
    history = {rule: [] for rule in splits}  # each round's counts: in the names, so no kept run is taken for another
    for number in range(1, args.dagger_rounds + 1):
        t0 = time.perf_counter()
        counts = {rule: [int(c) for c in split(read[rule])] for rule, split in splits.items()}
        keys = {(rule, seed): counts[rule] for rule in splits for seed in seeds}
        collected = collect_round({key: current[key] for key in keys}, keys, number, common, args)
        out.setdefault("takeovers", []).append({f"{rule}, seed {seed}": t for (rule, seed), t in collected.items()})
        print(f"\nround {number}: takeovers collected in {time.perf_counter() - t0:.0f} s; per sub-task, over the policies, the "
              "shares where the policy strayed 5 cm off the demonstration's path / stalled short of its end / did it (taken over "
              "where furthest off), the median frame reached and distance off the path")
        everything = [t for seed_takeovers in collected.values() for t in seed_takeovers]
        for s in SUBTASKS:
            mine = [t for t in everything if t["subtask"] == s]
            if mine:
                shares = " / ".join(f"{np.mean([t['reason'] == r for t in mine]):.2f}" for r in REASONS)
                print(f"  {s}: {shares}, frame {np.median([t['frame'] for t in mine]):.0f}, "
                      f"{np.median([t['stray_mm'] for t in mine]):.0f} mm, base moved {max(t['base_stray_mm'] for t in mine):.0f} mm at most")
        demo_sets, folders = [], {}
        for rule in splits:
            history[rule].append(counts[rule])
            tag = "_".join("-".join(map(str, c)) for c in history[rule])
            for seed in seeds:
                takeovers = collected[rule, seed]
                corrections[rule, seed] += [t for i, s in enumerate(SUBTASKS)
                                            for t in [t for t in takeovers if t["subtask"] == s][:counts[rule][i]]]
                folders[rule, seed] = root / f"dagger-{prefix}{rule.replace(' ', '-')}-{tag}-seed{seed}"
                demo_sets.append((folders[rule, seed], demo_config(3, 0, ROBOT_SLICE, args.image_size, takeovers=tuple(
                    Takeover(**t).as_tuple() for t in corrections[rule, seed]))))
        write_demo_sets(demo_sets, args.workers)
        last = number == args.dagger_rounds
        post = {"steps": args.post_steps, "lr": args.post_lr}
        jobs = [{**common, "rule": rule, "seed": seed, "name": f"post-{folders[rule, seed].name}", "mixture": {},
                 "datasets": [robot, {"path": str(folders[rule, seed]), "source": "dagger"}],
                 # the rule's next split reads its policies' validation success
                 "sets": ("inside", "weakest") + (() if last or rule != "budget rule" else ("validation",)),
                 "post": {**post, "init_from": current[rule, seed]}} for rule in splits for seed in seeds]
        jobs += [{**common, "rule": "demos only", "seed": seed, "name": f"post-{prefix}demos-only-r{number}-seed{seed}", "mixture": {},
                  "datasets": [robot], "sets": ("inside", "weakest"), "post": {**post, "init_from": current["demos only", seed]}}
                 for seed in seeds]
        done = run_all(jobs, args, lambda j, r: f"round {number}, {j['rule']}, seed {j['seed']}: {weakest} on the "
                                                f"{len(refs['weakest'])} more items {on_weakest(r)['weakest']['success']:.2f}, "
                                                f"inside {r['inside']['success']:.2f}"
                                                + (f", whole items done {r['weakest']['all_subtasks']:.2f}" if args.dagger_chained else ""))
        for job, result in zip(jobs, done):
            result = on_weakest(result)
            current[job["rule"], job["seed"]] = result["checkpoint"]
            rounds = out.setdefault(job["rule"], {"rounds": []})["rounds"]
            if len(rounds) < number:
                rounds.append({"counts": counts.get(job["rule"], [0] * len(SUBTASKS)), "runs": []})
            rounds[-1]["runs"].append(result)
        if not last:
            read["budget rule"] = validation_success(out["budget rule"]["rounds"][-1]["runs"])
    for rule in (*splits, "demos only"):  # the last round's policies, and every correction a policy was given
        out[rule]["runs"] = out[rule]["rounds"][-1]["runs"]
        out[rule]["counts"] = [int(sum(r["counts"][i] for r in out[rule]["rounds"])) for i in range(len(SUBTASKS))]
    print(f"\nDAgger{', chained' if args.dagger_chained else ''}: {args.dagger_rounds} round(s) of {args.dagger_budget} "
          f"corrections per policy, post-training {args.post_steps} steps at lr {args.post_lr} a round; validation success "
          f"of the {before} policies per sub-task: " + ", ".join(f"{s} {v:.2f}" for s, v in zip(SUBTASKS, success)))
    more = len(refs["weakest"])
    chained = args.dagger_chained
    print(f"| round | post-training | corrections this round ({', '.join(SUBTASKS)}) | {weakest} (weakest), inside | "
          f"{weakest}, {more} more items (successes) | all sub-tasks inside |" + (" whole items done, the more items |" if chained else ""))
    print("|---|---|---|---|---|---|" + ("---|" if chained else ""))
    for number, rule, entry in [(0, before, out["before"])] + [
            (k + 1, rule, out[rule]["rounds"][k]) for k in range(args.dagger_rounds) for rule in ("demos only", *splits)]:
        runs = entry["runs"]
        wins = sum(round(r["weakest"]["success"] * more) for r in runs)
        print(f"| {number} | {rule} | {entry['counts']} | {spread([r['inside']['per_subtask'].get(weakest, 0.0) for r in runs])} | "
              f"{spread([r['weakest']['success'] for r in runs])} ({wins} of {more * len(runs)}) | "
              f"{spread([r['inside']['success'] for r in runs])} |"
              + (f" {sum(round(r['weakest']['whole_items'] * more) for r in runs)} of {more * len(runs)} |" if chained else ""))
    return out


if __name__ == "__main__":
    main()
