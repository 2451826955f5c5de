"""slam/ accuracy and speed on synthetic 960x960 sessions (issue: slam/).

    python benchmarks/bench_slam.py                                  # 3 seeds x 60 s, default preset
    python benchmarks/bench_slam.py --seeds 1 --seconds 60 --baseline-seconds 15 --presets default fast
    python benchmarks/bench_slam.py --seconds 20 --baseline-seconds 0 --presets default fast textureless \
        tag_occluded frozen_frames miscalibrated turns+tap one_hand_still+tap auto_exposure plain_wall rolling_shutter

Per seed and preset: ATE (absolute, world = tag frame; and after SE(3) alignment), rotation,
scale, inter-gripper, aperture and time-offset errors on tracked frames, frames posed, and the
time per gripper video. The baseline, in the same run, is pycolmap's own pipeline: SIFT
(first_octave 0) + sequential matching + incremental mapping on every 3rd frame of one camera;
it is compared after SE(3)+scale alignment on the frames it poses (it has no metric scale).
ATE uses our own Umeyama alignment; when evo is installed (`pip install evo`) its APE is printed
beside ours as a cross-check.
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np
from common import cached_session, header

from slam.evaluate import evaluate, sim3_residuals
from slam.pipeline import run_slam
from umi2robot.geometry import pose7_to_matrix, read_tum
from umi2robot.synth.generate import SynthConfig


def sim3_rmse_mm(est: np.ndarray, ref: np.ndarray) -> float:
    """Position RMSE (mm) of est (N, 3) after the similarity that best maps it onto ref."""
    return 1000 * float(np.sqrt(np.mean(sim3_residuals(est, ref)[1] ** 2)))


def baseline(session: Path, work: Path, side: str = "left", stride: int = 3) -> dict:
    """pycolmap SIFT + sequential matching + incremental mapping on every `stride`-th frame."""
    import cv2
    import pycolmap
    import yaml

    from umi2robot.video import read_frames

    images = work / "images"
    images.mkdir(parents=True)
    calib = yaml.safe_load((session / "calibration.yaml").read_text())["cameras"][side]
    frames = np.loadtxt(session / f"cameras/{side}/frames.csv", delimiter=",", skiprows=1)
    start = time.perf_counter()
    names = []
    for k, rgb in enumerate(read_frames(session / f"cameras/{side}/video.mp4")):
        if k % stride == 0:
            names.append(f"{k:06d}.png")
            cv2.imwrite(str(images / names[-1]), cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
    reader = pycolmap.ImageReaderOptions()
    reader.camera_model = "OPENCV_FISHEYE"
    reader.camera_params = ",".join(str(p) for p in calib["params"])
    reader.camera_mask_path = str(session / calib["mask"])
    extraction = pycolmap.FeatureExtractionOptions()
    extraction.sift.first_octave = 0
    extraction.num_threads = 2
    db = str(work / "database.db")
    pycolmap.extract_features(db, str(images), camera_mode=pycolmap.CameraMode.SINGLE, reader_options=reader,
                              extraction_options=extraction)
    pycolmap.match_sequential(db)
    options = pycolmap.IncrementalPipelineOptions()
    options.ba_refine_focal_length = options.ba_refine_principal_point = options.ba_refine_extra_params = False
    options.num_threads = 2
    (work / "sparse").mkdir()
    models = pycolmap.incremental_mapping(db, str(images), str(work / "sparse"), options)
    seconds = time.perf_counter() - start
    if not models:
        return {"seconds": seconds, "posed": 0.0, "ate_sim3_mm": float("nan")}
    rec = max(models.values(), key=lambda r: r.num_reg_images())
    _, cam7 = read_tum(session / f"ground_truth/{side}_camera.tum")
    truth = pose7_to_matrix(cam7)
    est, ref = [], []
    for image in rec.images.values():
        if image.has_pose:
            k = int(Path(image.name).stem)
            est.append(image.projection_center())
            ref.append(truth[k, :3, 3])
    est, ref = np.array(est), np.array(ref)
    return {"seconds": seconds, "posed": len(est) / len(names), "ate_sim3_mm": sim3_rmse_mm(est, ref),
            "frames": len(frames)}


def camera_ate_sim3(session: Path, out: Path, side: str = "left") -> float:
    """Our camera centres (not TCPs: the baseline has only cameras) on tracked grid frames vs the
    truth, after a Sim(3) alignment like the baseline's, in mm."""
    from umi2robot.trajectory import resample_poses

    rows = np.genfromtxt(out / f"{side}_frames.csv", delimiter=",", names=True, dtype=None, encoding="utf-8")
    tracked = rows["state"] == "tracked"
    t, cam7 = read_tum(session / f"ground_truth/{side}_camera.tum")
    truth, inside = resample_poses(t, pose7_to_matrix(cam7), rows["timestamp"])
    ok = tracked & inside
    est = np.column_stack([rows["cam_tx"], rows["cam_ty"], rows["cam_tz"]])[ok]
    ref = truth[ok, :3, 3]
    return sim3_rmse_mm(est, ref)


def evo_ate_se3(session: Path, out: Path, side: str = "left") -> float | None:
    """The same SE(3)-aligned TCP ATE by evo (when installed), on every frame with a pose in
    <side>.tum; the truth is resampled onto those times first, as ours is. None without evo."""
    try:
        from evo.core import metrics, sync
        from evo.tools import file_interface
    except ImportError:
        return None
    import tempfile as tf

    from umi2robot.geometry import write_tum
    from umi2robot.trajectory import resample_poses

    t_est, _ = read_tum(out / f"{side}.tum")
    t, pose7 = read_tum(session / f"ground_truth/{side}_tcp.tum")
    truth, inside = resample_poses(t, pose7_to_matrix(pose7), t_est)
    with tf.TemporaryDirectory() as tmp:
        write_tum(Path(tmp) / "truth.tum", t_est[inside], truth[inside])
        ref = file_interface.read_tum_trajectory_file(str(Path(tmp) / "truth.tum"))
    est = file_interface.read_tum_trajectory_file(str(out / f"{side}.tum"))
    ref, est = sync.associate_trajectories(ref, est, max_diff=1e-3)
    est.align(ref, correct_scale=False)
    ape = metrics.APE(metrics.PoseRelation.translation_part)
    ape.process_data((ref, est))
    return 1000 * ape.get_statistic(metrics.StatisticsType.rmse)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seeds", type=int, default=3)
    parser.add_argument("--seconds", type=float, default=60.0)
    parser.add_argument("--presets", nargs="+", default=["default"])
    parser.add_argument("--baseline-seconds", type=float, default=15.0, help="0 skips the baseline")
    parser.add_argument("--work", type=Path, help="keep the synthetic sessions here and reuse them on the next run "
                                                  "(the fast preset's motion blur makes it slow to render)")
    args = parser.parse_args()
    header("slam on synthetic sessions (960x960)")
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        keep = args.work or Path(tmp)

        def session_for(name: str, config: SynthConfig) -> Path:
            return cached_session(keep, f"{name}_{config.seconds:g}s", config)

        for preset in args.presets:
            for seed in range(args.seeds):
                # "<preset>+tap": the grippers also tapped together twice (the clock sync without timecodes)
                config = SynthConfig(seed=seed, seconds=args.seconds, preset=preset.removesuffix("+tap"),
                                     sync_tap=preset.endswith("+tap"))
                session = session_for(f"{preset.replace('+', '_')}{seed}", config)
                out = Path(tmp) / f"{preset}{seed}_slam"
                start = time.perf_counter()
                report = run_slam(session, out, workers=2).report
                seconds = time.perf_counter() - start
                ev = evaluate(session, out)
                g = ev["grippers"]

                def worst(key: str, pick=max) -> float:  # over the hands; NaN where a hand has no tracked frame
                    return pick(g[s].get(key, float("nan")) for s in g)

                row = {"preset": preset, "seed": seed, "wall_s": seconds,
                       "ate_abs": worst("ate_abs_rmse_mm"), "ate_se3": worst("ate_se3_rmse_mm"),
                       "max_tracked_mm": worst("max_error_mm"), "rot_deg": worst("rotation_rmse_deg"),
                       "scale_pct": worst("scale_error_pct"), "inter_mm": ev.get("inter_gripper_rmse_mm", float("nan")),
                       "aperture_mm": worst("aperture_rmse_mm"),
                       "posed": min(report["grippers"][s]["posed_fraction"] for s in g),
                       "tracked": worst("tracked_fraction", min), "within_2sigma": worst("within_2_sigma", min),
                       "offset_ms": ev["time_offset_error_ms"],
                       "offset_sigma_ms": 1000 * report["time_sync"].get("uncertainty_s", float("nan"))}
                rows.append(row)
                print(f"{preset:12s} seed {seed}: " + ", ".join(f"{k} {v:.3f}" for k, v in row.items()
                                                                if k not in ("preset", "seed")), flush=True)
                cross = {s: evo_ate_se3(session, out, s) for s in g}
                if all(v is not None for v in cross.values()) and all("ate_se3_rmse_mm" in g[s] for s in g):
                    print("   evo cross-check, TCP ATE after SE(3) on every posed frame: " + ", ".join(
                        f"{s} evo {cross[s]:.3f} mm / ours (tracked) {g[s]['ate_se3_rmse_mm']:.3f} mm" for s in g))
                for s, gr in report["grippers"].items():
                    if gr.get("failure"):
                        print(f"   {s}: {gr['failure']}")
                    print(f"   {s} ({gr.get('map')} map) timings: "
                          + ", ".join(f"{k} {v:.1f}" for k, v in (gr.get("timings") or {}).items()))
                    for event in gr.get("events", []):
                        print(f"      {event}")
        for preset in args.presets:
            sub = [r for r in rows if r["preset"] == preset]
            if not sub:  # --seeds 0: the baseline comparison only
                continue
            med = {k: statistics.median(r[k] for r in sub) for k in sub[0] if k not in ("preset", "seed")}
            print(f"\nmedian over seeds, {preset}: " + ", ".join(f"{k} {v:.3f}" for k, v in med.items()))
            cases = {"ATE abs <= 3 mm on tracked frames": med["ate_abs"] <= 3,
                     "no tracked frame over 10 mm (every seed)": max(r["max_tracked_mm"] for r in sub) <= 10,
                     "error within 2 sigma on >= 95 % of tracked frames": med["within_2sigma"] >= 0.95}
            if preset.endswith("+tap"):
                cases["clock offset <= 5 ms, none given"] = med["offset_ms"] <= 5
            for name, ok in cases.items():
                print(f"  {'PASS' if ok else 'MISS'}  {name}")
            if preset == "default":
                checks = {"ATE abs <= 3 mm": med["ate_abs"] <= 3, "ATE SE3 <= 2 mm": med["ate_se3"] <= 2,
                          "rotation <= 0.3 deg": med["rot_deg"] <= 0.3, "scale <= 0.3 %": med["scale_pct"] <= 0.3,
                          "inter-gripper <= 3 mm": med["inter_mm"] <= 3, "aperture <= 0.5 mm": med["aperture_mm"] <= 0.5,
                          ">= 99 % posed": med["posed"] >= 0.99,
                          # both videos share the 2 cores: real time per video is the session in 2x its length
                          "real time: session (two videos) <= 2 x its length": med["wall_s"] <= 2 * args.seconds,
                          "strict: session (two videos) <= its length": med["wall_s"] <= args.seconds}
                for name, ok in checks.items():
                    print(f"  {'PASS' if ok else 'MISS'}  {name}")
        if args.baseline_seconds > 0:
            session = session_for("base", SynthConfig(seed=0, seconds=args.baseline_seconds))
            b = baseline(session, Path(tmp) / "base_colmap")
            out = Path(tmp) / "base_ours"
            start = time.perf_counter()
            run_slam(session, out, workers=2)  # both cores, as the baseline's extraction and mapping use
            ours_s = time.perf_counter() - start
            ev = evaluate(session, out)["grippers"]["left"]
            ours_cam = camera_ate_sim3(session, out)
            print(f"\nbaseline on a {args.baseline_seconds:g} s clip, left camera: pycolmap SIFT+sequential+incremental on "
                  f"every 3rd frame {b['seconds']:.1f} s, {b['posed']:.0%} of those frames posed, ATE after Sim(3) "
                  f"{b['ate_sim3_mm']:.2f} mm")
            print(f"ours on the same clip (both cameras, 2 cores): {ours_s:.1f} s, every frame, camera ATE after Sim(3) "
                  f"{ours_cam:.2f} mm; TCP ATE after Sim(3) {ev['ate_sim3_rmse_mm']:.2f} mm, SE(3) "
                  f"{ev['ate_se3_rmse_mm']:.2f} mm, absolute {ev['ate_abs_rmse_mm']:.2f} mm")
            ratio = b["seconds"] / (ours_s / 2)
            print(f"  {'PASS' if ratio >= 5 else 'MISS'}  speed ratio baseline/ours {ratio:.1f}x per camera (target >= 5x)")
            equal = ours_cam <= b["ate_sim3_mm"]
            print(f"  {'PASS' if equal else 'MISS'}  camera accuracy equal or better after Sim(3): {ours_cam:.2f} "
                  f"vs {b['ate_sim3_mm']:.2f} mm")


if __name__ == "__main__":
    main()
