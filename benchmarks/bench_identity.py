"""What resuming by content costs (issue: nothing lost, nothing let in): the SHA-256 of every file of
a session, which `convert` computes for each session of a batch before it decides what to reuse.

    python benchmarks/bench_identity.py --work /tmp/umi2robot-sessions      # a 60 s 960x960 session
    python benchmarks/bench_identity.py --seconds 15 --repeats 5

Prints the median time to hash the session's files against the median time merely to read them
(in the same run, from the page cache), and the hashing time per minute of recording.
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path

from common import cached_session, header

from umi2robot.convert.identity import session_digests
from umi2robot.synth.generate import SynthConfig


def read_all(root: Path) -> int:
    total = 0
    for path in sorted(p for p in root.rglob("*") if p.is_file() and "ground_truth" not in p.parts):
        with open(path, "rb") as f:
            while block := f.read(1 << 20):
                total += len(block)
    return total


def median_time(fn, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return statistics.median(times)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seconds", type=float, default=60.0)
    parser.add_argument("--resolution", type=int, default=960)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--work", type=Path, default=None, help="Folder to keep rendered sessions in (reused).")
    args = parser.parse_args()
    header("resume identity: hashing a session's files")
    work = args.work or Path(tempfile.mkdtemp(prefix="umi2robot-identity-"))
    session = cached_session(work, f"seed0-{args.seconds:g}s-{args.resolution}",
                             SynthConfig(seed=0, seconds=args.seconds, resolution=args.resolution))
    size = read_all(session)  # also warms the page cache, so both timings below read from memory
    read_s = median_time(lambda: read_all(session), args.repeats)
    hash_s = median_time(lambda: session_digests(session, with_truth=False), args.repeats)
    print(f"session: {args.seconds:g} s at {args.resolution} px, {size / 2**20:.1f} MiB in its files")
    print(f"read only: {read_s:.3f} s (median of {args.repeats}); SHA-256 of every file: {hash_s:.3f} s "
          f"({size / 2**20 / hash_s:.0f} MiB/s) = {hash_s / read_s:.1f}x reading")
    print(f"hashing per minute of recording: {hash_s * 60 / args.seconds:.2f} s")


if __name__ == "__main__":
    main()
