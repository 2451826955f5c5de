"""umi2robot.pipeline: one PipelineConfig (file, flags, --set) and its hash in a shard's identity."""

from __future__ import annotations

from pathlib import Path

import pytest

from slam.pipeline import SlamConfig
from umi2robot.config_files import ConfigError
from umi2robot.pipeline import PipelineConfig, load_pipeline_config

EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "pipeline.yaml"


def test_the_example_file_states_the_defaults():
    assert load_pipeline_config(EXAMPLE) == PipelineConfig()


def test_a_file_then_flags_then_set(tmp_path):
    from umi2robot.cli import _pipeline_config

    path = tmp_path / "p.yaml"
    path.write_text("slam: {max_gap: 5, frontend: {max_corners: 300}}\nretarget: {placement: {table_height: 0.8}}\n"
                    "video: {codec: h264}\n")
    config = _pipeline_config(path, ["video.resolution=128"], {"retarget.placement.table_height": 0.9,
                                                                "episodes.min_frames": None})
    assert isinstance(config.slam, SlamConfig) and config.slam.max_gap == 5 and config.slam.frontend.max_corners == 300
    assert config.slam.max_speed == SlamConfig().max_speed  # the rest of the section keeps its default
    assert config.retarget.placement.table_height == 0.9  # the flag over the file
    assert config.episodes.min_frames == 24  # a flag not given leaves the default
    assert (config.video.codec, config.video.resolution) == ("h264", 128)
    again = _pipeline_config(path, ["retarget.placement.table_height=0.7"], {"retarget.placement.table_height": 0.9})
    assert again.retarget.placement.table_height == 0.7  # --set over the flag


@pytest.mark.parametrize("overrides, named", [(["slam.max_gapp=3"], "slam.max_gapp"),
                                              (["video.codec=mpeg2"], "video.codec"),
                                              (["episodes.min_frames=many"], "episodes.min_frames"),
                                              (["retarget.solver.collision_margin=.nan"], "collision_margin"),
                                              (["robot"], "key.path=value")])
def test_a_wrong_setting_is_one_error_naming_it(overrides, named):
    with pytest.raises(ConfigError, match=named.replace(".", r"\.")):
        load_pipeline_config(None, overrides)


def test_the_shard_settings_hash_follows_what_decides_a_shard():
    base = load_pipeline_config(None)
    digest = base.shard_settings()["sha256"]
    assert load_pipeline_config(None, ["slam.max_gap=10"]).shard_settings()["sha256"] == digest  # the default, said
    assert load_pipeline_config(None, ["slam.max_gap=5"]).shard_settings()["sha256"] != digest
    assert load_pipeline_config(None, ["dataset.format=v2.1"]).shard_settings()["sha256"] == digest  # assembly only
    truth = load_pipeline_config(None, ["trajectory=ground_truth"]).shard_settings()
    assert "slam" not in truth  # slam's settings cannot change a ground-truth shard
    assert load_pipeline_config(None, ["trajectory=ground_truth", "slam.max_gap=5"]).shard_settings() == truth


def test_the_convert_verb_takes_a_config_and_refuses_a_wrong_one(tmp_path):
    import subprocess
    import sys

    bad = tmp_path / "bad.yaml"
    bad.write_text("retarget: {placement: {table_heigth: 0.8}}\n")
    run = subprocess.run([sys.executable, "-m", "umi2robot.cli", "convert", str(tmp_path), "--out", str(tmp_path / "ds"),
                          "--config", str(bad)], capture_output=True, text=True, timeout=120)
    assert run.returncode == 1 and "retarget.placement.table_heigth" in run.stderr
    assert not (tmp_path / "ds").exists()
