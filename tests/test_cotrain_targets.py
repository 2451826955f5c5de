"""The co-training benchmark's verdicts on issue 23's targets, on results whose answer is known."""

import json
import subprocess
import sys
from pathlib import Path

BENCHMARKS = Path(__file__).resolve().parents[1] / "benchmarks"
sys.path.insert(0, str(BENCHMARKS))

from cotrain_targets import verdicts  # noqa: E402


def share_run(outside: float, inside: float) -> dict:
    """A run judged on the 3 fixed items and the 12 more a side (6 sub-tasks an item)."""
    return {name: {"success": value, "attempts": attempts}
            for side, value in (("outside", outside), ("inside", inside))
            for name, attempts in ((side, 18), (f"{side}-more", 72))}


def dagger_round(successes: list[int], items: int = 12) -> dict:
    return {"runs": [{"weakest": {"success": k / items, "attempts": items}} for k in successes]}


def test_umi_ahead_by_more_than_the_seed_range_and_no_worse_inside_is_met():
    shares = {"0": [share_run(o, 0.56) for o in (0.23, 0.32, 0.42)],
              "0.5": [share_run(o, 0.61) for o in (0.56, 0.57, 0.59)],
              "0.75": [share_run(o, 0.50) for o in (0.40, 0.52, 0.59)]}
    (met_half, line_half), (met_most, line_most) = verdicts({"shares": shares})
    assert met_half and "margin +0.25 against a seed range of 0.19 (larger)" in line_half and line_half.endswith("met")
    # ahead outside (0.50 against 0.32, but inside the 0.19 range), and worse inside
    assert not met_most and "(not larger)" in line_most and "(worse)" in line_most and line_most.endswith("not met")


def test_umi_ahead_outside_but_worse_inside_is_not_met():
    shares = {"0": [share_run(o, 0.60) for o in (0.20, 0.21, 0.22)], "0.5": [share_run(o, 0.50) for o in (0.60, 0.61, 0.62)]}
    [(met, line)] = verdicts({"shares": shares})
    # the attempts pooled over the seeds, 0.5 and 0.6 of 3 x 90, and Fisher's test on them, beside the rule
    assert not met and "(larger)" in line
    assert "inside 0.50 against 0.60, 135 of 270 attempts against 162 of 270 (Fisher's exact p = 0.02) (worse)" in line


def test_dagger_rule_must_beat_uniform_by_more_than_the_seed_range():
    dagger = {"weakest": "reach",
              # the 6000-step policies' three rounds (docs/cotrain_experiment.md): ahead, within the spread
              "budget rule": {"rounds": [dagger_round([1, 1, 2]), dagger_round([2, 2, 2]), dagger_round([0, 4, 2])]},
              "uniform": {"rounds": [dagger_round([0, 2, 1]), dagger_round([1, 2, 2]), dagger_round([1, 1, 1])]}}
    rounds = verdicts({"shares": {"0": []}, "dagger": dagger})
    assert [met for met, _ in rounds] == [False, False, False]
    assert "budget rule 6 of 36 against uniform's 3 of 36, margin +0.08 against a seed range of 0.33" in rounds[2][1]
    assert "Fisher's exact p = 0.48" in rounds[2][1]
    dagger["budget rule"]["rounds"][2] = dagger_round([5, 5, 6])
    assert verdicts({"shares": {"0": []}, "dagger": dagger})[2][0]


def test_the_hour_is_judged_only_from_nothing():
    shares = {"0": [share_run(0.3, 0.5)]}
    assert verdicts({"shares": shares, "seconds": 2520.0, "from_nothing": True}) == [
        (True, "time: 42 min from nothing, data included, the target within the hour: met")]
    assert not verdicts({"shares": shares, "seconds": 3700.0, "from_nothing": True})[0][0]
    assert verdicts({"shares": shares, "seconds": 600.0, "from_nothing": False}) == []  # a kept folder reused runs


def test_a_validation_only_results_file_is_refused(tmp_path):
    path = tmp_path / "results-validation.json"
    path.write_text(json.dumps({"shares": {"0": [{"validation": {"success": 0.6, "attempts": 48}}]}}))
    done = subprocess.run([sys.executable, str(BENCHMARKS / "cotrain_targets.py"), str(path)], capture_output=True, text=True)
    assert done.returncode == 2 and "judges no target" in done.stderr
