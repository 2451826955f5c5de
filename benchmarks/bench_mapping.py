"""What a session's mapping video adds to slam: the same synthetic session with and without its
8 s mapping video (the first camera's slow sweep of the same scene), against ground truth.

    python benchmarks/bench_mapping.py                                   # default + tag_occluded, 3 seeds, 480 px 10 s
    python benchmarks/bench_mapping.py --presets tag_occluded --seeds 0 --resolution 320

Prints per run and the medians, worst hand: absolute TCP, SE(3)-aligned and rotation error, and
slam's time (the mapping video is one more video to observe and map).
"""

from __future__ import annotations

import argparse
import statistics
from pathlib import Path

from common import cached_session, header, without_mapping

from slam.evaluate import evaluate
from slam.pipeline import run_slam
from umi2robot.synth.generate import SynthConfig

KEYS = ("ate_abs_rmse_mm", "ate_se3_rmse_mm", "rotation_rmse_deg")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--presets", nargs="+", default=["default", "tag_occluded"])
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--seconds", type=float, default=10.0)
    parser.add_argument("--resolution", type=int, default=480)
    parser.add_argument("--mapping", type=float, default=8.0)
    parser.add_argument("--work", type=Path, default=Path("/tmp/umi2robot-sessions"))
    args = parser.parse_args()
    header("slam with and without the session's mapping video")
    for preset in args.presets:
        rows = []
        for seed in args.seeds:
            tag = f"{preset}-{args.seconds:g}s-{args.resolution}-map{args.mapping:g}-seed{seed}"
            session = cached_session(args.work, f"mapping-{tag}", SynthConfig(
                seed=seed, seconds=args.seconds, resolution=args.resolution, preset=preset, mapping_seconds=args.mapping))
            results = {}
            for name, folder in (("with", session), ("without", without_mapping(session, args.work / f"nomap-{tag}"))):
                out = args.work / f"slam-mapping-{name}-{tag}"
                report = run_slam(folder, out, overwrite=True).report
                worst = {k: max(g[k] for g in evaluate(folder, out)["grippers"].values()) for k in KEYS}
                results[name] = {**worst, "slam_s": report["seconds"],
                                 "joined": (report.get("mapping_video") or {}).get("used")}
            rows.append(results)
            print(f"{preset} seed {seed}: " + "; ".join(
                f"{name} " + ", ".join(f"{k} {r[k]:.3f}" for k in (*KEYS, "slam_s")) for name, r in results.items())
                + f"; mapping video joined the map: {results['with']['joined']}", flush=True)
        print(f"{preset} medians over seeds {args.seeds} ({args.seconds:g} s, {args.resolution} px, "
              f"{args.mapping:g} s mapping video): " + ", ".join(
                  f"{k} {statistics.median(r['with'][k] for r in rows):.3f} with vs "
                  f"{statistics.median(r['without'][k] for r in rows):.3f} without" for k in (*KEYS, "slam_s")))


if __name__ == "__main__":
    main()
