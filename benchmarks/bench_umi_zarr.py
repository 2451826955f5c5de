"""UMI's replay buffers in (issue: UMI's processed datasets): convert a synthetic buffer in UMI's
layout (two grippers, 224 px JPEG-XL images, 59.94 fps rows, 30 s episodes) and report peak
memory (peak, and resident after each episode), how many images were decoded, and the per-stage
times, scaled by rows to 108 k rows (an hour at 30 fps) and to an hour of UMI's 59.94 fps rows.

    python benchmarks/bench_umi_zarr.py --minutes 2          # 2 minutes of rows (building it takes ~10 min)
    python benchmarks/bench_umi_zarr.py --minutes 0.5        # the same at a quarter: memory must not change

Targets: memory under 2 GB whatever the buffer's length (it streams), each image decoded once, and
the conversion bounded by retargeting + video encode (reading the buffer a small part of it).
"""

from __future__ import annotations

import argparse
import json
import resource
import statistics
import sys
import time
from pathlib import Path

import numpy as np
from common import header

UMI_FPS = 60000 / 1001


def build_buffer(path: Path, minutes: float, episode_s: float = 30.0) -> int:  # noqa: C901
    """A buffer in UMI's layout from a synthetic ground truth, looped; images a moving photo-like texture."""
    import zarr
    from imagecodecs.numcodecs import Jpegxl, register_codecs
    from scipy.spatial.transform import Rotation, Slerp

    from umi2robot.geometry import read_tum
    from umi2robot.synth.generate import SynthConfig, synthesize

    register_codecs(["imagecodecs_jpegxl"], verbose=False)
    truth = synthesize(path.with_suffix(".truth"), SynthConfig(seed=1, seconds=episode_s + 1), render=False,
                       overwrite=True) / "ground_truth"
    per_episode = int(episode_s * UMI_FPS)
    episodes = max(1, int(round(minutes * 60 / episode_s)))
    rows = per_episode * episodes
    t = np.arange(per_episode) / UMI_FPS
    store = zarr.ZipStore(str(path), mode="w")
    root = zarr.group(store=store)
    data = root.create_group("data")
    rng = np.random.default_rng(0)
    import cv2

    # a photo-like texture (smooth regions and edges): UMI's JPEG-XL images are ~10-30 KB, pure noise 150 KB
    texture = cv2.GaussianBlur(rng.integers(0, 255, (448, 448, 3), dtype=np.uint8), (0, 0), 4)
    texture = cv2.normalize(texture, None, 0, 255, cv2.NORM_MINMAX)
    for robot, side in enumerate(("right", "left")):
        tt, pose7 = read_tum(truth / f"{side}_tcp.tum")
        tt = tt - tt[0]
        pos = np.stack([np.interp(t, tt, pose7[:, i]) for i in range(3)], axis=1)
        rot = Slerp(tt, Rotation.from_quat(pose7[:, 3:]))(t).as_rotvec()
        ap = np.loadtxt(truth / f"{side}_aperture.csv", delimiter=",", skiprows=1)
        width = np.interp(t, ap[:, 0] - ap[0, 0], ap[:, 1])[:, None]
        for key, values in (("eef_pos", pos), ("eef_rot_axis_angle", rot), ("gripper_width", width)):
            data.array(f"robot{robot}_{key}", np.tile(values, (episodes, 1)).astype(np.float32))
        for key in ("demo_start_pose", "demo_end_pose"):
            data.array(f"robot{robot}_{key}", np.zeros((rows, 6)))
        # UMI's compressor as its script sets it (level 99, default effort): its decoding cost is the reader's
        images = data.zeros(f"camera{robot}_rgb", shape=(rows, 224, 224, 3), chunks=(1, 224, 224, 3), dtype=np.uint8,
                            compressor=Jpegxl(level=99, numthreads=1))
        for k in range(rows):
            dx, dy = (k * 3) % 224, (k * 2) % 224
            images[k] = texture[dy:dy + 224, dx:dx + 224]
    root.create_group("meta").array("episode_ends", np.arange(1, episodes + 1, dtype=np.int64) * per_episode)
    store.close()
    return rows


class CountingReads:
    """A zarr array that records which rows were read (each read decodes a JPEG-XL chunk)."""

    def __init__(self, array):
        self.array, self.rows = array, []

    def __getitem__(self, row):
        self.rows.append(row)
        return self.array[row]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--minutes", type=float, default=2.0)
    parser.add_argument("--episode-seconds", type=float, default=30.0)
    parser.add_argument("--codec", default="av1")
    parser.add_argument("--work", type=Path, default=Path("/tmp/umi2robot-sessions"))
    parser.add_argument("--build-only", action="store_true", help=argparse.SUPPRESS)
    args = parser.parse_args()
    episodes_tag = "" if args.episode_seconds == 30.0 else f"-{args.episode_seconds:g}s-episodes"
    path = args.work / f"umi-buffer-{args.minutes:g}min{episodes_tag}.zarr.zip"
    if args.build_only:
        build_buffer(path, args.minutes, args.episode_seconds)
        return
    header("UMI replay buffer in: convert, streamed")
    import subprocess

    import umi2robot.umi_zarr as umi_zarr
    from umi2robot.convert.pose_source import convert_pose_source
    from umi2robot.outputs import remove_own
    from umi2robot.pipeline import PipelineConfig, VideoSettings

    args.work.mkdir(parents=True, exist_ok=True)
    if not path.with_suffix(".done").exists():  # built in another process: its memory is not the conversion's
        start = time.perf_counter()
        subprocess.run([sys.executable, __file__, "--build-only", "--minutes", str(args.minutes), "--episode-seconds",
                        str(args.episode_seconds), "--work", str(args.work)], check=True)
        path.with_suffix(".done").touch()
        print(f"built {path.name} ({path.stat().st_size / 2**20:.0f} MiB) in {time.perf_counter() - start:.0f} s")
    buffer = umi_zarr.open_replay_buffer(path)
    rows = buffer.episodes[-1][1]
    images = {key: CountingReads(buffer.group["data"][key]) for key in ("camera0_rgb", "camera1_rgb")}
    buffer._data = lambda key: images.get(key) or buffer.group["data"][key]
    out = args.work / f"umi-buffer-{args.minutes:g}min{episodes_tag}-dataset"
    for folder in (out, out.with_name(out.name + ".work")):
        remove_own(folder)
    rss_before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**10
    resident = []  # MiB in use after each episode: flat when the conversion streams

    def after_episode(key: str, kind: str, detail: str) -> None:
        if kind == "done":
            resident.append(int(open("/proc/self/statm").read().split()[1]) * resource.getpagesize() / 2**20)

    start = time.perf_counter()
    result = convert_pose_source(buffer, out, PipelineConfig(video=VideoSettings(codec=args.codec)), {"fps": umi_zarr.UMI_FPS},
                                 lambda k: f"episode {k}", on_event=after_episode)
    total = time.perf_counter() - start
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**10
    stages = {s: sum(c["timing_s"].get(s, 0.0) for c in result.converted) for s in ("read", "retarget", "write")}
    grid_frames = sum(c["frames"] for c in result.converted)
    reads = sum(len(a.rows) for a in images.values())
    distinct = sum(len(set(a.rows)) for a in images.values())
    probe = buffer.group["data"]["camera0_rgb"]
    t0 = time.perf_counter()
    for row in range(0, min(rows, 600), 2):
        np.asarray(probe[row])
    decode_s = (time.perf_counter() - t0) / len(range(0, min(rows, 600), 2)) * reads  # the write stage's decoding share
    scale = 108_000 / rows
    print(f"command: convert {path.name} --codec {args.codec}")
    print(f"buffer: {rows} rows ({rows / UMI_FPS / 60:.1f} min at 59.94 fps), {len(buffer.episodes)} episodes, 2 cameras; "
          f"{grid_frames} frames on the 30 Hz grid; images decoded: {reads} reads of {distinct} distinct rows")
    print(f"convert: {total:.1f} s in all ({total / (rows / UMI_FPS):.2f} s per second of data): read poses "
          f"{stages['read']:.1f} s, retarget {stages['retarget']:.1f} s, write {stages['write']:.1f} s (image decoding "
          f"on 2 threads + video encode + parquet; decoding alone on one thread would take ~{decode_s:.1f} s), "
          f"assembly {total - sum(stages.values()):.1f} s")
    hour = 3600 * UMI_FPS / rows  # an hour of UMI's 59.94 fps rows (216 k); 108 k rows is an hour at 30 fps
    print(f"scaled by rows: 108 k rows (an hour at 30 fps, 30 min at 59.94) {total * scale / 60:.0f} min, an hour of "
          f"59.94 fps rows (216 k) {total * hour / 60:.0f} min; "
          f"peak memory {peak:.0f} MiB (after imports {rss_before:.0f} MiB); resident after each episode: "
          + ", ".join(f"{r:.0f}" for r in resident) + " MiB")
    print(json.dumps({"rows": rows, "episodes": len(buffer.episodes), "seconds": total, "stages_s": stages,
                      "peak_rss_mib": peak, "image_reads": reads, "distinct_rows": distinct, "decode_s": decode_s,
                      "resident_mib_after_episodes": resident,
                      "per_episode_s": statistics.median(c["timing_s"]["total"] for c in result.converted)}))


if __name__ == "__main__":
    main()
