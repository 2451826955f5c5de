"""`umi2robot train --config run.yaml [--set key.path=value ...]`: the typed run configuration.

A wrong key or a wrong type is one error naming it (pydantic, extra keys forbidden). Datasets
from elsewhere map their feature keys and camera names onto ours in `keys`; nothing below
assumes the key names of our own writer.
"""

from __future__ import annotations

from pathlib import Path
from typing import Literal, Optional, get_args

from pydantic import Field

from umi2robot.config_files import ConfigError, StrictModel, load_config

__all__ = ["DEVICES", "ConfigError", "Device", "TrainConfig", "load_train_config"]

# where a run trains; the benchmarks' --device choices come from here too
Device = Literal["auto", "cpu", "cuda"]
DEVICES = get_args(Device)


class KeyMap(StrictModel):
    """Where a dataset keeps each thing (LeRobot feature names); None: the dataset does not have it."""

    action: str = "action"
    state: str = "observation.state"
    action_mask: Optional[str] = "mask.action"
    state_mask: Optional[str] = "mask.observation.state"
    subtask: Optional[str] = "annotation.step"
    # model camera slot → the dataset's video key
    cameras: dict[str, str] = Field(default_factory=lambda: {"head": "observation.images.head",
                                                             "left_wrist": "observation.images.left_wrist",
                                                             "right_wrist": "observation.images.right_wrist"})


class DatasetEntry(StrictModel):
    path: str
    source: Literal["robot", "umi", "dagger"]
    keys: KeyMap = Field(default_factory=KeyMap)
    embodiment: Optional[str] = Field(None, description="x2w, an embodiment YAML, or 'generic' (a robot umi2robot has no "
                                      "model of: its own action/state sizes); default: the dataset's robot_type")
    max_episodes: Optional[int] = Field(None, ge=1, description="use only the first N episodes")


class MixtureConfig(StrictModel):
    umi_share: float = Field(0.0, ge=0.0, lt=1.0, description="share of samples drawn from UMI trajectories")
    dagger_to_expert: float = Field(1.0, gt=0.0, description="DAgger : expert ratio by trajectory count")
    subtask_weights: dict[str, float] = Field(default_factory=dict, description="DAgger per-sub-task weights")
    umi_share_decay: float = Field(0.0, ge=0.0, le=1.0, description="the last fraction of the steps over which the UMI "
                                   "share falls linearly to 0 (0: constant)")


class NormalisationConfig(StrictModel):
    low: str = "q01"
    high: str = "q99"
    min_range: float = Field(1e-3, gt=0, description="a dimension whose q99 - q01 is smaller is only centred")
    per_source: bool = Field(True, description="statistics per embodiment and source (DAgger counting as its robot's "
                                               "data); false: one set per embodiment, pooled over its sources (same "
                                               "physical action, same normalised value)")


class ModelSection(StrictModel):
    preset: Literal["tiny", "mini", "small", "paper"] = "tiny"
    backbone: dict = Field(default_factory=dict)
    expert: dict = Field(default_factory=dict)
    flow: dict = Field(default_factory=dict)


class OptimiserConfig(StrictModel):
    lr: float = Field(3e-4, gt=0)
    weight_decay: float = Field(0.01, ge=0)
    warmup_steps: int = Field(20, ge=0)
    schedule: Literal["cosine", "constant"] = "cosine"
    grad_clip: float = Field(1.0, gt=0)


class EvalConfig(StrictModel):
    dataset: Optional[DatasetEntry] = Field(None, description="a held-out dataset evaluated whole (e.g. robot test demos)")
    held_out_episodes: int = Field(2, ge=0, description="last N episodes of each robot dataset, never trained on")
    every: int = Field(0, ge=0, description="evaluate every N steps (0: at the end only)")
    max_frames: int = Field(64, ge=1, description="frames per held-out episode evaluated")


class TrainConfig(StrictModel):
    datasets: list[DatasetEntry] = Field(min_length=1)
    mixture: MixtureConfig = Field(default_factory=MixtureConfig)
    normalisation: NormalisationConfig = Field(default_factory=NormalisationConfig)
    model: ModelSection = Field(default_factory=ModelSection)
    actions: Literal["absolute", "delta"] = Field("absolute", description="what the model predicts: joint targets, or "
                                                  "joint targets relative to the state's joint positions")
    state_blocks: Optional[list[str]] = Field(None, description="the state blocks the model sees (the embodiment's "
                                              "names, e.g. [joint_position, left_ee_pose, right_ee_pose, wheel_position]); "
                                              "the others are masked. Default: all. Velocities and efforts let a policy "
                                              "continue its own motion in closed loop (copycat)")
    state_noise: float = Field(0.0, ge=0.0, description="std of Gaussian noise added to each training sample's "
                               "normalised state (the seen dims; the targets unchanged), so a chunk leans less on "
                               "where the state says the motion already is (0: none)")
    init_from: Optional[str] = Field(None, description="post-training (XR-2's DAgger stage): start from this "
                                     "checkpoint's served weights (its EMA) and its normalisation statistics for the "
                                     "groups it has, with a fresh optimiser and step count; the model settings must match")
    optimiser: OptimiserConfig = Field(default_factory=OptimiserConfig)
    batch_size: int = Field(8, ge=1)
    grad_accumulation: int = Field(1, ge=1)
    steps: int = Field(100, ge=1)
    fps: int = Field(30, ge=1, description="the control rate of the model's action chunks; datasets recorded at "
                                           "another rate are resampled onto it when loaded")
    device: Device = Field("auto", description="where the model trains; auto: a GPU when torch sees one (under "
                                               "torchrun, each rank its LOCAL_RANK's)")
    precision: Literal["fp32", "bf16"] = "fp32"  # bf16: autocast on GPU; CPU runs stay fp32
    ema: Optional[float] = Field(0.99, gt=0, lt=1)
    seed: int = 0
    checkpoint_dir: str = "checkpoints"
    checkpoint_every: int = Field(0, ge=0, description="0: only at the end")
    log_every: int = Field(10, ge=1)
    eval: EvalConfig = Field(default_factory=EvalConfig)
    threads: Optional[int] = Field(None, ge=1, description="torch CPU threads (default: torch's)")


def load_train_config(path: str | Path | None, overrides: list[str] = (), data: dict | None = None) -> TrainConfig:
    """YAML file (or a dict) + `key.path=value` overrides (values parsed as YAML) → TrainConfig."""
    return load_config(TrainConfig, path, overrides, data)
