"""What happened to one gripper, in sentences for report.json: stretches lost or interpolated,
weakly localised, without the world tag, or without an aperture measurement."""

from __future__ import annotations

import numpy as np

from umi2robot.trajectory import INTERPOLATED, LOST, UNCERTAIN, frame_interval, runs


def _span(t: np.ndarray, a: int, b: int) -> str:
    return f"{t[a]:.2f}-{t[b - 1]:.2f} s ({b - a} frames)"


def _short_gaps(flags: np.ndarray, longest: int) -> np.ndarray:
    """The gaps of at most `longest` frames between two flagged runs: one stretch, said once."""
    gaps = np.zeros(len(flags), bool)
    for a, b in runs(~flags):
        if 0 < a and b < len(flags) and b - a <= longest:
            gaps[a:b] = True
    return gaps


def gripper_events(grid: np.ndarray, states: np.ndarray, times: np.ndarray, inliers: np.ndarray | None,
                   world_seen: np.ndarray | None, aperture_measured: np.ndarray, sigma: np.ndarray | None = None,
                   max_sigma: float = np.inf, weak_inliers: int = 40, min_seconds: float = 0.5,
                   world_tag_seconds: float = 5.0) -> list[str]:
    """grid/states: the output grid and its tracking states; times: the camera's own frames on the
    session clock, with per-frame PnP inliers, world-tag sightings and aperture measurements.
    Stretches shorter than min_seconds are not worth a sentence; the world tag leaves the view in
    every demonstration, so only absences longer than world_tag_seconds are. sigma: the grid's
    position sigma (m); the `uncertain` stretches (over max_sigma) are said with their worst."""
    out = []
    recording = (grid >= times[0]) & (grid <= times[-1]) if len(times) else np.zeros(len(grid), bool)
    for a, b in runs((states == LOST) & ~recording):
        out.append(f"outside this camera's recording (no video there): {_span(grid, a, b)}")
    for state, what in ((LOST, "lost (no pose)"), (INTERPOLATED, "interpolated across a tracking gap")):
        for a, b in runs((states == state) & recording):
            out.append(f"{what}: {_span(grid, a, b)}")
    uncertain = states == UNCERTAIN
    for a, b in runs(uncertain | _short_gaps(uncertain, int(round(min_seconds / frame_interval(grid))))):
        worst = np.nanmax(sigma[a:b][uncertain[a:b]]) if np.isfinite(sigma[a:b][uncertain[a:b]]).any() else np.nan
        size = f"up to {1000 * worst:.0f} mm" if np.isfinite(worst) else "not estimated"
        out.append(f"uncertain pose (position sigma {size}, over the {1000 * max_sigma:.0f} mm a tracked frame may "
                   f"have; a weak view): {_span(grid, a, b)}, {int(uncertain[a:b].sum())} of them uncertain")
    fps = 1 / frame_interval(times)
    shortest = max(1, int(round(min_seconds * fps)))
    if inliers is not None:
        for a, b in runs((inliers > 0) & (inliers < weak_inliers)):
            if b - a >= shortest:
                out.append(f"weakly localised (as few as {int(inliers[a:b].min())} PnP inliers, textureless or fast "
                           f"view): {_span(times, a, b)}")
    if world_seen is not None and world_seen.any():
        for a, b in runs(~world_seen):
            if b - a >= world_tag_seconds * fps:
                out.append(f"world tag not seen: {_span(times, a, b)}")
    elif world_seen is not None:
        out.append("world tag never seen: no table frame; the world frame and scale are whatever else gave them "
                   "(scale_source)")
    if not aperture_measured.any():
        out.append("finger tags never seen: no aperture measured (left empty, never made up)")
        return out
    for a, b in runs(~aperture_measured):
        if b - a >= shortest:
            out.append(f"finger tags not seen, aperture interpolated: {_span(times, a, b)}")
    return out


def imu_events(stats: dict, max_bias: float = 1.0, max_disagreement: float = 0.01, sigmas: float = 1.5) -> list[str]:
    """Calibration checks from the IMU. A visual-inertial fit that needs an implausible accelerometer
    bias fits a wrong model (MEMS biases stay well under 1 m/s²). The IMU's scale and the world tag's
    disagreeing by more than 1 % and 1.5 sigma means the map is metric in neither: intrinsics of
    another unit give 1.4-2.5 % on our renderer (0.8 % focal, 4 px principal point), a correct
    calibration under 0.5 %."""
    out = []
    bias = stats.get("imu_accel_bias")
    if bias is not None and np.linalg.norm(bias) > max_bias:
        out.append(f"the IMU fit needs an accelerometer bias of {np.linalg.norm(bias):.1f} m/s² (a real one is under "
                   f"{max_bias:g}): T_cam_imu or the intrinsics are likely not this camera's, so the IMU's scale "
                   f"(±{100 * stats.get('imu_scale_uncertainty', float('nan')):.0f} %) and gravity are not to be trusted")
    agreement = stats.get("scale_agreement_imu_vs_tag")
    if agreement is not None:
        sigma = float(np.hypot(stats.get("imu_scale_uncertainty", 0.0), stats.get("scale_uncertainty", 0.0)))
        if abs(agreement) > max(max_disagreement, sigmas * sigma):
            out.append(f"the IMU and the world tag disagree on scale by {100 * agreement:+.1f} % (± {100 * sigma:.1f} %): "
                       "this camera's intrinsics (or T_cam_imu, or the tag's size) are likely off; positions may be "
                       "several mm wrong and the aperture too")
    return out


def exposure_events(brightness: np.ndarray, max_ratio: float = 1.3) -> list[str]:
    """A camera whose image brightness swings (auto exposure, or the light changing) is said: the
    tracker sees each frame at the first one's mean brightness, and the swing is worth knowing when
    its figures are read. Ratio of the brighter to the darker 2nd percentile."""
    if len(brightness) < 2:
        return []
    low, high = np.percentile(brightness, [2, 98])
    ratio = high / max(low, 1.0)
    if ratio <= max_ratio:
        return []
    return [f"image brightness swings {ratio:.1f}x (auto exposure or changing light; tracked at a normalised "
            "brightness)"]
