"""The offset between two cameras' clocks, from the two hands' speed profiles.

Bimanual demonstrations move both hands together (reach, lift, fold, release), so the speed
profiles of the two TCPs, each on its own camera's clock, correlate best at the clock offset.
"""

from __future__ import annotations

import numpy as np


def speed_profile(t: np.ndarray, positions: np.ndarray, rate: float) -> tuple[float, np.ndarray]:
    """Speed on a uniform grid starting at the first finite sample: (start time, speeds)."""
    ok = np.isfinite(positions).all(axis=1)
    t, p = t[ok], positions[ok]
    grid = np.arange(t[0], t[-1], 1 / rate)
    resampled = np.stack([np.interp(grid, t, p[:, i]) for i in range(3)], axis=1)
    speed = np.linalg.norm(np.gradient(resampled, 1 / rate, axis=0), axis=1)
    kernel = np.hanning(int(rate * 0.2) | 1)
    return float(grid[0]), np.convolve(speed, kernel / kernel.sum(), mode="same")


def clock_offset(t_a, pos_a, t_b, pos_b, rate: float = 100.0) -> tuple[float, float]:
    """Offset (s) to add to clock b to express it on clock a, and the normalised correlation peak."""
    start_a, va = speed_profile(t_a, pos_a, rate)
    start_b, vb = speed_profile(t_b, pos_b, rate)
    va, vb = va - va.mean(), vb - vb.mean()
    n = len(va) + len(vb)
    size = 1 << int(np.ceil(np.log2(n)))
    corr = np.fft.irfft(np.fft.rfft(va, size) * np.conj(np.fft.rfft(vb, size)), size)
    lags = np.concatenate([np.arange(0, len(va)), np.arange(-len(vb) + 1, 0)])
    corr = np.concatenate([corr[: len(va)], corr[size - len(vb) + 1:]])
    k = int(np.argmax(corr))
    shift = float(lags[k])
    if 0 < k < len(corr) - 1:  # parabolic refinement of the peak
        y0, y1, y2 = corr[k - 1], corr[k], corr[k + 1]
        denom = y0 - 2 * y1 + y2
        if denom != 0 and abs(lags[k + 1] - lags[k - 1]) == 2:
            shift += 0.5 * (y0 - y2) / denom
    peak = float(corr[k] / (np.linalg.norm(va) * np.linalg.norm(vb) + 1e-12))
    # va[i] ≈ vb[i - shift]: a-time start_a + i/rate  ↔  b-time start_b + (i - shift)/rate
    return start_a - start_b + shift / rate, peak
