"""slam's settings, one dataclass (a section of umi2robot.pipeline.PipelineConfig: `slam.<field>`)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from slam.frontend import FrontendConfig
from slam.mapping import MappingConfig


@dataclass(frozen=True)
class SlamConfig:
    """What decides a trajectory; how many processes compute it does not belong here."""

    frontend: FrontendConfig = field(default_factory=FrontendConfig)
    mapping: MappingConfig = field(default_factory=MappingConfig)
    tag_refinements: int = 80  # world-tag sightings per camera refined on their edges (spread over the video)
    max_gap: int = 10  # frames: longer gaps in tracking are lost, shorter ones interpolated
    max_inertial_gap: int = 30  # frames: gaps up to this long are bridged by the IMU where there is one (interpolated)
    max_speed: float = 4.0  # m/s: a pose implying more than this is rejected as a bad localisation
    min_joint_fraction: float = 0.5  # of a camera's keyframes the joint map must pose to count it in
    # m: a posed frame whose TCP position sigma (slam.uncertainty) is over this is `uncertain`, not
    # `tracked`, and left out of the clock estimate: 2 sigma = 10 mm, the most a tracked frame may be off
    max_tracked_sigma: float = 0.005
    uncertain_margin: int = 6  # frames either side of an uncertain stretch that are uncertain too
    min_readout: float = 0.003  # s: a rolling-shutter readout under this is left uncorrected (slam.shutter)
    # rad: a frame's rotation this far from the gyro's (and 3x the camera's typical) is a wrong pose
    min_gyro_disagreement: float = float(np.radians(0.3))
    fps: float = 30.0


