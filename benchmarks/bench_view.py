"""Logging a 60 s retargeted episode into Rerun (issue: Rerun views; target ≤ 10 s).

    python benchmarks/bench_view.py [--seconds 60] [--repeats 3]

The episode: a synthetic session (320 px videos), its ground truth written as a slam output, and
its retargeting onto X2W. Timed: `umi2robot view RETARGET --save out.rrd`'s logging (load + log +
flush), median of the repeats. The baseline in the same run is the same content logged row by row
(`rec.log` per frame and entity), what columnar logging replaces.
"""

from __future__ import annotations

import argparse
import json
import statistics
import tempfile
import time
from pathlib import Path

import yaml
from common import header

from retarget.pipeline import Retargeter, write_result
from umi2robot.embodiment import load_embodiment
from umi2robot.synth.generate import SynthConfig, synthesize
from umi2robot.trajectory import from_ground_truth
from umi2robot.view.log import log_view
from umi2robot.view.sources import load_view


def row_by_row(view, rec) -> None:
    """The naive way: one log call per frame and entity (TCP targets/reached, scalars, joints)."""
    import rerun as rr

    from umi2robot.view.log import _quat_xyzw

    for k in range(len(view.t)):
        rec.set_time("frame", sequence=k)
        for side in ("left", "right"):
            for kind, poses in (("target", view.targets[side]), ("reached", view.reached[side])):
                rec.log(f"world/tcp/{side}/{kind}", rr.Transform3D(translation=poses[k, :3, 3],
                                                                  quaternion=_quat_xyzw(poses[k, :3, :3])))
            rec.log(f"plots/aperture/{side}", rr.Scalars(float(view.aperture[side][k])))
        for j, name in enumerate(view.embodiment.joints):
            rec.log(f"plots/joints/{name}", rr.Scalars(float(view.joints[k, j])))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seconds", type=float, default=60.0)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    import rerun as rr

    header("umi2robot view: logging a retargeted episode")
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        session = synthesize(tmp / "session", SynthConfig(seed=0, seconds=args.seconds, resolution=320))
        trajectory = from_ground_truth(session / "ground_truth")
        trajectory.save(tmp / "slam")
        truth = yaml.safe_load((session / "ground_truth" / "truth.yaml").read_text())
        offsets = {s: -truth["clock_offsets"][s]["camera_minus_session"] for s in ("left", "right")}
        (tmp / "slam" / "report.json").write_text(json.dumps({"session_dir": str(session), "time_offset_s": offsets}))
        write_result(Retargeter(load_embodiment("x2w")).run(trajectory), tmp / "retarget", tmp / "slam")
        ours, naive = [], []
        for r in range(args.repeats):
            start = time.perf_counter()
            view = load_view(tmp / "retarget")
            rec = rr.RecordingStream("umi2robot", recording_id=f"bench-{r}")
            rec.save(tmp / f"view{r}.rrd")
            log_view(view, rec)
            rec.flush()
            ours.append(time.perf_counter() - start)
            rec = rr.RecordingStream("umi2robot", recording_id=f"naive-{r}")
            rec.save(tmp / f"naive{r}.rrd")
            start = time.perf_counter()
            row_by_row(view, rec)
            rec.flush()
            naive.append(time.perf_counter() - start)
        n = len(trajectory)
        med, base = statistics.median(ours), statistics.median(naive)
        size = (tmp / "view0.rrd").stat().st_size / 1e6
        print("| episode | frames | view (all content, columnar) | row-by-row (TCPs + scalars only) | speed-up | target |")
        print("|---|---|---|---|---|---|")
        print(f"| {args.seconds:g} s | {n} | {med:.2f} s ({size:.1f} MB .rrd) | {base:.2f} s | {base / med:.1f}x | "
              f"≤ 10 s: {'PASS' if med <= 10 else 'MISS'} |")


if __name__ == "__main__":
    main()
