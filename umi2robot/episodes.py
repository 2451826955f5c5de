"""Cutting a session's 30 Hz grid into training episodes.

An episode is one annotated item ("fold the red shirt") where both hands are tracked and the robot
can follow; lost tracking or an infeasible stretch splits it, and pieces shorter than
`min_frames` are dropped (UMI drops pieces under 24 frames). Without annotations the whole session
is one item with the default task.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from umi2robot.session import Segment
from umi2robot.trajectory import runs


@dataclass(frozen=True)
class EpisodeCut:
    start: int  # first grid frame
    end: int  # one past the last
    task: str

    def __len__(self) -> int:
        return self.end - self.start


@dataclass(frozen=True)
class DroppedPiece:
    start: int
    end: int
    task: str
    reason: str


def cut_episodes(t: np.ndarray, usable: np.ndarray, items: list[Segment], default_task: str,
                 min_frames: int = 24) -> tuple[list[EpisodeCut], list[DroppedPiece]]:
    """Episodes in time order; `usable` marks frames both tracked and feasible."""
    if not items:
        items = [Segment(start=float(t[0]), end=float(t[-1]) + 1.0, text=default_task)]
    cuts, dropped = [], []
    for item in sorted(items, key=lambda s: s.start):
        inside = (t >= item.start) & (t < item.end)
        if not inside.any():
            continue
        for a, b in runs(inside & usable):
            if b - a >= min_frames:
                cuts.append(EpisodeCut(a, b, item.text))
            else:
                dropped.append(DroppedPiece(a, b, item.text, f"{b - a} frames, shorter than {min_frames}"))
        lost = inside & ~usable
        for a, b in runs(lost):
            dropped.append(DroppedPiece(a, b, item.text, "not usable (lost tracking or infeasible)"))
    return cuts, dropped


def step_labels(t: np.ndarray, steps: list[Segment]) -> list[str]:
    """The fine-grained step active at each grid time ("" where none is)."""
    labels = np.full(len(t), "", dtype=object)
    for step in sorted(steps, key=lambda s: s.start):
        labels[(t >= step.start) & (t < step.end)] = step.text
    return labels.tolist()
