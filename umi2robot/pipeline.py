"""One session through the stages, and every setting that decides the result in one `PipelineConfig`.

    config = load_pipeline_config("pipeline.yaml", ["retarget.placement.table_height=0.8"])
    session = load_session("session/")
    result = process_session(session, config)        # slam (or ground truth) → retarget, in memory
    write_slam(result.slam, claim_output("slam_out", "slam"))
    write_result(result.retargeted, "retarget_out")

`demo`, `convert` (umi2robot.convert.job, one worker per session) and the single-stage verbs all
go through these functions; nothing a run computed is read back from disk. This module sits on top
of the stages (it imports slam/ and retarget/); see docs/architecture.md.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Literal

import yaml
from pydantic import Field

from retarget.pipeline import RetargetConfig, Retargeter, RetargetResult
from slam.pipeline import SlamConfig, SlamResult, slam_session
from umi2robot.config_files import ConfigError, StrictModel, config_hash, load_config
from umi2robot.embodiment import load_embodiment
from umi2robot.session import Session
from umi2robot.trajectory import BimanualTrajectory, from_ground_truth

__all__ = ["ConfigError", "PipelineConfig", "RunSettings", "SessionFailed", "SessionResult", "load_pipeline_config",
           "process_session", "retarget_trajectory", "session_trajectory"]


class EpisodeSettings(StrictModel):
    min_frames: int = Field(24, ge=2, description="episode pieces (between lost or infeasible stretches) shorter than "
                                                  "this are dropped")
    default_task: str = Field("bimanual manipulation", min_length=1, description="task text for sessions without "
                                                                                   "annotated items")


class VideoSettings(StrictModel):
    codec: Literal["av1", "h264"] = Field("av1", description="av1: what LeRobot writes; h264: faster to encode")
    resolution: int = Field(0, ge=0, description="square image size of the stored videos; 0 keeps the session's")


class DatasetSettings(StrictModel):
    format: Literal["v3", "v2.1"] = Field("v3", description="LeRobot v3.0, or v2.1 (what openpi reads); the shards "
                                                             "are the same, only the assembly differs")


class PipelineConfig(StrictModel):
    """Every setting of session → dataset. The stages' own sections are their config dataclasses
    (slam.config.SlamConfig, retarget.pipeline.RetargetConfig), each field defined and commented
    there once; YAML and `--set` reach any of them by its dotted path."""

    robot: str = Field("x2w", description="a shipped robot (x2w, dualarm) or an embodiment YAML")
    trajectory: Literal["slam", "ground_truth"] = Field(
        "slam", description="where the grippers' poses come from: slam on the wrist videos, or a synthetic "
                            "session's ground_truth/")
    slam: SlamConfig = Field(default_factory=SlamConfig)
    retarget: RetargetConfig = Field(default_factory=RetargetConfig)
    episodes: EpisodeSettings = Field(default_factory=EpisodeSettings)
    video: VideoSettings = Field(default_factory=VideoSettings)
    dataset: DatasetSettings = Field(default_factory=DatasetSettings)

    def shard_settings(self) -> dict:
        """The settings a session's shard depends on: not the dataset's assembly, and not slam's when
        the poses are ground truth. Stored in each shard's identity with their hash."""
        exclude = {"dataset"} | ({"slam"} if self.trajectory == "ground_truth" else set())
        settings = self.model_dump(mode="json", exclude=exclude)
        return {**settings, "sha256": config_hash(settings)}


def load_pipeline_config(path: str | Path | None = None, overrides: list[str] = ()) -> PipelineConfig:
    """A YAML file (None: the defaults) + `key.path=value` overrides, checked; raises ConfigError."""
    return load_config(PipelineConfig, path, overrides)


@dataclass(frozen=True)
class RunSettings:
    """How a run uses the machine; never changes a result (not in the config or its hash)."""

    slam_workers: int = 2  # processes for one session's slam (one camera each)
    verbose: bool = False  # COLMAP's own log lines


class SessionFailed(RuntimeError):
    """A session the pipeline cannot turn into a result; the message is one sentence."""


@dataclass
class SessionResult:
    trajectory: BimanualTrajectory  # on the session clock's 30 Hz grid
    time_offset_s: dict[str, float]  # per camera: add to its own timestamps for session time
    slam: SlamResult | None  # None: the poses are the session's ground truth
    retargeted: RetargetResult


def session_trajectory(session: Session, config: PipelineConfig, run: RunSettings = RunSettings()
                       ) -> tuple[BimanualTrajectory, dict[str, float], SlamResult | None]:
    """(trajectory, per-camera offset to the session clock, slam's result or None for ground truth)."""
    if config.trajectory == "ground_truth":
        truth_dir = session.root / "ground_truth"
        if not (truth_dir / "truth.yaml").exists():
            raise SessionFailed(f"{session.root}: ground-truth poses need a synthetic session's ground_truth/ folder")
        truth = yaml.safe_load((truth_dir / "truth.yaml").read_text())
        offsets = {s: -float(o["camera_minus_session"]) for s, o in truth["clock_offsets"].items()}
        return from_ground_truth(truth_dir), offsets, None
    slam = slam_session(session, config.slam, run.slam_workers, run.verbose)
    if slam.failures:
        raise SessionFailed("slam failed: " + "; ".join(f"{s}: {why}" for s, why in slam.failures.items()))
    return slam.trajectory, slam.time_offset_s, slam


def retargeter_for(config: PipelineConfig) -> Retargeter:
    return Retargeter(load_embodiment(config.robot), config.retarget)


def retarget_trajectory(trajectory: BimanualTrajectory, config: PipelineConfig,
                        retargeter: Retargeter | None = None) -> RetargetResult:
    """Retarget onto config.robot; `retargeter` (from retargeter_for) reuses one robot model across calls."""
    if len(trajectory) < 2:
        raise SessionFailed(f"the trajectory has {len(trajectory)} frame(s); retargeting needs at least 2")
    return (retargeter or retargeter_for(config)).run(trajectory)


def process_session(session: Session, config: PipelineConfig, run: RunSettings = RunSettings(),
                    on_stage: Callable[[str], None] = lambda stage: None, timing: dict | None = None) -> SessionResult:
    """slam (or ground truth) → retarget. on_stage(name) before each; `timing` collects seconds per stage."""
    timing = {} if timing is None else timing
    on_stage("slam")
    t0 = time.perf_counter()
    trajectory, offsets, slam = session_trajectory(session, config, run)
    timing["ground_truth" if slam is None else "slam"] = time.perf_counter() - t0
    on_stage("retarget")
    t0 = time.perf_counter()
    retargeted = retarget_trajectory(trajectory, config)
    timing["retarget"] = time.perf_counter() - t0
    return SessionResult(trajectory, offsets, slam, retargeted)
