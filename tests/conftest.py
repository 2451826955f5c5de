"""Shared fixtures: small synthetic sessions rendered once per test run."""

from __future__ import annotations

import os

import pytest

os.environ.setdefault("OMP_NUM_THREADS", "1")


@pytest.fixture(scope="session")
def small_session(tmp_path_factory):
    """A 2 s, 320x320 session: cheap enough for format and corruption tests."""
    from umi2robot.synth.generate import SynthConfig, synthesize

    return synthesize(tmp_path_factory.mktemp("sessions") / "small", SynthConfig(seed=3, seconds=2.0, resolution=320))


@pytest.fixture(scope="session")
def tag_session(tmp_path_factory):
    """A 3 s, 640x640 session: enough pixels on the 16 mm finger tags and the world tag."""
    from umi2robot.synth.generate import SynthConfig, synthesize

    return synthesize(tmp_path_factory.mktemp("sessions") / "tags", SynthConfig(seed=5, seconds=3.0, resolution=640))
