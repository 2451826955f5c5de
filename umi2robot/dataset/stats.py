"""Feature statistics as LeRobot stores them: min, max, mean, std, count and quantiles q01…q99.

Numeric features get per-dimension statistics; images per-channel statistics of pixel values in
[0, 1] with shape (3, 1, 1), from a subsample of frames. Strings have none.
"""

from __future__ import annotations

import numpy as np

QUANTILES = (0.01, 0.10, 0.50, 0.90, 0.99)


def quantile_name(q: float) -> str:
    return f"q{round(q * 100):02d}"


def array_stats(x: np.ndarray) -> dict[str, np.ndarray]:
    """Statistics over axis 0 of an (N, ...) array."""
    x = np.asarray(x, dtype=np.float64)
    out = {"min": x.min(axis=0), "max": x.max(axis=0), "mean": x.mean(axis=0), "std": x.std(axis=0),
           "count": np.array([len(x)])}
    for q, value in zip(QUANTILES, np.quantile(x, QUANTILES, axis=0)):
        out[quantile_name(q)] = value
    return out


def image_stats(frames: np.ndarray) -> dict[str, np.ndarray]:
    """(N, H, W, 3) uint8 → per-channel statistics with shape (3, 1, 1), values in [0, 1]."""
    pixels = frames.reshape(-1, 3).astype(np.float32) / 255.0
    stats = array_stats(pixels[:: max(1, len(pixels) // 200_000)])
    stats = {k: v.reshape(3, 1, 1) for k, v in stats.items() if k != "count"}
    stats["count"] = np.array([len(frames)])
    return stats


def aggregate(per_episode: list[dict[str, np.ndarray]]) -> dict[str, np.ndarray]:
    """Combine episodes: exact min/max/mean/std; quantiles as the count-weighted mean (LeRobot's rule)."""
    counts = np.array([float(s["count"][0]) for s in per_episode])
    w = counts / counts.sum()
    mean = sum(wi * s["mean"] for wi, s in zip(w, per_episode))
    second = sum(wi * (s["std"] ** 2 + s["mean"] ** 2) for wi, s in zip(w, per_episode))
    out = {"min": np.min([s["min"] for s in per_episode], axis=0), "max": np.max([s["max"] for s in per_episode], axis=0),
           "mean": mean, "std": np.sqrt(np.maximum(second - mean**2, 0.0)), "count": np.array([int(counts.sum())])}
    for q in QUANTILES:
        name = quantile_name(q)
        out[name] = sum(wi * s[name] for wi, s in zip(w, per_episode))
    return out


def time_at_limit(values: np.ndarray, limits: dict[str, np.ndarray]) -> np.ndarray:
    """(D,) fraction of the frames (N, D) within `margin` of `lower` or `upper`; 0 where a dim has no limits.
    Kept beside LeRobot's statistics (its normalisers read only theirs) so a linter need not guess the URDF."""
    near = (values < limits["lower"] + limits["margin"]) | (values > limits["upper"] - limits["margin"])
    return np.where(np.isnan(limits["margin"]), 0.0, near.mean(axis=0)) if len(values) else np.zeros(values.shape[1])


def to_json(stats: dict[str, np.ndarray]) -> dict[str, list]:
    return {k: np.asarray(v).tolist() for k, v in stats.items()}


def from_json(stats: dict[str, list]) -> dict[str, np.ndarray]:
    return {k: np.asarray(v) for k, v in stats.items()}
