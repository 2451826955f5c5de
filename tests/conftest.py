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


@pytest.fixture
def dualarm_with_mimic_finger(tmp_path):
    """A copy of the shipped DualArm whose left hand has a second finger, a URDF <mimic> of the
    gripper joint (multiplier -1): the YAML unchanged, so the follower must be recognised, not listed."""
    import shutil

    from umi2robot.embodiment import ASSETS

    folder = tmp_path / "dualarm"
    shutil.copytree(ASSETS / "dualarm", folder)
    urdf = folder / "dualarm.urdf"
    finger = ('<link name="left_fingertip"/><joint name="left_finger_2_joint" type="prismatic">'
              '<parent link="left_hand"/><child link="left_fingertip"/><origin xyz="0 0 -0.1" rpy="0 0 0"/>'
              '<axis xyz="0 1 0"/><limit velocity="0.2" effort="60" lower="-0.045" upper="0"/>'
              '<mimic joint="left_gripper" multiplier="-1" offset="0"/></joint>')
    urdf.write_text(urdf.read_text().replace("</robot>", finger + "</robot>"))
    return folder
