"""Synthetic session rendering speed (issue: synthetic sessions; target ≥ 20 frames/s per core at 960x960).

    python benchmarks/bench_synth.py            # render-only frames/s on one core, median of 3 runs
    python benchmarks/bench_synth.py --full 60  # plus a whole 60 s bimanual session on 2 processes
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path

from common import header

from umi2robot.synth.generate import CameraRenderer, SynthConfig, synthesize


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--resolution", type=int, default=960)
    parser.add_argument("--frames", type=int, default=90)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--full", type=float, default=0.0, help="also synthesize a whole session of this many seconds")
    args = parser.parse_args()
    header("synthetic rendering")
    rates = {}
    for preset in ("default", "fast"):
        config = SynthConfig(seed=0, seconds=args.frames / 29.97 + 0.1, resolution=args.resolution, preset=preset)
        camera = CameraRenderer(config, "left")  # sets OpenCV to one thread: a per-core figure
        runs = []
        for _ in range(args.repeats):
            start = time.perf_counter()
            for k in range(args.frames):
                camera.frame(k)
            runs.append(args.frames / (time.perf_counter() - start))
        rates[preset] = statistics.median(runs)
        verdict = f"target 20: {'PASS' if rates[preset] >= 20 else 'MISS'}" if preset == "default" else \
            "4 sub-frames per frame for motion blur; no target"
        print(f"{preset:8s} {args.resolution}x{args.resolution}: {rates[preset]:6.1f} frames/s per core "
              f"(median of {args.repeats} x {args.frames} frames; {verdict})")
    if args.full:
        with tempfile.TemporaryDirectory() as tmp:
            start = time.perf_counter()
            synthesize(Path(tmp) / "s", SynthConfig(seed=0, seconds=args.full, resolution=args.resolution), workers=2)
            elapsed = time.perf_counter() - start
        print(f"whole {args.full:g} s bimanual session (2 cameras, render + H.264, 2 processes): {elapsed:.1f} s")


if __name__ == "__main__":
    main()
