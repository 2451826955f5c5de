"""DAgger from a policy's own rollouts: where the operator takes over, and the correction synth-robot writes from there."""

from __future__ import annotations

import numpy as np
import pytest

K = 16  # chunk length of the scripted policies


@pytest.fixture(scope="module")
def demonstration():
    from retarget.pipeline import Retargeter
    from umi2robot.closed_loop import ClosedLoopConfig, references
    from umi2robot.embodiment import load_embodiment

    config = ClosedLoopConfig(seeds=(99000, 99001), seconds=6.0, resolution=32)
    return config, references(config, Retargeter(load_embodiment("x2w")))


def hold(observation, prefix):
    """Holds the joints where they are: a policy that has not learnt to move."""
    return np.tile(np.concatenate([observation["state"][:22], np.zeros(3)]), (K, 1))


class LateDrift:
    """The demonstration's actions with the left arm drifting off 0.5 mrad a joint a frame from the
    sub-task's start: under the 5 cm patience in a short sub-task, and furthest off on its last frame."""

    def __init__(self, refs):
        from umi2robot.closed_loop import ReplayPolicy
        from umi2robot.embodiment import load_embodiment

        emb = load_embodiment("x2w")
        self.replay, self.refs = ReplayPolicy(refs), refs
        self.arm = [emb.joints.index(j) for j in emb.spec.groups["left_arm"]]

    def __call__(self, observation, prefix):
        chunk = self.replay(observation, prefix).copy()
        n = observation["step"]
        start = next(a for a, b, _ in self.refs[observation["episode"]].subtasks if a <= n < b)
        chunk[:, self.arm] += 5e-4 * (n - start + 1 + np.arange(len(chunk)))[:, None]
        return chunk


def test_takeover_where_the_policy_strays(demonstration, tmp_path):
    from umi2robot.closed_loop import ReplayPolicy
    from umi2robot.dataset import LeRobotV3
    from umi2robot.interventions import collect_takeovers
    from umi2robot.synth.robot_demos import RobotDemoConfig, write_robot_demos

    config, refs = demonstration
    replayed = collect_takeovers(ReplayPolicy(refs), config, {"lift": 2}, refs=refs)
    assert [t.seed for t in replayed] == [99000, 99001]
    for t in replayed:  # the demonstration itself never strays: taken over where it is furthest, within the
        # judge's tolerance (the runtime's first chunks are timed on a delay estimate still settling)
        assert not t.strayed and t.stray_mm < 30 and np.abs(t.offsets).max() < 0.05
    # a policy that never strays but is furthest off on the last frame is taken over on the one before,
    # leaving a frame of the sub-task to correct (synth-robot drops a takeover on the last)
    late = collect_takeovers(LateDrift(refs), config, {"grasp": 2}, refs=refs)
    for t, reference in zip(late, refs):
        start, end, _ = next(s for s in reference.subtasks if s[2] == "grasp")
        assert not t.strayed and 5 < t.stray_mm < 50 and t.frame == end - start - 2

    with pytest.raises(ValueError, match="need 3 demonstrations"):
        collect_takeovers(hold, config, {"lift": 3}, refs=refs)
    still = collect_takeovers(hold, config, {"reach": 1, "lift": 1}, refs=refs)
    reference = refs[0]
    for t in still:
        start, end, _ = next(s for s in reference.subtasks if s[2] == t.subtask)
        assert t.strayed and 50 < t.stray_mm < 80 and 0 < t.frame < end - start - 1
        # the held joints are the sub-task's first; the offsets are those minus the demonstration's at the takeover
        np.testing.assert_allclose(t.offsets, reference.joints[start] - reference.joints[start + t.frame], atol=1e-9)
        assert t.base_stray_mm < 1e-6

    out = tmp_path / "corrections"
    write_robot_demos(out, RobotDemoConfig(episodes=0, seconds=6.0, resolution=32, codec="h264",
                                           takeovers=tuple(t.as_tuple() for t in still)))
    data = LeRobotV3(out)
    assert len(data.episodes) == 2
    for i, t in enumerate(still):
        ep = data.episode(i)
        start, end, _ = next(s for s in reference.subtasks if s[2] == t.subtask)
        left = end - start - t.frame  # the demonstration's frames from the takeover to the sub-task's end
        n = len(ep["action"])
        # the operator's recovery takes a human segment (0.8 s at least) however little of the sub-task is left
        assert n >= max(left, 0.8 * 30) and ep["is_intervention"].all()
        # the correction starts where the policy was and follows the demonstration from the takeover on, the
        # operator's offset fading to nothing: it ends on the demonstration
        shown = start + t.frame + np.arange(n)
        gap = np.abs(ep["observation.state"][:, :22] - reference.joints[shown]).max(axis=1)
        np.testing.assert_allclose(ep["observation.state"][0, :22], reference.joints[start], atol=1e-5)
        assert gap[-1] < 1e-5 and (np.diff(gap) <= 1e-5).all()
        labels = [next(label for a, b, label in reference.subtasks if a <= k < b) for k in shown]
        assert list(ep["annotation.step"]) == labels and labels[:left] == [t.subtask] * left
        if t.subtask == "lift":  # a quick sub-task: a hold-still policy strays with fewer frames left than that
            # the operator carries on into the next sub-task as the demonstration does (its frames, its label)
            # rather than holding the lift's last pose, which would teach the fold's start to stand still
            assert left < n and labels[left] == "fold one side over"
            assert np.abs(np.diff(ep["observation.state"][left - 1:, :22], axis=0)).max() > 1e-3
    bad = tmp_path / "bad"
    with pytest.raises(ValueError, match="offsets have 3 joints; x2w has 22"):
        write_robot_demos(bad, RobotDemoConfig(episodes=0, seconds=6.0, resolution=32, codec="h264",
                                               takeovers=((99000, "lift", 3, (0.0,) * 3),)))
    assert not bad.exists() and not bad.with_name("bad.work").exists()  # refused before anything is written
    with pytest.raises(ValueError, match="unknown sub-tasks"):
        RobotDemoConfig(takeovers=((1, "juggle", 3, (0.0,) * 22),))
