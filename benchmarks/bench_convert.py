"""End-to-end conversion speed (issue: batch conversion): 60 s bimanual 960x960 sessions → LeRobot.

    python benchmarks/bench_convert.py                    # slam path, 1 session, then 2 with --workers 2
    python benchmarks/bench_convert.py --seconds 20 --ground-truth-only
    python benchmarks/bench_convert.py --slam-only --work /tmp/sessions     # reuse rendered sessions
    python benchmarks/bench_convert.py --slam-only --single --codec h264 --dataset-resolution 256

Prints the time per stage of one session (target: ≤ 180 s end to end), and the time of two
sessions with --workers 2 against twice one session measured in the same run (target: clearly < 2x).
The same is measured with --from-ground-truth (retarget + write only) so that slam's share shows.
It also times the dataset's video encode alone (both cameras of one session decoded, resized if
asked, and encoded with the dataset's settings): slam + that encode is the work a conversion
cannot avoid, so it shows how far the target is reachable on this machine.
"""

from __future__ import annotations

import argparse
import shutil
import tempfile
import time
from pathlib import Path

from common import cached_session, header

from umi2robot.convert.batch import convert_batch
from umi2robot.pipeline import PipelineConfig, VideoSettings
from umi2robot.session import load_session
from umi2robot.synth.generate import SynthConfig
from umi2robot.video import VideoWriter, read_frames


def timed(sessions, out: Path, options: PipelineConfig, workers: int) -> tuple[float, list[dict]]:
    shutil.rmtree(out, ignore_errors=True)
    shutil.rmtree(out.with_name(out.name + ".work"), ignore_errors=True)
    start = time.perf_counter()
    result = convert_batch(sessions, out, options, workers=workers)
    elapsed = time.perf_counter() - start
    if result.failed:
        raise SystemExit(f"conversion failed: {result.failed}")
    return elapsed, result.converted


def encode_alone(session: Path, out: Path, codec: str, resolution: int) -> float:
    """Seconds to decode both cameras' videos and encode them as the dataset does, one after the other."""
    import cv2

    out.mkdir(parents=True, exist_ok=True)
    start = time.perf_counter()
    for side, stream in load_session(session).cameras.items():
        with VideoWriter.for_dataset(out / f"{side}.mp4", 30, codec) as writer:
            for frame in read_frames(stream.video):
                if resolution and frame.shape[:2] != (resolution, resolution):
                    frame = cv2.resize(frame, (resolution, resolution), interpolation=cv2.INTER_AREA)
                writer.write(frame)
    return time.perf_counter() - start


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seconds", type=float, default=60.0)
    parser.add_argument("--resolution", type=int, default=960)
    parser.add_argument("--ground-truth-only", action="store_true", help="skip the slam path")
    parser.add_argument("--slam-only", action="store_true", help="skip the ground-truth path")
    parser.add_argument("--work", type=Path, help="keep the synthetic sessions here and reuse them on the next run")
    parser.add_argument("--dataset-resolution", type=int, default=0, help="the dataset's videos (0: keep the session's)")
    parser.add_argument("--codec", choices=("av1", "h264"), default="av1", help="the dataset's videos")
    parser.add_argument("--single", action="store_true", help="one session only (skip the --workers 2 pair)")
    args = parser.parse_args()
    header(f"convert: UMI sessions → LeRobot v3.0 ({args.codec} videos at "
           f"{args.dataset_resolution or args.resolution} px)")
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        t0 = time.perf_counter()
        sessions = []
        for seed in ((0,) if args.single else (0, 1)):
            sessions.append(cached_session(args.work or tmp, f"seed{seed}_{args.seconds:g}s_{args.resolution}",
                                           SynthConfig(seed=seed, seconds=args.seconds, resolution=args.resolution)))
        print(f"synthesized {len(sessions)} sessions of {args.seconds:g} s at {args.resolution} px in {time.perf_counter() - t0:.0f} s")
        encode = encode_alone(sessions[0], tmp / "encode", args.codec, args.dataset_resolution)
        print(f"encode alone (both videos of one session, {args.codec}, g=2): {encode:.1f} s")
        modes = ([] if args.slam_only else [("ground truth", True)]) + ([] if args.ground_truth_only else [("slam", False)])
        print("| trajectory | one session (s) | stages of one session (s) | two, --workers 2 (s) | ratio to 2x one | target |")
        print("|---|---|---|---|---|---|")
        for label, gt in modes:
            options = PipelineConfig(trajectory="ground_truth" if gt else "slam",
                                     video=VideoSettings(resolution=args.dataset_resolution, codec=args.codec))
            one, converted = timed(sessions[:1], tmp / "one", options, workers=1)
            two = float("nan") if args.single else timed(sessions, tmp / "two", options, workers=2)[0]
            stages = ", ".join(f"{k} {v:.1f}" for k, v in converted[0]["timing_s"].items())
            target = "≤ 180 s: " + ("PASS" if one <= 180 else "MISS") if not gt else "-"
            print(f"| {label} | {one:.1f} | {stages} | {two:.1f} | {two / (2 * one):.2f} | {target} |", flush=True)
            if not gt:
                slam = converted[0]["timing_s"]["slam"]
                print(f"slam {slam:.1f} s + encode alone {encode:.1f} s = {slam + encode:.1f} s of work that cannot be "
                      f"skipped; the conversion took {one / (slam + encode):.2f}x that")


if __name__ == "__main__":
    main()
