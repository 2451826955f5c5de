"""Mixing sources for co-training: XR-2's DAgger budget rule and a source → trajectory → frame sampler.

    w = dagger_allocation([0.9, 0.4, 0.7])              # fractions of the DAgger budget per sub-task
    counts = allocate_trajectories(w, budget=200)        # whole trajectories, summing to the budget
    sampler = MixtureSampler(trajectories, umi_share=0.5, subtask_weights={"fold": 2.0})
    source, trajectory, frame = sampler.draw(rng)

DAgger and expert (robot) data are mixed 1:1 by number of *trajectories*, not frames: frame-level
mixing lets long sub-tasks crowd out short ones. UMI data takes a configurable share on top.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

W_MIN, EPSILON, ALPHA = 0.05, 0.05, 1.0  # the paper's defaults


def dagger_allocation(success: list[float] | np.ndarray, w_min: float = W_MIN, epsilon: float = EPSILON,
                      alpha: float = ALPHA) -> np.ndarray:
    """w_i = w_min + (1 − N·w_min)·(1 − s_i + ε)^α / Σ_j (1 − s_j + ε)^α: sums to 1, each ≥ w_min."""
    s = np.asarray(success, dtype=float)
    if s.ndim != 1 or len(s) == 0:
        raise ValueError("give one success rate per sub-task")
    if ((s < 0) | (s > 1)).any() or not np.isfinite(s).all():
        raise ValueError(f"success rates must lie in [0, 1], got {s.tolist()}")
    if alpha < 0 or epsilon <= 0:
        raise ValueError("alpha must be ≥ 0 and epsilon > 0")
    if not 0 <= w_min * len(s) <= 1:
        raise ValueError(f"w_min = {w_min} leaves nothing to share among {len(s)} sub-tasks (N·w_min must be ≤ 1)")
    demand = (1 - s + epsilon) ** alpha
    return w_min + (1 - len(s) * w_min) * demand / demand.sum()


def allocate_trajectories(fractions: np.ndarray, budget: int) -> np.ndarray:
    """Whole trajectory counts summing to `budget` (largest remainders get the leftovers)."""
    raw = np.asarray(fractions, float) * budget
    counts = np.floor(raw).astype(int)
    leftover = budget - counts.sum()
    counts[np.argsort(-(raw - counts), kind="stable")[:leftover]] += 1
    return counts


@dataclass(frozen=True)
class Trajectory:
    source: str  # robot / umi / dagger
    length: int  # frames
    subtask: str = ""
    key: object = None  # whatever the loader needs to find it (dataset, episode index)


class MixtureSampler:
    """Draw (source, trajectory, frame): sources by share, trajectories uniformly within a source
    (DAgger: weighted by sub-task), frames uniformly within the trajectory.

    umi_share_decay: over that last fraction of training the UMI share falls linearly to 0, so a
    run co-trains and then ends on the robot's own data at the same compute (0: the share is constant)."""

    def __init__(self, trajectories: list[Trajectory], umi_share: float = 0.0, dagger_to_expert: float = 1.0,
                 subtask_weights: dict[str, float] | None = None, umi_share_decay: float = 0.0):
        self.by_source = {s: [t for t in trajectories if t.source == s] for s in ("robot", "dagger", "umi")}
        if not 0 <= umi_share < 1:
            raise ValueError("umi_share must lie in [0, 1)")
        if not 0 <= umi_share_decay <= 1:
            raise ValueError("umi_share_decay must lie in [0, 1]")
        self.present = {s for s, ts in self.by_source.items() if ts}
        if not self.present:
            raise ValueError("no trajectories to sample from")
        self.umi_share, self.dagger_to_expert, self.umi_share_decay = umi_share, dagger_to_expert, umi_share_decay
        self.sources = [s for s in ("robot", "dagger", "umi") if self._shares(umi_share)[s] > 0]
        weights = subtask_weights or {}
        self.trajectory_p = {}
        for s in self.sources:
            w = np.array([weights.get(t.subtask, 1.0) if s == "dagger" else 1.0 for t in self.by_source[s]], float)
            self.trajectory_p[s] = w / w.sum()

    def _shares(self, umi_share: float) -> dict[str, float]:
        present = self.present
        shares = {"umi": umi_share if "umi" in present else 0.0}
        rest = 1 - shares["umi"]
        if {"robot", "dagger"} <= present:  # 1:1 by trajectory count (dagger_to_expert = 1)
            shares["dagger"] = rest * self.dagger_to_expert / (1 + self.dagger_to_expert)
            shares["robot"] = rest - shares["dagger"]
        else:
            for s in ("robot", "dagger"):
                shares[s] = rest if s in present else 0.0
        if "umi" in present and not ({"robot", "dagger"} & present):
            shares["umi"] = 1.0
        return shares

    def umi_share_at(self, progress: float) -> float:
        """The UMI share at this fraction of training (0 at the start, 1 at the end)."""
        if self.umi_share_decay == 0:
            return self.umi_share
        return self.umi_share * float(np.clip((1 - progress) / self.umi_share_decay, 0, 1))

    def source_probabilities(self, progress: float) -> np.ndarray:
        """P(source) for `self.sources` at this fraction of training."""
        shares = self._shares(self.umi_share_at(progress))
        total = sum(shares.values())
        return np.array([shares[s] / total for s in self.sources])

    def draw(self, rng: np.random.Generator, progress: float = 0.0) -> tuple[str, Trajectory, int]:
        source = self.sources[rng.choice(len(self.sources), p=self.source_probabilities(progress))]
        pool = self.by_source[source]
        trajectory = pool[rng.choice(len(pool), p=self.trajectory_p[source])]
        return source, trajectory, int(rng.integers(trajectory.length))
