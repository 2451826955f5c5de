"""Real UMI recordings in (issue: GoPro files → sessions): synth --gopro → import-umi → slam against
ground truth, next to slam on the native synthetic session of the same seed (the baseline: the
same 59.94 fps 4:3 frames, never through GoPro files), on the imported session without its mapping
video (what the map adds), and on the native session at half the frame rate (what decoding every
59.94 fps frame costs); and the time the import takes.

    python benchmarks/bench_import.py --work /tmp/umi2robot-sessions          # 3 seeds x 60 s, 1280x960, 8 s mapping video
    python benchmarks/bench_import.py --seeds 0 --seconds 15 --resolution 480
    python benchmarks/bench_import.py --pair-2k7        # only the import of a 60 s 2.7K 59.94 fps camera pair

Targets: the native accuracy targets through the import (absolute TCP ≤ 3 mm, SE(3) ≤ 2 mm,
rotation ≤ 0.3°, aperture ≤ 0.5 mm), and the import of a 60 s camera pair ≤ 10 s on 2 cores.
"""

from __future__ import annotations

import argparse
import shutil
import statistics
import subprocess
import sys
import time
from pathlib import Path

from common import header, without_mapping

from slam.evaluate import evaluate
from slam.pipeline import run_slam
from umi2robot.synth.generate import SynthConfig
from umi2robot.synth.gopro_folder import synthesize_gopro

KEYS = ("ate_abs_rmse_mm", "ate_se3_rmse_mm", "rotation_rmse_deg", "aperture_rmse_mm")


def cached(path: Path, make) -> Path:
    done = path.with_suffix(".done")
    if not done.exists():
        make(path)
        done.touch()
    return path


def worst(result: dict) -> dict:
    return {k: max(g[k] for g in result["grippers"].values()) for k in KEYS}


def time_2k7_import(work: Path, seconds: float = 60.0, repeats: int = 3) -> None:
    """A 2704x2028 59.94 fps camera pair (plain frames: the import decodes none) with GPMF IMU, UMI's
    own calibration files and a cameras.yaml, imported `repeats` times."""
    from datetime import datetime, timezone
    from fractions import Fraction

    import numpy as np
    import yaml

    from umi2robot.synth.gopro_files import write_gopro_mp4

    raw = work / f"gopro-pair-2k7-{seconds:g}s"
    fps = Fraction(60000, 1001)
    n = int(seconds * float(fps))
    if not raw.with_suffix(".done").exists():
        shutil.rmtree(raw, ignore_errors=True)
        raw.mkdir(parents=True)
        t = np.arange(0, seconds, 1 / 200)
        imu = np.column_stack([t, np.tile([0.0, 9.81, 0.0], (len(t), 1)), np.zeros((len(t), 3))])
        cameras = {}
        for k, side in enumerate(("left", "right")):
            serial = f"C3300000002K{k}"
            frame = np.full((2028, 2704, 3), 90 + 40 * k, np.uint8)
            write_gopro_mp4(raw / f"GX01{k + 1:04d}.MP4", (frame for _ in range(n)), fps,
                            datetime(2026, 1, 1, 9, 0, k, tzinfo=timezone.utc), serial, imu)
            cameras[serial] = {"side": side, "gripper": k, "finger_tag_spacing_closed": 0.035}
        (raw / "cameras.yaml").write_text(yaml.safe_dump(cameras))
        shutil.copytree(Path(__file__).resolve().parents[2] / "shared" / "fixtures" / "umi", raw / "calibration")
        raw.with_suffix(".done").touch()
    size = sum(p.stat().st_size for p in raw.glob("*.MP4")) / 2**20
    times = []
    for _ in range(repeats):
        out = work / "imported-2k7"
        shutil.rmtree(out, ignore_errors=True)
        start = time.perf_counter()
        subprocess.run([sys.executable, "-m", "umi2robot.cli", "import-umi", str(raw), "--out", str(out)],
                       check=True, capture_output=True)
        times.append(time.perf_counter() - start)
    print(f"import of a {seconds:g} s 2704x2028 59.94 fps camera pair ({n} frames each, {size:.0f} MiB, UMI's own "
          f"calibration files): median {statistics.median(times):.1f} s of {repeats} (target ≤ 10 s)")


def half_rate(session: Path, out: Path) -> Path:
    """The native 59.94 fps session with every other frame (29.97 fps, the rate our renderer's own
    sessions have): what slam's cost of decoding every 59.94 fps frame is measured against."""
    import numpy as np

    from umi2robot.session import write_csv
    from umi2robot.video import VideoWriter, read_frames

    if out.with_suffix(".done").exists():
        return out
    shutil.rmtree(out, ignore_errors=True)
    shutil.copytree(session, out, ignore=shutil.ignore_patterns("video.mp4", "frames.csv"))
    for camera in sorted((session / "cameras").iterdir()):
        rows = np.loadtxt(camera / "frames.csv", delimiter=",", skiprows=1)[::2]
        write_csv(out / "cameras" / camera.name / "frames.csv", "frame_index,timestamp",
                  np.column_stack([np.arange(len(rows)), rows[:, 1]]), ["%d", "%.9f"])
        with VideoWriter(out / "cameras" / camera.name / "video.mp4", 30, codec="h264", crf=18) as writer:
            for k, frame in enumerate(read_frames(camera / "video.mp4")):
                if k % 2 == 0:
                    writer.write(frame)
    out.with_suffix(".done").touch()
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--seconds", type=float, default=60.0)
    parser.add_argument("--resolution", type=int, default=960, help="image height; the GoPro files are 4:3")
    parser.add_argument("--mapping", type=float, default=8.0, help="seconds of the mapping video")
    parser.add_argument("--work", type=Path, default=Path("/tmp/umi2robot-sessions"))
    parser.add_argument("--pair-2k7", action="store_true", help="Only time the import of a 60 s 2.7K camera pair.")
    args = parser.parse_args()
    if args.pair_2k7:
        header("UMI recordings in: import of a 2.7K camera pair")
        time_2k7_import(args.work)
        return
    header("UMI recordings in: synth --gopro → import-umi → slam, against the native session")
    variants = ("imported", "imported, no mapping", "native", "native 29.97 fps")
    rows, import_times = [], []
    for seed in args.seeds:
        config = SynthConfig(seed=seed, seconds=args.seconds, resolution=args.resolution, mapping_seconds=args.mapping)
        tag = f"{args.seconds:g}s-{args.resolution}-43-map{args.mapping:g}-seed{seed}"
        native = args.work / f"native-umi-tags-5994-{tag}"  # the session the GoPro files are made from
        raw = cached(args.work / f"gopro-5994-{tag}", lambda p: synthesize_gopro(p, config, overwrite=True,
                                                                                 keep_session=native))
        sessions = args.work / f"imported-{tag}"
        shutil.rmtree(sessions, ignore_errors=True)
        start = time.perf_counter()
        subprocess.run([sys.executable, "-m", "umi2robot.cli", "import-umi", str(raw), "--out", str(sessions)],
                       check=True, capture_output=True)
        import_times.append(time.perf_counter() - start)
        session = next(sessions.glob("umi-*"))
        shutil.copytree(raw / "ground_truth", session / "ground_truth")  # for the evaluation only
        folders = dict(zip(variants, (session, without_mapping(session, args.work / f"imported-nomap-{tag}"), native,
                                      half_rate(native, args.work / f"native-2997-{tag}"))))
        results = {}
        for name, folder in folders.items():
            out = args.work / f"slam-{name.replace(' ', '_').replace(',', '')}-{tag}"
            report = run_slam(folder, out, overwrite=True).report
            assert name != "imported" or report["mapping_video"]["used"], report["mapping_video"]
            results[name] = {**worst(evaluate(folder, out)), "slam_s": report["seconds"]}
        rows.append((seed, results))
        print(f"seed {seed}: import {import_times[-1]:.1f} s; worst hand: " + "; ".join(
            f"{name} " + ", ".join(f"{k} {r[k]:.3f}" for k in (*KEYS, "slam_s")) for name, r in results.items()),
            flush=True)
    print(f"\nmedians over seeds {args.seeds} ({args.seconds:g} s, {2 * round(args.resolution * 2 / 3)}x{args.resolution}, "
          f"mapping video {args.mapping:g} s):")
    print(f"{'metric':<18} " + " ".join(f"{v:>22}" for v in variants) + "  target")
    targets = {"ate_abs_rmse_mm": 3.0, "ate_se3_rmse_mm": 2.0, "rotation_rmse_deg": 0.3, "aperture_rmse_mm": 0.5,
               "slam_s": None}
    for k in (*KEYS, "slam_s"):
        med = {v: statistics.median(r[v][k] for _, r in rows) for v in variants}
        ratios = {v: med[v] / med["native"] for v in variants}
        print(f"{k:<18} " + " ".join(f"{med[v]:.3f} ({ratios[v]:.2f}x native)".rjust(22) for v in variants)
              + (f"  ≤ {targets[k]}" if targets[k] else ""))
    print(f"import of one camera pair: median {statistics.median(import_times):.1f} s (target ≤ 10 s for 60 s)")


if __name__ == "__main__":
    main()
