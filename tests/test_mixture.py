"""DAgger allocation (the paper's rule) and the source → trajectory → frame sampler."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from cotrain.mixture import MixtureSampler, Trajectory, allocate_trajectories, dagger_allocation


def test_dagger_allocation_values_and_invariants():
    s = np.array([0.9, 0.4, 0.7, 1.0])
    w = dagger_allocation(s)
    demand = 1 - s + 0.05
    np.testing.assert_allclose(w, 0.05 + (1 - 4 * 0.05) * demand / demand.sum())
    assert w.sum() == pytest.approx(1.0) and (w >= 0.05 - 1e-12).all()
    assert np.argmax(w) == 1 and np.argmin(w) == 3  # weakest sub-task gets most, solved one keeps the floor-ish share
    np.testing.assert_allclose(dagger_allocation(s, alpha=0.0), np.full(4, 0.25))
    rng = np.random.default_rng(0)
    for _ in range(100):
        n = int(rng.integers(1, 15))
        w = dagger_allocation(rng.random(n), w_min=rng.uniform(0, 1 / n), alpha=rng.uniform(0, 3))
        assert w.sum() == pytest.approx(1.0)
    with pytest.raises(ValueError):
        dagger_allocation([1.2])
    with pytest.raises(ValueError):
        dagger_allocation([0.5] * 30)  # 30 x 0.05 > 1


def test_trajectory_counts_sum_to_the_budget():
    w = dagger_allocation([0.2, 0.5, 0.9])
    counts = allocate_trajectories(w, 101)
    assert counts.sum() == 101 and np.abs(counts - w * 101).max() < 1


def test_dagger_and_expert_mix_one_to_one_by_trajectories():
    # Expert trajectories are long, DAgger ones short: frame-level mixing would favour experts 10:1.
    trajectories = ([Trajectory("robot", 500, "fold") for _ in range(20)]
                    + [Trajectory("dagger", 50, t) for t in ["fold"] * 30 + ["flatten"] * 10]
                    + [Trajectory("umi", 300, "fold") for _ in range(40)])
    sampler = MixtureSampler(trajectories, umi_share=0.3, subtask_weights={"flatten": 3.0})
    rng = np.random.default_rng(1)
    draws = [sampler.draw(rng) for _ in range(20000)]
    sources = np.array([d[0] for d in draws])
    assert (sources == "umi").mean() == pytest.approx(0.3, abs=0.015)
    assert (sources == "dagger").sum() / (sources == "robot").sum() == pytest.approx(1.0, abs=0.05)
    dagger = [d[1].subtask for d in draws if d[0] == "dagger"]
    # flatten: 10 trajectories x weight 3 vs fold: 30 x 1 → equal shares
    assert dagger.count("flatten") / len(dagger) == pytest.approx(0.5, abs=0.03)
    assert all(0 <= frame < t.length for _, t, frame in draws)


def test_the_umi_share_falls_to_zero_over_the_decay():
    trajectories = ([Trajectory("robot", 100) for _ in range(5)] + [Trajectory("dagger", 20) for _ in range(5)]
                    + [Trajectory("umi", 100) for _ in range(5)])
    sampler = MixtureSampler(trajectories, umi_share=0.4, umi_share_decay=0.5)
    # constant for the first half, then linear to 0 at the end
    assert [sampler.umi_share_at(p) for p in (0.0, 0.5, 0.75, 1.0)] == pytest.approx([0.4, 0.4, 0.2, 0.0])
    rng = np.random.default_rng(2)
    late = np.array([sampler.draw(rng, 0.75)[0] for _ in range(20000)])
    assert (late == "umi").mean() == pytest.approx(0.2, abs=0.015)
    assert (late == "dagger").sum() / (late == "robot").sum() == pytest.approx(1.0, abs=0.05)  # still 1:1
    assert not any(sampler.draw(rng, 0.9999)[0] == "umi" for _ in range(2000))
    # no decay: the share whatever the progress; UMI alone: nothing to hand its share to
    assert MixtureSampler(trajectories, umi_share=0.4).umi_share_at(1.0) == 0.4
    only_umi = MixtureSampler([Trajectory("umi", 100)], umi_share_decay=1.0)
    assert all(only_umi.draw(rng, 0.99)[0] == "umi" for _ in range(100))
    with pytest.raises(ValueError, match="umi_share_decay"):
        MixtureSampler(trajectories, umi_share=0.4, umi_share_decay=1.5)


def test_dagger_alloc_command():
    out = subprocess.run([sys.executable, "-m", "umi2robot.cli", "dagger-alloc", "--success", "fold=0.9",
                          "--success", "flatten=0.4", "--budget", "50", "--json"], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    rows = json.loads(out.stdout)["subtasks"]
    assert [r["subtask"] for r in rows] == ["fold", "flatten"]
    assert sum(r["trajectories"] for r in rows) == 50 and rows[1]["trajectories"] > rows[0]["trajectories"]
    bad = subprocess.run([sys.executable, "-m", "umi2robot.cli", "dagger-alloc", "--success", "fold"],
                         capture_output=True, text=True)
    assert bad.returncode == 1 and "NAME=RATE" in bad.stderr
