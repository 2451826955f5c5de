"""The cameras' clocks onto the session clock, from the best evidence the session has: a given
offset (timecodes), else a tap both IMUs felt, either refined by the hands' motion; else the motion
alone, and said when it cannot tell (`slam.sync` holds the estimators)."""

from __future__ import annotations

import numpy as np

from slam.sync import clock_offset, impact_offset
from umi2robot.session import Session
from umi2robot.trajectory import SIDES


def align_clocks(session: Session, results: dict) -> tuple[dict, dict, dict]:
    """The other camera's clock (a one-gripper session has none) onto the session clock: from the
    session's given offset where it has one (timecodes), else from an impact both IMUs felt (a tap),
    either refined by the hands' motion; else from the motion alone; only well-posed frames count. Returns (side → offset, report["time_sync"], side →
    events)."""
    sides = [s for s in SIDES if s in session.cameras]
    clock = session.meta.annotation_clock
    offsets, sync, clock_events = {clock: 0.0}, {"method": "none (one camera)"}, {s: [] for s in sides}
    for other in (s for s in sides if s != clock):
        entry = session.camera_entry(other)
        prior = entry.clock_offset if entry.clock_uncertainty is not None else None
        prior_sigma, given = entry.clock_uncertainty, "the given offset"
        offsets[other] = entry.clock_offset
        sync = {"method": "given" if prior is not None else "none (a camera failed)", "given_offset_s": prior,
                "given_uncertainty_s": entry.clock_uncertainty}
        imus = [session.cameras[s].imu for s in (clock, other)]
        impact = impact_offset(*imus) if prior is None and all(i is not None for i in imus) else None
        if impact is not None:
            sync["impacts"] = {"offset_s": impact.offset, "pairings": int(impact.peak), "rival_pairings": int(impact.runner_up),
                               "ambiguous": impact.ambiguous, "uncertainty_s": impact.uncertainty}
            if not impact.ambiguous:  # as good as a timecode: the motion may only refine it
                prior, prior_sigma, given = impact.offset, impact.uncertainty, "the IMUs' common impact (a tap)"
                offsets[other] = prior
                sync.update({"method": given, "uncertainty_s": prior_sigma})
        if results[clock].failure is None and results[other].failure is None:
            tcp = {s: results[s].T_world_cam @ session.cameras[s].calibration.tcp_in_camera
                   for s in sides}
            for s in sides:  # weak views' poses wander: their speeds would correlate with nothing
                if results[s].well_posed is not None:
                    tcp[s][~results[s].well_posed] = np.nan
            estimate = clock_offset(results[clock].timestamps, tcp[clock][:, :3, 3], results[other].timestamps,
                                    tcp[other][:, :3, 3], prior=prior, prior_uncertainty=prior_sigma)
            offsets[other] = estimate.offset
            sync.update({"method": {"correlation": "cross-correlation of the two hands' speed profiles",
                                    "refined": f"{given}, refined by the hands' speed correlation within 3 sigma",
                                    "given": f"{given} (the speed correlation found no clear peak near it)"}
                         [estimate.source], "peak": estimate.peak, "runner_up": estimate.runner_up,
                         "ambiguous": estimate.ambiguous, "uncertainty_s": estimate.uncertainty})
            if prior is None and estimate.ambiguous:
                clock_events[other].append(
                    f"clock offset not trustworthy: the hands' speeds correlate at {estimate.peak:.2f} and "
                    f"{estimate.runner_up:.2f} elsewhere (the hands may not move together); give this camera's "
                    "clock_offset and clock_uncertainty in session.yaml (timecodes), or tap the grippers together "
                    "once while recording (both IMUs feel it)")
        if impact is not None and impact.ambiguous:
            clock_events[other].append(f"the IMUs felt impacts at {int(impact.peak)} instants that pair up as well at another "
                                       "offset: not used for the clock")
    return offsets, sync, clock_events
