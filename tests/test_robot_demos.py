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


STANCE = (0.0, -0.65, float(np.pi / 2))


@pytest.fixture(scope="module")
def corrections(tmp_path_factory):
    from umi2robot.synth.robot_demos import RobotDemoConfig, write_robot_demos

    config = RobotDemoConfig(episodes=0, seconds=6.0, resolution=32, codec="h264", seed=3, garment_shift=(0.05, 0.1),
                             dagger_subtasks=(("grasp", 1), ("lift", 1)), stance=STANCE)
    out = tmp_path_factory.mktemp("corrections") / "dagger"
    write_robot_demos(out, config)
    return config, LeRobotV3(out)


def test_dagger_corrections_of_one_sub_task_each(corrections):
    """Each correction episode is one sub-task's stretch, all operator frames, starting off the
    demonstration and ending on it; the base stands at the given stance; the garment shift is
    drawn from the configured range and recorded."""
    from retarget.pipeline import RetargetConfig, Retargeter
    from retarget.placement import PlacementConfig, planar_pose
    from umi2robot.embodiment import load_embodiment
    from umi2robot.synth.robot_demos import hand_trajectory

    config, ds = corrections
    retargeter = Retargeter(load_embodiment("x2w"), RetargetConfig(placement=PlacementConfig(stance=STANCE)))
    assert [ds.episode(i)["annotation.step"][0] for i in range(len(ds.episodes))] == ["grasp", "lift"]
    for i, meta in enumerate(ds.episodes):
        ep = ds.episode(i)
        assert set(ep["annotation.step"]) == {ep["annotation.step"][0]} and ep["is_intervention"].all()
        assert set(ep["source"]) == {"dagger"}
        shift = meta["umi2robot/garment_shift"]
        assert 0.05 <= shift <= 0.1 and shift == config.shift_for(meta["umi2robot/seed"])
        demo = retargeter.run(hand_trajectory(meta["umi2robot/seed"], 6.0, shift)[0])
        np.testing.assert_allclose(demo.T_world_base, np.broadcast_to(planar_pose(*STANCE, -0.75), demo.T_world_base.shape))
        start = meta["umi2robot/rollout_start_frame"]
        deviation = np.abs(ep["observation.state"][:, :22] - demo.joints[start:start + meta["length"]]).max(axis=1)
        assert deviation[0] > 0.01 and deviation[-1] < 1e-5


def test_robot_demo_settings_are_checked():
    from umi2robot.closed_loop import ClosedLoopConfig
    from umi2robot.synth.robot_demos import RobotDemoConfig

    with pytest.raises(ValueError, match="unknown sub-tasks"):
        RobotDemoConfig(dagger_subtasks=(("fold", 2),))
    with pytest.raises(ValueError, match="garment shift"):
        RobotDemoConfig(garment_shift=(0.0, 0.5))
    with pytest.raises(ValueError, match="one per seed"):
        ClosedLoopConfig(seeds=(1, 2), garment_shifts=(0.0,))
