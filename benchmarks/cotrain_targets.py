"""Issue 23's targets, judged from a `bench_cotrain.py` results.json: one line each, with its figures.

    python benchmarks/cotrain_targets.py /tmp/cotrain/results.json

- coverage, at each UMI share: robot + UMI beats robot only outside the slice by more than the larger
  of the two seed ranges (success over every outside item a seed), and is no worse inside (its mean
  not below robot only's); the inside attempts pooled over the seeds and Fisher's exact test on them
  are printed beside it, not part of the test (two runs differing only in the arithmetic's last bits
  moved robot only 5 attempts of 270 there);
- DAgger, each round: the budget rule beats uniform on the weakest sub-task (the 12 more items a
  seed) by more than the larger of the two seed ranges; Fisher's exact test on the successes pooled
  over the seeds (two-sided) is printed beside it, not part of the test;
- time: the whole run within the hour, judged only for a run from nothing (a kept folder's data and
  runs are reused, so its time says nothing about the hour).

`bench_cotrain.py` prints these lines at the end of a run; this reads a kept run again.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

HOUR_S = 3600.0


def pooled(run: dict, names: tuple[str, ...]) -> float:
    """A run's success over several sets' attempts together."""
    return sum(run[n]["success"] * run[n]["attempts"] for n in names) / sum(run[n]["attempts"] for n in names)


def seed_range(values: list[float]) -> float:
    return float(max(values) - min(values))


def beats(mine: list[float], theirs: list[float]) -> tuple[bool, float, float]:
    """Whether `mine` is ahead of `theirs` by more than the larger seed range: (ahead, margin, range)."""
    margin, width = float(np.mean(mine) - np.mean(theirs)), max(seed_range(mine), seed_range(theirs))
    return margin > width, margin, width


def successes(runs: list[dict], names: tuple[str, ...]) -> tuple[int, int]:
    """Successes and attempts over several sets, pooled over the runs (seeds)."""
    return (int(round(sum(r[n]["success"] * r[n]["attempts"] for r in runs for n in names))),
            sum(r[n]["attempts"] for r in runs for n in names))


def fisher_p(a: tuple[int, int], b: tuple[int, int]) -> float:
    """Two-sided Fisher's exact test on two (successes, attempts) pairs."""
    from scipy.stats import fisher_exact

    return float(fisher_exact([[a[0], a[1] - a[0]], [b[0], b[1] - b[0]]])[1])


def coverage_verdicts(shares: dict[str, list[dict]]) -> list[tuple[bool, str]]:
    """Each UMI share against robot only ("0"), outside and inside the slice, every item a seed."""
    robot = shares["0"]
    out = []
    for share, runs in shares.items():
        if share == "0":
            continue
        side = {name: [[pooled(r, (name, f"{name}-more")) for r in rs] for rs in (runs, robot)] for name in ("outside", "inside")}
        ahead, margin, width = beats(*side["outside"])
        inside_mine, inside_robot = (float(np.mean(v)) for v in side["inside"])
        counts = [successes(rs, ("inside", "inside-more")) for rs in (runs, robot)]
        met = ahead and inside_mine >= inside_robot
        out.append((met, f"coverage, UMI share {share}: outside {np.mean(side['outside'][0]):.2f} against robot only's "
                         f"{np.mean(side['outside'][1]):.2f}, margin {margin:+.2f} against a seed range of {width:.2f} "
                         f"({'larger' if ahead else 'not larger'}); inside {inside_mine:.2f} against {inside_robot:.2f}, "
                         f"{counts[0][0]} of {counts[0][1]} attempts against {counts[1][0]} of {counts[1][1]} (Fisher's exact p = "
                         f"{fisher_p(*counts):.2f}) ({'no worse' if inside_mine >= inside_robot else 'worse'}): "
                         f"{'met' if met else 'not met'}"))
    return out


def dagger_verdicts(dagger: dict) -> list[tuple[bool, str]]:
    """The budget rule against uniform on the weakest sub-task, each round."""
    weakest, out = dagger["weakest"], []
    for k, (rule, uniform) in enumerate(zip(dagger["budget rule"]["rounds"], dagger["uniform"]["rounds"])):
        values = [[r["weakest"]["success"] for r in entry["runs"]] for entry in (rule, uniform)]
        (wins_rule, n_rule), (wins_uniform, n_uniform) = counts = [successes(e["runs"], ("weakest",)) for e in (rule, uniform)]
        ahead, margin, width = beats(*values)
        out.append((ahead, f"DAgger round {k + 1}, {weakest} (the weakest): budget rule {wins_rule} of {n_rule} against "
                           f"uniform's {wins_uniform} of {n_uniform}, margin {margin:+.2f} against a seed range of {width:.2f} "
                           f"(Fisher's exact p = {fisher_p(*counts):.2f}): {'met' if ahead else 'not met'}"))
    return out


def verdicts(results: dict) -> list[tuple[bool, str]]:
    """Every target the results hold figures for, in the issue's order."""
    out = coverage_verdicts(results["shares"]) if "0" in results["shares"] and len(results["shares"]) > 1 else []
    if results.get("dagger"):
        out += dagger_verdicts(results["dagger"])
    if results.get("from_nothing"):
        seconds = results["seconds"]
        out.append((seconds <= HOUR_S, f"time: {seconds / 60:.0f} min from nothing, data included, the target within the "
                                       f"hour: {'met' if seconds <= HOUR_S else 'not met'}"))
    return out


def print_verdicts(results: dict) -> None:
    lines = verdicts(results)
    print("\ntargets (issue 23):" if lines else "\ntargets (issue 23): nothing in these results to judge")
    for _, line in lines:
        print(f"  {line}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("results", type=Path, help="a results.json that bench_cotrain.py wrote (its --keep folder)")
    args = parser.parse_args()
    try:
        results = json.loads(args.results.read_text())
    except (OSError, ValueError) as e:
        parser.error(f"{args.results}: {e}")
    runs = [run for share in results.get("shares", {}).values() for run in share]
    if not runs or any("outside" not in run for run in runs):
        parser.error(f"{args.results}: not the results of a bench_cotrain.py run on the test sets (a --validation-only "
                     "run's results-validation.json judges no target: validation is where settings are chosen)")
    print_verdicts(results)


if __name__ == "__main__":
    main()
