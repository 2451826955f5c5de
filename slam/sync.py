"""The offset between two cameras' clocks, from the two hands' speed profiles.

Bimanual demonstrations often move both hands together (reach, lift, fold, release), so the speed
profiles of the two TCPs, each on its own camera's clock, correlate best at the clock offset. When
the hands take turns, or one steadies while the other works, they do not: another lag correlates
about as well, and the estimate says it is ambiguous instead of guessing. A session that knows its
offset (timecodes) gives it with its uncertainty; the correlation then only refines it inside that
window, and keeps it where the window holds no clear peak.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class ClockEstimate:
    offset: float  # s to add to clock b to express it on clock a
    peak: float  # normalised correlation at the chosen lag
    runner_up: float  # best normalised correlation ≥ `separation` away from it (0 when none)
    source: str  # what the offset is: "correlation", "refined" (a given offset, refined) or "given"
    ambiguous: bool  # another lag correlates nearly as well (or the peak is weak): not to be trusted


def speed_profile(t: np.ndarray, positions: np.ndarray, rate: float) -> tuple[float, np.ndarray]:
    """Speed on a uniform grid starting at the first finite sample: (start time, speeds)."""
    ok = np.isfinite(positions).all(axis=1)
    t, p = t[ok], positions[ok]
    grid = np.arange(t[0], t[-1], 1 / rate)
    resampled = np.stack([np.interp(grid, t, p[:, i]) for i in range(3)], axis=1)
    speed = np.linalg.norm(np.gradient(resampled, 1 / rate, axis=0), axis=1)
    kernel = np.hanning(int(rate * 0.2) | 1)
    return float(grid[0]), np.convolve(speed, kernel / kernel.sum(), mode="same")


def clock_offset(t_a, pos_a, t_b, pos_b, rate: float = 100.0, prior: float | None = None,
                 prior_uncertainty: float | None = None, separation: float = 0.5, min_peak: float = 0.5,
                 max_runner_up: float = 0.85, motion_time: float = 0.5) -> ClockEstimate:
    """The offset of clock b onto clock a. With a prior (an offset known to ± prior_uncertainty) only
    lags within 3 of its sigmas (and at least 2 samples) are searched. Ambiguous: a lag `separation`
    s away reaches `max_runner_up` of the peak, or the peak is below what unrelated motions reach by
    chance over a clip this short: `min_peak`, or 2 / sqrt(n) for n = overlap / `motion_time`
    independent stretches (0.82 for 3 s, 0.5 from 8 s on). A prior is then kept."""
    if min(np.isfinite(pos_a).all(axis=1).sum(), np.isfinite(pos_b).all(axis=1).sum()) < 2:
        return ClockEstimate(prior if prior is not None else 0.0, 0.0, 0.0, "given", True)  # nothing to correlate
    start_a, va = speed_profile(t_a, pos_a, rate)
    start_b, vb = speed_profile(t_b, pos_b, rate)
    va, vb = va - va.mean(), vb - vb.mean()
    n = len(va) + len(vb)
    size = 1 << int(np.ceil(np.log2(n)))
    corr = np.fft.irfft(np.fft.rfft(va, size) * np.conj(np.fft.rfft(vb, size)), size)
    lags = np.arange(-len(vb) + 1, len(va))  # in order, so the peak's neighbours (its refinement) are its neighbours
    corr = np.concatenate([corr[size - len(vb) + 1:], corr[: len(va)]])
    corr = corr / (np.linalg.norm(va) * np.linalg.norm(vb) + 1e-12)
    offsets = start_a - start_b + lags / rate  # va[i] ≈ vb[i - lag]
    allowed = np.ones(len(corr), bool)
    if prior is not None:
        window = max(3 * (prior_uncertainty or 0.0), 2 / rate)
        allowed = np.abs(offsets - prior) <= window
        if not allowed.any():
            return ClockEstimate(prior, 0.0, 0.0, "given", True)
    k = int(np.flatnonzero(allowed)[np.argmax(corr[allowed])])
    shift = float(lags[k])
    if 0 < k < len(corr) - 1:  # parabolic refinement of the peak
        y0, y1, y2 = corr[k - 1], corr[k], corr[k + 1]
        denom = y0 - 2 * y1 + y2
        if denom != 0:
            shift += 0.5 * (y0 - y2) / denom
    peak = float(corr[k])
    far = allowed & (np.abs(offsets - offsets[k]) >= separation)
    runner_up = float(max(corr[far].max(), 0.0)) if far.any() else 0.0
    overlap = min(len(va), len(vb)) / rate
    chance = max(min_peak, 2.0 / np.sqrt(max(overlap / motion_time, 1.0)))
    ambiguous = bool(peak < chance or runner_up >= max_runner_up * peak)
    offset = start_a - start_b + shift / rate
    if prior is None:
        return ClockEstimate(offset, peak, runner_up, "correlation", ambiguous)
    if ambiguous:
        return ClockEstimate(prior, peak, runner_up, "given", True)
    return ClockEstimate(offset, peak, runner_up, "refined", False)
