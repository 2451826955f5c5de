"""The video writer leaves the process's thread scheduling as it found it."""

import os
import threading

import numpy as np
import pytest

from umi2robot.video import VideoWriter, keep_scheduling, read_frames

pytestmark = pytest.mark.skipif(not hasattr(os, "sched_getscheduler"), reason="needs Linux scheduling calls")


def policies() -> dict[int, int]:
    out = {}
    for name in os.listdir("/proc/self/task"):
        try:
            out[int(name)] = os.sched_getscheduler(int(name))
        except OSError:
            pass
    return out


def test_av1_writer_keeps_every_thread_at_its_policy(tmp_path):
    # As root, SVT-AV1 moves the opening thread and its encoder threads to SCHED_FIFO 99
    # (without the fix, a pool of such processes ran 2.6-4.4x slower than one after another).
    before = policies()
    frames = [np.full((64, 64, 3), 40 * k, np.uint8) for k in range(6)]
    with VideoWriter.for_dataset(tmp_path / "v.mp4", 30, "av1") as writer:
        for frame in frames:
            writer.write(frame)
        during = policies()
    assert len(during) > len(before)  # the encoder's threads were running, and were checked
    assert set(during.values()) == {os.sched_getscheduler(0)} == {before[threading.get_native_id()]}
    assert policies()[threading.get_native_id()] == before[threading.get_native_id()]
    decoded = list(read_frames(tmp_path / "v.mp4"))
    assert len(decoded) == 6 and abs(int(decoded[3].mean()) - 120) <= 3


def test_keep_scheduling_restores_old_threads_and_gives_new_ones_the_callers_policy():
    # SCHED_BATCH can be entered and left without privileges, so this runs as any user.
    release = threading.Event()
    started = threading.Event()

    def worker():
        os.sched_setscheduler(0, os.SCHED_BATCH, os.sched_param(0))
        started.set()
        release.wait(5)

    caller = os.sched_getscheduler(0)
    with keep_scheduling():
        os.sched_setscheduler(0, os.SCHED_BATCH, os.sched_param(0))
        thread = threading.Thread(target=worker)
        thread.start()
        started.wait(5)
        assert os.sched_getscheduler(thread.native_id) == os.SCHED_BATCH
    try:
        assert os.sched_getscheduler(0) == caller
        assert os.sched_getscheduler(thread.native_id) == caller
    finally:
        release.set()
        thread.join()
