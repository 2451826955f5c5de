"""synth-robot: X2W demos and DAgger rollouts written as a LeRobot dataset with consistent contents."""

from __future__ import annotations

import numpy as np
import pytest

from umi2robot.dataset import LeRobotV3


@pytest.fixture(scope="module")
def demos(tmp_path_factory):
    from umi2robot.synth.robot_demos import RobotDemoConfig, write_robot_demos

    out = tmp_path_factory.mktemp("robot") / "demos"
    write_robot_demos(out, RobotDemoConfig(episodes=1, dagger_rollouts=1, seconds=6.0, resolution=64, codec="av1",
                                           seed=2))
    return LeRobotV3(out)


def test_demo_features_and_sources(demos):
    assert demos.video_keys == ["observation.images.head", "observation.images.left_wrist",
                                "observation.images.right_wrist"]
    sources = [demos.episode(i)["source"][0] for i in range(len(demos.episodes))]
    assert "robot" in sources and sources[-1] == "dagger"
    for i, e in enumerate(demos.episodes):
        ep = demos.episode(i)
        assert ep["action"].shape == (e["length"], 25) and ep["observation.state"].shape == (e["length"], 89)
        assert ep["mask.observation.state"].all() and e["tasks"][0].startswith("fold the")
        head = demos.video_frames("observation.images.head", i)
        assert head.shape == (e["length"], 64, 64, 3) and head.std() > 10  # a rendered scene, not a blank


def test_dagger_rollout_alternates_policy_and_human_segments(demos):
    from umi2robot.embodiment import load_embodiment

    emb = load_embodiment("x2w")
    ep = demos.episode(len(demos.episodes) - 1)
    human = ep["is_intervention"].astype(bool)
    switches = np.flatnonzero(np.diff(human.astype(int)))
    assert not human[0] and len(switches) >= 3  # policy first, then human, policy, human...
    assert 0.2 < human.mean() < 0.6
    # the human segment brings the drifting arm back: compare with the same rollout seed's demo motion
    from retarget.pipeline import Retargeter
    from umi2robot.synth.robot_demos import hand_trajectory

    seed = demos.episodes[-1]["umi2robot/seed"]
    trajectory, _, _ = hand_trajectory(seed, 6.0)
    reference = Retargeter(emb).run(trajectory).joints
    q = ep["observation.state"][:, :22]
    start = demos.episodes[-1]["umi2robot/rollout_start_frame"]
    deviation = np.abs(q - reference[start:start + len(q)]).max(axis=1)
    end_of_policy = switches[0]  # last policy frame before the first intervention (episode frames)
    end_of_human = switches[1]
    assert deviation[end_of_policy] > 0.02
    assert deviation[end_of_human] < 0.25 * deviation[end_of_policy]
