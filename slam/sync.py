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
    uncertainty: float = float("nan")  # s, 1 sigma (slam.sync.lag_sigma; the given one where that is kept)


def speed_profile(t: np.ndarray, positions: np.ndarray, rate: float) -> tuple[float, np.ndarray]:
    """Speed on a uniform grid starting at the first finite sample: (start time, speeds)."""
    ok = np.isfinite(positions).all(axis=1)
    t, p = t[ok], positions[ok]
    grid = np.arange(t[0], t[-1], 1 / rate)
    # each frame-to-frame speed belongs to the middle of its interval: resampling the positions first
    # would date it to the interval's end, by an amount that depends on the frames' phase
    middle = 0.5 * (t[1:] + t[:-1])
    speed = np.interp(grid, middle, np.linalg.norm(np.diff(p, axis=0), axis=1) / np.diff(t))
    kernel = np.hanning(int(rate * 0.2) | 1)
    return float(grid[0]), np.convolve(speed, kernel / kernel.sum(), mode="same")


def clock_offset(t_a, pos_a, t_b, pos_b, rate: float = 100.0, prior: float | None = None,
                 prior_uncertainty: float | None = None, separation: float = 0.5, min_peak: float = 0.5,
                 max_runner_up: float = 0.85, motion_time: float = 0.5) -> ClockEstimate:
    """The offset of clock b onto clock a. With a prior (an offset known to ± prior_uncertainty) only
    lags within 3 of its sigmas (and at least 2 samples) are searched. Ambiguous: a lag `separation`
    s away reaches `max_runner_up` of the peak, or the peak is below what unrelated motions reach by
    chance over a clip this short: `min_peak`, or 2 / sqrt(n) for n = overlap / `motion_time`
    independent stretches (0.82 for 3 s, 0.5 from 8 s on). A prior is then kept. The uncertainty is
    the fitted lag's (lag_sigma), which cannot see a peak that is confidently wrong (hands taking
    turns): that is what `ambiguous` and a given offset are for."""
    if min(np.isfinite(pos_a).all(axis=1).sum(), np.isfinite(pos_b).all(axis=1).sum()) < 2:
        return ClockEstimate(prior if prior is not None else 0.0, 0.0, 0.0, "given", True,  # nothing to correlate
                             prior_uncertainty if prior is not None and prior_uncertainty else float("nan"))
    start_a, va = speed_profile(t_a, pos_a, rate)
    start_b, vb = speed_profile(t_b, pos_b, rate)
    va, vb = va - va.mean(), vb - vb.mean()
    n = len(va) + len(vb)
    size = 1 << int(np.ceil(np.log2(n)))
    cross = np.fft.irfft(np.fft.rfft(va, size) * np.conj(np.fft.rfft(vb, size)), size)
    lags = np.arange(-len(vb) + 1, len(va))  # in order, so the peak's neighbours (its refinement) are its neighbours
    cross = np.concatenate([cross[size - len(vb) + 1:], cross[: len(va)]])
    corr = cross / (np.linalg.norm(va) * np.linalg.norm(vb) + 1e-12)  # finds the peak: a short overlap scores low
    local = _overlap_correlation(va, vb, lags, cross)  # dates it (see there)
    offsets = start_a - start_b + lags / rate  # va[i] ≈ vb[i - lag]
    allowed = np.ones(len(corr), bool)
    if prior is not None:
        window = max(3 * (prior_uncertainty or 0.0), 2 / rate)
        allowed = np.abs(offsets - prior) <= window
        if not allowed.any():
            return ClockEstimate(prior, 0.0, 0.0, "given", True, prior_uncertainty or float("nan"))
    k = int(np.flatnonzero(allowed)[np.argmax(corr[allowed])])
    inside = 0 < k < len(corr) - 1 and allowed[k - 1] and allowed[k + 1]  # a peak, not the window's edge
    near = allowed & (np.abs(lags - lags[k]) <= separation * rate / 4)
    j = int(np.flatnonzero(near)[np.argmax(local[near])])
    shift = float(lags[j])
    if 0 < j < len(local) - 1:  # parabolic refinement of the peak
        y0, y1, y2 = local[j - 1], local[j], local[j + 1]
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
    sigma = lag_sigma(va, vb, shift, int(round(motion_time * rate))) / rate
    if prior is None:
        return ClockEstimate(offset, peak, runner_up, "correlation", ambiguous, sigma)
    if ambiguous or not inside:
        return ClockEstimate(prior, peak, runner_up, "given", True, prior_uncertainty or float("nan"))
    if prior_uncertainty:  # the two estimates combined by their uncertainties: a tap's 1 ms is not replaced by 7 ms
        w_prior, w_motion = 1 / prior_uncertainty ** 2, 1 / sigma ** 2
        offset = (w_prior * prior + w_motion * offset) / (w_prior + w_motion)
        sigma = float(1 / np.sqrt(w_prior + w_motion))
    return ClockEstimate(offset, peak, runner_up, "refined", False, sigma)


def _overlap_correlation(va: np.ndarray, vb: np.ndarray, lags: np.ndarray, cross: np.ndarray) -> np.ndarray:
    """The correlation at each lag over that lag's own overlap (its means and norms). The whole-clip
    normalisation favours the lag with the longer overlap on a flat peak: 2 ms of bias on our
    sessions, none this way. Lags overlapping less than half the shorter clip get 0."""
    lo, hi = np.maximum(0, lags), np.minimum(len(va), len(vb) + lags)
    count = np.maximum(hi - lo, 1)
    sa, saa = np.concatenate([[0], np.cumsum(va)]), np.concatenate([[0], np.cumsum(va * va)])
    sb, sbb = np.concatenate([[0], np.cumsum(vb)]), np.concatenate([[0], np.cumsum(vb * vb)])
    sum_a, sum_aa = sa[hi] - sa[lo], saa[hi] - saa[lo]
    sum_b, sum_bb = sb[hi - lags] - sb[lo - lags], sbb[hi - lags] - sbb[lo - lags]
    spread = np.sqrt(np.maximum((sum_aa - sum_a ** 2 / count) * (sum_bb - sum_b ** 2 / count), 1e-24))
    return np.where(hi - lo >= min(len(va), len(vb)) / 2, (cross - sum_a * sum_b / count) / spread, 0.0)


def lag_sigma(va: np.ndarray, vb: np.ndarray, lag: float, block: int) -> float:
    """1 sigma (samples) of the lag between speed profiles va[i] ~ g vb[i - lag]. Linearised, a lag
    error d leaves va - g vb(lag) = -g vb' d + noise, so d is a least-squares fit on the slope
    vb'; its variance is taken with the residuals summed over `block`-sample stretches
    (heteroscedastic and correlated in time: the noise of a still stretch carries no timing, and
    neighbouring samples share their smoothing), var = sum_blocks (sum slope r)^2 / (sum slope^2)^2."""
    x = np.arange(len(va)) - lag
    ok = (x >= 0) & (x <= len(vb) - 1)
    b = np.interp(x[ok], np.arange(len(vb)), vb)
    a = va[ok]
    gain = float(a @ b) / max(float(b @ b), 1e-12)
    slope = gain * np.gradient(b)
    information = float(slope @ slope)
    if len(a) < 2 * block or gain <= 0 or information <= 0:
        return float("inf")
    sums = np.add.reduceat(slope * (a - gain * b), np.arange(0, len(a), block))
    return float(np.sqrt(np.sum(sums ** 2)) / information)


def impacts(imu: np.ndarray, window: float = 0.25, threshold: float = 30.0, min_noise: float = 0.02,
            min_peak: float = 10.0, same: float = 0.05) -> list[tuple[float, float]]:
    """Sharp impacts in one IMU (a tap, a knock): (time, peak m/s^2) where the accelerometer's vector
    leaves its running median (over `window` s, which hand motion follows and an impact does not) by
    more than `threshold` x the white-noise level (the median deviation, at least `min_noise`: a
    quantised accelerometer at rest can show none) and by `min_peak` (two grippers tapped together:
    tens of m/s^2 for ~10 ms; a hand's quickest changes of motion stayed under 5 in our sessions).
    Flagged samples closer than `same` s are one impact; its time is the centroid of its energy, so
    it falls between samples."""
    from scipy.ndimage import median_filter

    t = imu[:, 0]
    size = max(3, int(round(window / float(np.median(np.diff(t))))) | 1)
    jump = np.linalg.norm(imu[:, 1:4] - median_filter(imu[:, 1:4], size=(size, 1), mode="nearest"), axis=1)
    noise = max(1.4826 * float(np.median(jump)), min_noise)
    flagged = np.flatnonzero(jump > max(threshold * noise, min_peak))
    events = []
    for group in np.split(flagged, np.flatnonzero(np.diff(t[flagged]) >= same) + 1) if len(flagged) else []:
        near = np.arange(max(group[0] - 2, 0), min(group[-1] + 3, len(t)))
        energy = jump[near] ** 2
        events.append((float(np.sum(t[near] * energy) / np.sum(energy)), float(jump[near].max())))
    return events


def impact_offset(imu_a: np.ndarray, imu_b: np.ndarray, tolerance: float = 0.01, max_ratio: float = 3.0,
                  min_pairings: int = 2) -> ClockEstimate | None:
    """The offset of clock b onto clock a from impacts both IMUs felt at the same instants (the
    grippers tapped together, twice: evidence that needs no common motion). Each pairing of an
    impact in a with one in b of similar strength (within `max_ratio`: one collision, equal and
    opposite) proposes an offset; the one most pairings agree on (within `tolerance` s) wins, if at
    least `min_pairings` do (one knock in each hand, seconds apart, pairs up just as well: two taps
    at one offset do not happen by chance). None without such an offset; ambiguous when another is
    as well supported. 1 sigma: each impact's time is good to a sample interval / sqrt(12), averaged
    over the pairings."""
    a, b = impacts(imu_a), impacts(imu_b)
    proposals = np.array([ta - tb for ta, pa in a for tb, pb in b if max(pa, pb) <= max_ratio * min(pa, pb)])
    if not len(proposals):
        return None
    support = np.array([np.sum(np.abs(proposals - p) <= tolerance) for p in proposals])
    agree = np.abs(proposals - proposals[np.argmax(support)]) <= tolerance
    if agree.sum() < min_pairings:
        return None
    rivals = support[~agree]
    dt = max(float(np.median(np.diff(imu_a[:, 0]))), float(np.median(np.diff(imu_b[:, 0]))))
    ambiguous = bool(len(rivals) and rivals.max() >= agree.sum())
    return ClockEstimate(float(proposals[agree].mean()), float(agree.sum()), float(rivals.max()) if len(rivals) else 0.0,
                         "impact", ambiguous, dt * np.sqrt(2 / 12 / agree.sum()))
