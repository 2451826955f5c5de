"""Compare slam output with a synthetic session's ground truth (evaluation only: no stage reads it).

Errors are computed on the frames slam marks `tracked` (the hard-case figure) unless asked for
all frames; ATE uses its own Umeyama alignment.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import yaml

from umi2robot.geometry import invert, pose7_to_matrix, read_tum, rotation_angle, umeyama
from umi2robot.trajectory import TRACKED, load_trajectory, resample_poses


def _rmse(x: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.asarray(x) ** 2))) if len(x) else float("nan")


def sim3_residuals(est: np.ndarray, ref: np.ndarray) -> tuple[float, np.ndarray]:
    """(scale, per-point distances) of est (N, 3) after the similarity that best maps it onto ref."""
    s, R, t = umeyama(est, ref, with_scale=True)
    return s, np.linalg.norm(s * est @ R.T + t - ref, axis=1)


def evaluate(session_dir: str | Path, slam_dir: str | Path, states: tuple[str, ...] = (TRACKED,)) -> dict:
    session_dir = Path(session_dir)
    estimate = load_trajectory(slam_dir)
    truth_meta = yaml.safe_load((session_dir / "ground_truth/truth.yaml").read_text())
    out, truth_poses, masks = {"grippers": {}}, {}, {}
    for side in estimate.sides:
        t, pose7 = read_tum(session_dir / f"ground_truth/{side}_tcp.tum")
        truth, inside = resample_poses(t, pose7_to_matrix(pose7), estimate.t)
        hand = estimate.hands[side]
        ok = inside & np.isin(hand.state, states)
        if ok.sum() < 3:  # nothing (or too little) in these states to score
            out["grippers"][side] = {"frames_evaluated": int(ok.sum()), "tracked_fraction": float(np.mean(hand.state[inside] == TRACKED))}
            truth_poses[side], masks[side] = truth, ok
            continue
        est, ref = hand.T_world_tcp[ok], truth[ok]
        err = np.linalg.norm(est[:, :3, 3] - ref[:, :3, 3], axis=1)
        _, R, tr = umeyama(est[:, :3, 3], ref[:, :3, 3], with_scale=False)
        aligned = np.linalg.norm(est[:, :3, 3] @ R.T + tr - ref[:, :3, 3], axis=1)
        s_sim, sim3 = sim3_residuals(est[:, :3, 3], ref[:, :3, 3])
        rot = np.degrees(rotation_angle(np.swapaxes(est[:, :3, :3], 1, 2) @ ref[:, :3, :3]))
        ta, ap = np.loadtxt(session_dir / f"ground_truth/{side}_aperture.csv", delimiter=",", skiprows=1).T
        ap_err = hand.aperture[ok] - np.interp(estimate.t[ok], ta, ap)
        out["grippers"][side] = {
            "frames_evaluated": int(ok.sum()), "tracked_fraction": float(np.mean(hand.state[inside] == TRACKED)),
            "ate_abs_rmse_mm": 1000 * _rmse(err), "ate_se3_rmse_mm": 1000 * _rmse(aligned),
            "ate_sim3_rmse_mm": 1000 * _rmse(sim3),
            "rotation_rmse_deg": _rmse(rot), "scale_error_pct": 100 * abs(1 / s_sim - 1) if len(err) > 2 else None,
            "aperture_rmse_mm": 1000 * _rmse(ap_err[np.isfinite(ap_err)]),
            "max_error_mm": 1000 * float(err.max()) if len(err) else float("nan"),
        }
        if hand.position_sigma is not None:  # honest sigmas: the error within 2 of them on (nearly) every frame
            sigma = hand.position_sigma[ok]
            out["grippers"][side].update({"median_position_sigma_mm": 1000 * float(np.nanmedian(sigma)),
                                          "within_2_sigma": float(np.mean(err <= 2 * sigma))})
        truth_poses[side], masks[side] = truth, ok
    if len(estimate.sides) < 2:
        return out  # one gripper: no relative pose, no second clock
    both = masks["left"] & masks["right"]
    rel_est = invert(estimate.hands["left"].T_world_tcp[both]) @ estimate.hands["right"].T_world_tcp[both]
    rel_ref = invert(truth_poses["left"][both]) @ truth_poses["right"][both]
    out["inter_gripper_rmse_mm"] = 1000 * _rmse(np.linalg.norm(rel_est[:, :3, 3] - rel_ref[:, :3, 3], axis=1))
    report = json.loads((Path(slam_dir) / "report.json").read_text())
    true_offset = -truth_meta["clock_offsets"]["right"]["camera_minus_session"]
    out["time_offset_error_ms"] = 1000 * abs(report["time_offset_s"]["right"] - true_offset)
    return out
