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


class Drift:
    """The demonstration's actions with the left arm drifting off `rate` rad a joint a frame from the
    sub-task's start."""

    def __init__(self, refs, rate: float):
        from umi2robot.closed_loop import ReplayPolicy
        from umi2robot.embodiment import load_embodiment

        emb = load_embodiment("x2w")
        self.replay, self.refs, self.rate = ReplayPolicy(refs), refs, rate
        self.arm = [emb.joints.index(j) for j in emb.spec.groups["left_arm"]]

    def __call__(self, observation, prefix):
        chunk = self.replay(observation, prefix).copy()
        n = observation["step"]
        start = next(a for a, b, _ in self.refs[observation["episode"]].subtasks if a <= n < b)
        chunk[:, self.arm] += self.rate * (n - start + 1 + np.arange(len(chunk)))[:, None]
        return chunk


def test_takeover_where_the_policy_strays(demonstration, tmp_path):
    from retarget.pipeline import Retargeter
    from umi2robot.closed_loop import ReplayPolicy, tcp_world
    from umi2robot.dataset import LeRobotV3
    from umi2robot.embodiment import load_embodiment
    from umi2robot.interventions import collect_takeovers
    from umi2robot.synth.robot_demos import RobotDemoConfig, write_robot_demos
    from umi2robot.trajectory import SIDES

    config, refs = demonstration

    def segment(t):
        return next(s for s in refs[[r.seed for r in refs].index(t.seed)].subtasks if s[2] == t.subtask)

    replayed = collect_takeovers(ReplayPolicy(refs), config, {"lift": 2}, refs=refs)
    assert [t.seed for t in replayed] == [99000, 99001]
    for t in replayed:  # the demonstration itself does the sub-task: taken over where it is furthest off, within
        # the judge's tolerance (the runtime's first chunks are timed on a delay estimate still settling)
        assert t.reason == "furthest" and t.stray_mm < 30 and np.abs(t.offsets).max() < 0.05
    # a slow drift under the 5 cm patience still does a short grasp: never taken over on its last frame
    for t in collect_takeovers(Drift(refs, 5e-4), config, {"grasp": 2}, refs=refs):
        start, end, _ = segment(t)
        assert t.reason == "furthest" and 1 < t.stray_mm < 30 and 0 < t.frame < end - start - 1

    with pytest.raises(ValueError, match="need 3 demonstrations"):
        collect_takeovers(hold, config, {"lift": 3}, refs=refs)
    # a policy that never moves is on the demonstration's path, at its first frame, when its time runs out:
    # the operator takes over from there, not from where the recording's clock had got to
    for t in collect_takeovers(hold, config, {"reach": 1, "lift": 1}, refs=refs):
        assert t.reason == "stalled" and t.frame == 0 and t.stray_mm < 1 and np.abs(t.offsets).max() < 1e-9
    # a policy that wanders off is taken over where it leaves the path: far into the sub-task, its joints
    # there relative to the demonstration frame its hands are nearest
    wander = collect_takeovers(Drift(refs, 4e-3), config, {"reach": 1, "lift": 1}, refs=refs)
    reference, robot = refs[0], Retargeter(load_embodiment("x2w")).robot
    for t in wander:
        start, end, _ = segment(t)
        assert t.reason == "strayed" and 50 < t.stray_mm < 80 and 5 < t.frame < end - start - 1
        # the demonstration's joints at `frame` plus the offsets are the policy's where it strayed: its hands
        # that far off the demonstration's path, the drifting left one the worse
        k = start + t.frame
        hands = tcp_world(robot, reference.joints[k] + t.offsets, reference.T_world_base[k])
        path = [tcp_world(robot, reference.joints[j], reference.T_world_base[j]) for j in range(start, end)]
        off = {s: min(np.linalg.norm(hands[s][:3, 3] - p[s][:3, 3]) for p in path) for s in SIDES}
        assert abs(max(off.values()) * 1000 - t.stray_mm) < 0.5 and off["left"] > off["right"]
        assert t.base_stray_mm < 1e-6

    out = tmp_path / "corrections"
    write_robot_demos(out, RobotDemoConfig(episodes=0, seconds=6.0, resolution=32, codec="h264",
                                           takeovers=tuple(t.as_tuple() for t in wander)))
    data = LeRobotV3(out)
    assert len(data.episodes) == 2
    for i, t in enumerate(wander):
        ep = data.episode(i)
        start, end, _ = segment(t)
        left = end - start - t.frame  # the demonstration's frames from the takeover to the sub-task's end
        n = len(ep["action"])
        # the operator's recovery takes a human segment (0.8 s at least) however little of the sub-task is left
        assert n >= max(left, 0.8 * 30) and ep["is_intervention"].all()
        # the correction starts where the policy was and follows the demonstration from the takeover on, the
        # operator's offset fading to nothing: it ends on the demonstration
        shown = start + t.frame + np.arange(n)
        gap = np.abs(ep["observation.state"][:, :22] - reference.joints[shown]).max(axis=1)
        np.testing.assert_allclose(ep["observation.state"][0, :22], reference.joints[start + t.frame] + t.offsets, atol=1e-5)
        assert gap[-1] < 1e-5 and (np.diff(gap) <= 1e-5).all()
        labels = [next(label for a, b, label in reference.subtasks if a <= k < b) for k in shown]
        assert list(ep["annotation.step"]) == labels and labels[:left] == [t.subtask] * left
        if t.subtask == "lift":  # a quick sub-task: it strays with fewer frames left than that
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


def test_the_operator_rolls_the_policy_out_under_the_judges_latency(demonstration):
    """The takeovers come from the same asynchronous execution the judge scores: with an inference of
    0.1 s the runtime commits the 3 actions it spans (the tiny preset's d_max) and hands them over."""
    import dataclasses

    from umi2robot.interventions import collect_takeovers

    config, refs = demonstration
    for latency, committed in ((0.0, {0}), (0.1, {3})):
        prefixes = []

        def recording(observation, prefix):
            prefixes.append(len(prefix))
            return hold(observation, prefix)

        recording.spec = type("Spec", (), {"max_delay": 3})()
        collect_takeovers(recording, dataclasses.replace(config, latency_s=latency), {"lift": 1}, refs=refs)
        # the first round runs on the runtime's initial estimate (0.1 s) before any inference was timed
        assert set(prefixes[2:]) == committed, prefixes


def test_a_chained_collection_takes_over_where_the_policys_own_attempts_left_the_robot(demonstration):
    """Chained, a demonstration is one long rollout, and a policy that never moves carries its errors on:
    where the operator did the reach, the unmoving grasp leaves the lift on its path with the fingers
    still open; where the policy's own reach never moved, the lift starts a reach away from its path.
    Either way the takeover's joints are the ones the robot still had. Taken over on its own, the lift
    starts on the path with the fingers closed."""
    import dataclasses

    from retarget.pipeline import Retargeter
    from umi2robot.closed_loop import tcp_world
    from umi2robot.embodiment import load_embodiment
    from umi2robot.interventions import collect_takeovers
    from umi2robot.trajectory import SIDES

    config, refs = demonstration
    chained = collect_takeovers(hold, dataclasses.replace(config, chained=True), {"lift": 2, "reach": 1}, refs=refs)
    assert [(t.subtask, t.seed) for t in chained] == [("lift", 99000), ("lift", 99001), ("reach", 99000)]
    robot = Retargeter(load_embodiment("x2w")).robot
    emb = robot.embodiment
    fingers = [emb.joints.index(emb.spec.grippers[s].joint) for s in SIDES]
    for t, carried_from in zip(chained, ("grasp", "reach")):
        reference = refs[[r.seed for r in refs].index(t.seed)]
        start, end, _ = next(s for s in reference.subtasks if s[2] == "lift")
        first = next(s[0] for s in reference.subtasks if s[2] == carried_from)
        k = start + t.frame
        np.testing.assert_allclose(reference.joints[k] + np.array(t.offsets), reference.joints[first], atol=1e-9)
        path = [tcp_world(robot, reference.joints[j], reference.T_world_base[j]) for j in range(start, end)]
        hands = tcp_world(robot, reference.joints[first], reference.T_world_base[first])
        off = max(min(np.linalg.norm(hands[s][:3, 3] - p[s][:3, 3]) for p in path) for s in SIDES)
        assert abs(off * 1000 - t.stray_mm) < 0.5
    assert chained[0].reason == "stalled" and chained[0].stray_mm < 10
    assert np.abs(np.array(chained[0].offsets)[fingers]).min() > 0.02  # the grasp never closed the fingers (joints in m)
    assert chained[1].reason == "strayed" and chained[1].stray_mm > 100
    assert chained[2].stray_mm < 1e-6  # the first sub-task starts where the demonstration does
    # a sub-task's takeovers go on the demonstrations after the last sub-task's: the grasp's on the second,
    # after the policy's own (unmoving) reach, not after the operator's on the first
    spread = collect_takeovers(hold, dataclasses.replace(config, chained=True), {"reach": 1, "grasp": 1}, refs=refs)
    assert [(t.subtask, t.seed) for t in spread] == [("reach", 99000), ("grasp", 99001)]
    assert spread[1].reason == "strayed" and spread[1].stray_mm > 100
    apart = collect_takeovers(hold, config, {"lift": 2}, refs=refs)
    assert all(t.reason == "stalled" and t.stray_mm < 1 and np.abs(t.offsets).max() < 1e-9 for t in apart)
