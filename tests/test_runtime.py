"""Asynchronous runtime: delay estimate, committed prefix, smooth command stream, late and cold
inferences, the wall-clock runner; closed-loop evaluation against the demonstration."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from cotrain.runtime import ChunkScheduler, RealTimeRunner, RuntimeConfig, simulate_latency

K = 50


def goal(n) -> np.ndarray:
    """The motion an ideal policy would command at step n (1-D)."""
    return np.sin(2 * np.pi * np.asarray(n, float) / 90.0).reshape(-1, 1)


class ImperfectPolicy:
    """Chunks that follow `goal` with a different constant error each round (an imperfect policy).
    Given a prefix it continues from the prefix's last action; without one, from the robot's
    commanded position at observation time, which is stale by the time the chunk arrives."""

    def __init__(self, error: float = 0.2, seed: int = 0):
        self.rng, self.error = np.random.default_rng(seed), error
        self.prefixes: list[tuple[int, np.ndarray]] = []

    def __call__(self, observation: dict, prefix: np.ndarray) -> np.ndarray:
        n, d = observation["step"], len(prefix)
        plan = goal(np.arange(n, n + K)) + self.rng.uniform(-self.error, self.error)
        anchor, at = (prefix[-1], d - 1) if d else (observation["position"], 0)
        decay = np.exp(-np.maximum(np.arange(K) - at, 0) / 5.0)[:, None]  # the anchor's error fades out
        chunk = plan + (anchor - plan[at]) * decay
        if d:
            chunk[:d] = prefix
            self.prefixes.append((n, prefix.copy()))
        return chunk


def run(latency, prefix: bool = True, blend: int = 5, steps: int = 300, policy=None, max_delay: int = 10):
    policy = policy or ImperfectPolicy()
    commanded = [np.zeros(1)]
    log = simulate_latency(policy, lambda n: {"step": n, "position": commanded[-1]},
                           lambda n, a: commanded.append(a) or True, goal(0)[0], steps,
                           RuntimeConfig(max_delay=max_delay, prefix=prefix, blend_steps=blend),
                           latency if callable(latency) else (lambda _: latency))
    return log, policy


@pytest.mark.parametrize("latency", [0.0, 0.1, 0.2, 0.3])
def test_delay_estimate_matches_the_true_delay(latency):
    log, _ = run(latency)
    rounds = log.rounds[6:]  # after the window has filled
    expected = math.ceil(latency * 30 - 1e-9)
    assert all(r.true_delay == expected and r.estimated_delay == expected for r in rounds)


def test_delay_is_clamped_to_the_training_maximum():
    log, _ = run(0.5, max_delay=10)
    assert {r.estimated_delay for r in log.rounds[6:]} == {10}
    assert {r.true_delay for r in log.rounds[6:]} == {15}
    assert np.isfinite(log.commands).all()


def test_the_committed_prefix_is_what_the_robot_executes():
    log, policy = run(0.2)
    assert len(policy.prefixes) > 20
    for n, prefix in policy.prefixes:
        np.testing.assert_array_equal(log.commands[n:n + len(prefix)], prefix)


def test_prefix_conditioning_and_blending_keep_the_stream_smooth():
    natural = np.abs(np.diff(goal(np.arange(300)), axis=0)).max()
    smooth, _ = run(0.2, prefix=True)
    naive, _ = run(0.2, prefix=False, blend=1)
    jump_smooth = np.abs(np.diff(smooth.commands, axis=0)).max()
    jump_naive = np.abs(np.diff(naive.commands, axis=0)).max()
    assert jump_smooth < 2 * natural, (jump_smooth, natural)
    assert jump_naive > 2 * jump_smooth, (jump_naive, jump_smooth)


def test_late_and_cold_inferences_hold_instead_of_stalling_or_jumping():
    # a cold first inference of 1 s, then 0.1 s rounds with a 2 s spike (longer than the chunk)
    latencies = lambda r: 1.0 if r == 0 else (2.0 if r == 12 else 0.1)  # noqa: E731
    log, _ = run(latencies, steps=400)
    assert len(log.commands) == 400 and np.isfinite(log.commands).all()
    np.testing.assert_array_equal(log.commands[:30], np.tile(goal(0)[0], (30, 1)))  # held while cold
    assert log.held_steps > 0
    natural = np.abs(np.diff(goal(np.arange(400)), axis=0)).max()
    assert np.abs(np.diff(log.commands, axis=0)).max() < 0.6  # no jump beyond the policy's own error
    assert np.abs(np.diff(log.commands[-100:], axis=0)).max() < 2 * natural  # and smooth once it runs again


def test_scheduler_refuses_nothing_and_prunes_old_chunks():
    s = ChunkScheduler(RuntimeConfig(max_delay=4), np.zeros(2))
    for _ in range(20):
        start, prefix = s.begin_inference()
        s.finish_inference(start, np.ones((K, 2)) * start, 0.05)
        for _ in range(3):
            s.next_command()
    assert len(s.chunks) <= 3 and s.delay_estimate() == 2


def test_wall_clock_runner_sends_every_command_on_time():
    import time

    sent = []

    def slow_policy(observation, prefix):
        time.sleep(0.05)
        return np.tile(observation["position"], (K, 1)) + 0.01 * np.arange(K)[:, None]

    runner = RealTimeRunner(slow_policy, lambda: {"position": sent[-1] if sent else np.zeros(1)}, sent.append,
                            np.zeros(1), RuntimeConfig())
    runner.run(1.0)
    assert len(sent) == 30 and len(runner.scheduler.rounds) >= 5
    assert runner.jitter()["max_ms"] < 60  # generous: this also runs on a loaded CI machine
    assert all(r.estimated_delay <= 2 for r in runner.scheduler.rounds[3:])


def test_closed_loop_replay_succeeds_and_holding_still_fails():
    from retarget.pipeline import Retargeter
    from umi2robot.closed_loop import ClosedLoopConfig, ReplayPolicy, evaluate_closed_loop, references
    from umi2robot.embodiment import load_embodiment

    config = ClosedLoopConfig(seeds=(99000,), seconds=6.0, resolution=32)
    refs = references(config, Retargeter(load_embodiment("x2w")))
    assert [s[2] for s in refs[0].subtasks] == ["reach", "grasp", "lift", "fold one side over", "release", "retreat"]
    replay = evaluate_closed_loop(ReplayPolicy(refs), dataclasses.replace(config, latency_s=0.2), refs=refs)
    assert replay["overall"] == 1.0 and replay["prefix"] is True

    def hold(observation, prefix):
        state = observation["state"]
        assert state.shape == (89,) and {"head", "left_wrist", "right_wrist"} <= set(observation["images"])
        return np.tile(np.concatenate([state[:22], np.zeros(3)]), (K, 1))

    still = evaluate_closed_loop(hold, config, refs=refs)
    assert still["overall"] == 0.0 and set(still["per_subtask"]) == set(replay["per_subtask"])


def test_a_chained_closed_loop_carries_each_sub_task_on_from_where_the_last_left_the_robot():
    """Chained, the item runs as a deployed robot runs it: a policy that holds still leaves every
    later sub-task to start where the reach started, so each starts as far off as the demonstration
    moved the hands by then; the demonstration's own actions still do the whole item."""
    from retarget.pipeline import Retargeter
    from umi2robot.closed_loop import ClosedLoopConfig, ReplayPolicy, evaluate_closed_loop, references, tcp_world
    from umi2robot.embodiment import load_embodiment
    from umi2robot.trajectory import SIDES

    config = ClosedLoopConfig(seeds=(99000,), seconds=6.0, resolution=32, chained=True)
    retargeter = Retargeter(load_embodiment("x2w"))
    refs = references(config, retargeter)
    replay = evaluate_closed_loop(ReplayPolicy(refs), config, refs=refs)
    assert replay["chained"] and replay["overall"] == 1.0 and replay["all_subtasks"] == 1.0
    # each sub-task starts where the last one's success left the hands: within the judge's tolerance
    assert all(a["start_offset_mm"] < config.position_tol * 1000 for a in replay["attempts"])

    def hold(observation, prefix):
        return np.tile(np.concatenate([observation["state"][:22], np.zeros(3)]), (K, 1))

    ref, robot = refs[0], retargeter.robot
    first = tcp_world(robot, ref.joints[0], ref.T_world_base[0])
    expected = [1000 * max(np.linalg.norm(tcp_world(robot, ref.joints[start], ref.T_world_base[start])[s][:3, 3]
                                          - first[s][:3, 3]) for s in SIDES) for start, _, _ in ref.subtasks]
    chained = evaluate_closed_loop(hold, config, refs=refs)
    assert chained["all_subtasks"] == 0.0
    np.testing.assert_allclose([a["start_offset_mm"] for a in chained["attempts"]], expected, atol=1e-6)
    assert expected[0] == 0.0 and min(expected[1:]) > 50  # the reach alone moves the hands that far
    apart = evaluate_closed_loop(hold, dataclasses.replace(config, chained=False), refs=refs)
    assert not apart["chained"] and all(a["start_offset_mm"] == 0.0 for a in apart["attempts"])


def test_a_closed_loop_on_shared_cameras_sees_what_it_sees_on_fresh_ones():
    """The benchmark judges every policy of a worker on cameras built once (their textures are most of
    a scene's cost): the frames a policy is shown must be the ones fresh cameras render."""
    import functools

    from retarget.pipeline import Retargeter
    from umi2robot.closed_loop import ClosedLoopConfig, evaluate_closed_loop, references
    from umi2robot.embodiment import load_embodiment
    from umi2robot.synth.robot_demos import RobotCameras

    config = ClosedLoopConfig(seeds=(99000,), seconds=6.0, resolution=32)
    refs = references(config, Retargeter(load_embodiment("x2w")))
    built = []

    @functools.lru_cache(maxsize=None)
    def shared(*scene):
        built.append(scene)
        return RobotCameras(*scene)

    def frames_seen(cameras_for) -> list[np.ndarray]:
        frames = []

        def hold(observation, prefix):
            frames.append(np.concatenate([observation["images"][slot].ravel() for slot in sorted(observation["images"])]))
            return np.tile(np.concatenate([observation["state"][:22], np.zeros(3)]), (K, 1))

        evaluate_closed_loop(hold, config, refs=refs, cameras_for=cameras_for)
        return frames

    fresh, first, again = frames_seen(None), frames_seen(shared), frames_seen(shared)
    assert built == [(99000, 6.0, 32, refs[0].garment_shift)]  # one scene, built once for both evaluations
    assert len(fresh) > 10 and len(first) == len(again) == len(fresh)
    assert all(np.array_equal(a, b) and np.array_equal(a, c) for a, b, c in zip(fresh, first, again))
    assert fresh[0].std() > 5  # the scene is in view, not blank frames


def test_closed_loop_goals_follow_the_garments():
    """With the garments moved 12 cm across the table and the robot at its station, the held-out
    reach ends 12 cm further across, and the unmoved demonstration replayed there misses it by about
    as much: the judge's goals are where the garments are."""
    from dataclasses import replace

    from retarget.pipeline import RetargetConfig, Retargeter
    from retarget.placement import PlacementConfig
    from umi2robot.closed_loop import ClosedLoopConfig, ReplayPolicy, evaluate_closed_loop, references, tcp_world
    from umi2robot.embodiment import load_embodiment

    stance = (0.0, -0.65, float(np.pi / 2))
    plain = ClosedLoopConfig(seeds=(99000,), seconds=6.0, resolution=32, stance=stance)
    moved = replace(plain, garment_shifts=(0.12,))
    retargeter = Retargeter(load_embodiment("x2w"), RetargetConfig(placement=PlacementConfig(stance=stance)))
    (a,), (b,) = references(plain, retargeter), references(moved, retargeter)
    plain_end, moved_end = (tcp_world(retargeter.robot, r.joints[r.subtasks[0][1] - 1], r.T_world_base[r.subtasks[0][1] - 1])
                            for r in (a, b))
    for side in ("left", "right"):
        np.testing.assert_allclose(moved_end[side][:3, 3] - plain_end[side][:3, 3], [0.12, 0, 0], atol=0.005)
    result = evaluate_closed_loop(ReplayPolicy([a]), moved, refs=[b])
    reach = next(x for x in result["attempts"] if x["subtask"] == "reach")
    assert not reach["success"] and 100 < reach["closest_mm"] < 140
