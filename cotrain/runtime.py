"""Asynchronous execution: a policy producing K-step chunks at ~10 Hz, commands going out at 30 Hz.

    scheduler = ChunkScheduler(RuntimeConfig(max_delay=10), hold=q_now)
    step, prefix = scheduler.begin_inference()      # observation taken now; prefix is committed
    chunk = policy(observation, prefix)             # (K, A); chunk[:len(prefix)] == prefix
    scheduler.finish_inference(step, chunk, seconds)
    action = scheduler.next_command()               # at every 30 Hz tick, never blocks

The delay d of the next inference is the mean duration of the last R rounds in control steps,
clamped to the model's training maximum. The d actions the stream will send while that inference
runs are committed when it starts and handed to the policy as the chunk's prefix (XR-2's prefix
conditioning), so the new chunk continues what the robot actually does. Without prefix
conditioning (`prefix=False`) the chunk is predicted from the observation alone and its stale head
is skipped. A new chunk is cross-faded into the stream over `blend_steps` (temporal ensembling of
overlapping chunks). When no chunk covers a step (a cold start, an inference longer than the
remaining chunk) the last command is held: the stream never stalls and never jumps.

`ChunkScheduler` holds no clock and no thread. `simulate_latency` drives it on a virtual clock
with injected inference latency (tests, closed-loop evaluation); `RealTimeRunner` drives it with
two threads on the wall clock (the robot, the jitter benchmark).
"""

from __future__ import annotations

import math
import threading
import time
from collections import deque
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

Policy = Callable[[dict, np.ndarray], np.ndarray]  # (observation, committed prefix (d, A)) → chunk (K, A)


@dataclass(frozen=True)
class RuntimeConfig:
    control_hz: float = 30.0
    inference_hz: float = 10.0
    max_delay: int = 10  # d_max of the checkpoint: the longest prefix the model was trained with
    delay_window: int = 5  # R: rounds averaged for the delay estimate
    initial_delay_s: float = 0.1  # the estimate before any round finished
    prefix: bool = True  # action-prefix conditioning; False: naive asynchronous execution
    blend_steps: int = 5  # cross-fade length of a new chunk (1 = switch at once)


@dataclass
class RoundRecord:
    start_step: int
    estimated_delay: int  # steps committed at the start
    true_delay: int  # steps until the chunk arrived
    seconds: float


@dataclass
class _Chunk:
    start: int  # the control step chunk[0] is for
    arrival: int  # first step the chunk may act on
    actions: np.ndarray
    overtaken: bool = False


class ChunkScheduler:
    def __init__(self, config: RuntimeConfig, hold: np.ndarray):
        self.config = config
        self.step = 0  # the next step to command
        self.last = np.asarray(hold, dtype=np.float64).copy()
        self.committed: dict[int, np.ndarray] = {}
        self.chunks: list[_Chunk] = []
        self.durations: deque[float] = deque(maxlen=config.delay_window)
        self.rounds: list[RoundRecord] = []
        self.held: deque[int] = deque(maxlen=1000)  # recent steps commanded with no chunk covering them
        self.held_steps = 0
        self._pending: dict[int, int] = {}  # start step → estimated delay

    def delay_estimate(self) -> int:
        seconds = float(np.mean(self.durations)) if self.durations else self.config.initial_delay_s
        return int(min(self.config.max_delay, max(0, math.ceil(seconds * self.config.control_hz - 1e-9))))

    def begin_inference(self) -> tuple[int, np.ndarray]:
        """(start step, committed prefix (d, A)) for an inference whose observation is taken now."""
        d = self.delay_estimate()
        prefix = np.stack([self._planned(self.step + i)[0] for i in range(d)]) if d else np.zeros((0, len(self.last)))
        for i in range(d):
            self.committed[self.step + i] = prefix[i]
        self._pending[self.step] = d
        return self.step, prefix if self.config.prefix else np.zeros((0, len(self.last)))

    def finish_inference(self, start: int, chunk: np.ndarray, seconds: float) -> None:
        estimated = self._pending.pop(start)
        self.durations.append(seconds)
        self.rounds.append(RoundRecord(start, estimated, self.step - start, seconds))
        arrival = max(self.step, start + estimated)  # committed steps are never overridden
        # Steps the stream held for want of a chunk were not executed: the chunk resumes after them,
        # right where its prefix ends, instead of jumping to where it expected the robot to be.
        starved = sum(1 for n in self.held if start + estimated <= n < self.step)
        # If old chunks ran part of that gap, the robot is not where the prefix ended: fade in from the held command.
        overtaken = 0 < starved < self.step - (start + estimated)
        self.chunks.append(_Chunk(start + starved, arrival, np.asarray(chunk, dtype=np.float64), overtaken))
        self.chunks = [c for c in self.chunks if c.start + len(c.actions) > self.step]

    def next_command(self) -> np.ndarray:
        # A chunk fully faded in overrides all older ones: drop those.
        full = [i for i, c in enumerate(self.chunks)
                if c.arrival + self.config.blend_steps - 1 <= self.step < c.start + len(c.actions)]
        if full:
            del self.chunks[:full[-1]]
        action, covered = self._planned(self.step)
        if not covered:
            self.held.append(self.step)
            self.held_steps += 1
        self.committed.pop(self.step, None)
        self.last = action
        self.step += 1
        return action

    def _planned(self, n: int) -> tuple[np.ndarray, bool]:
        """(what the stream sends at step n as things stand, whether a chunk covers it): committed,
        else the cross-faded chunks, else the last command held."""
        if n in self.committed:
            return self.committed[n], True
        value, covered = None, False
        for c in self.chunks:
            i = n - c.start
            if n < c.arrival or i >= len(c.actions):
                continue
            alpha = min(1.0, (n - c.arrival + 1) / max(1, self.config.blend_steps))
            if value is None:
                value = (1 - alpha) * self.last + alpha * c.actions[i] if c.overtaken else c.actions[i]
            else:
                value = (1 - alpha) * value + alpha * c.actions[i]
            covered = True
        return (value, True) if covered else (self.last, False)


# ---- drivers ----

@dataclass
class SimulationLog:
    commands: np.ndarray  # (N, A)
    rounds: list[RoundRecord] = field(default_factory=list)
    held_steps: int = 0


def simulate_latency(policy: Policy, observe: Callable[[int], dict], act: Callable[[int, np.ndarray], bool],
                     hold: np.ndarray, steps: int, config: RuntimeConfig,
                     latency: Callable[[int], float]) -> SimulationLog:
    """Run the control loop on a virtual clock: an inference started at step n with latency L
    delivers its chunk at the first step at or after n + L * control_hz. `act(step, action)`
    returns False to stop early; `latency(round)` gives each round's injected duration (s)."""
    scheduler = ChunkScheduler(config, hold)
    period = config.control_hz / config.inference_hz  # control steps between inference starts
    running: tuple[int, np.ndarray, float, float] | None = None  # start, chunk, ready at (steps), seconds
    next_start, round_index, commands = 0.0, 0, []
    for n in range(steps):
        for _ in range(2):  # finish the round in flight, start the next when due (a zero-latency one finishes at once)
            if running is not None and running[2] <= n + 1e-9:
                scheduler.finish_inference(running[0], running[1], running[3])
                running = None
            if running is None and n >= next_start:
                start, prefix = scheduler.begin_inference()
                chunk = policy(observe(n), prefix)
                seconds = float(latency(round_index))
                running = (start, chunk, n + seconds * config.control_hz, seconds)
                next_start = max(next_start + period, n)
                round_index += 1
        action = scheduler.next_command()
        commands.append(action)
        if act(n, action) is False:
            break
    return SimulationLog(np.array(commands), scheduler.rounds, scheduler.held_steps)


class RealTimeRunner:
    """Two threads: inference at ≤ inference_hz (the next one starts when the last has finished),
    and commands at control_hz on absolute deadlines (no drift). `send(action)` must be quick."""

    def __init__(self, policy: Policy, observe: Callable[[], dict], send: Callable[[np.ndarray], None],
                 hold: np.ndarray, config: RuntimeConfig):
        self.policy, self.observe, self.send, self.config = policy, observe, send, config
        self.scheduler = ChunkScheduler(config, hold)
        self.lock = threading.Lock()
        self.stop_event = threading.Event()
        self.send_times: list[float] = []
        self.errors: list[BaseException] = []

    def _inference_loop(self) -> None:
        period = 1.0 / self.config.inference_hz
        next_start = time.monotonic()
        while not self.stop_event.is_set():
            now = time.monotonic()
            if now < next_start:
                self.stop_event.wait(next_start - now)
                continue
            next_start = max(next_start + period, now)
            observation = self.observe()
            with self.lock:
                start, prefix = self.scheduler.begin_inference()
            t0 = time.monotonic()
            try:
                chunk = self.policy(observation, prefix)
            except BaseException as e:  # keep commanding (holding) and report after the run
                self.errors.append(e)
                self.stop_event.set()
                return
            with self.lock:
                self.scheduler.finish_inference(start, chunk, time.monotonic() - t0)

    def run(self, seconds: float) -> None:
        worker = threading.Thread(target=self._inference_loop, daemon=True)
        worker.start()
        period = 1.0 / self.config.control_hz
        t0 = time.monotonic()
        for n in range(int(seconds * self.config.control_hz)):
            deadline = t0 + n * period
            delay = deadline - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            with self.lock:
                action = self.scheduler.next_command()
            self.send_times.append(time.monotonic())
            self.send(action)
        self.stop_event.set()
        worker.join(timeout=10)
        if self.errors:
            raise RuntimeError(f"the policy failed during the run: {self.errors[0]}") from self.errors[0]

    def jitter(self) -> dict:
        return interval_errors(self.send_times, 1.0 / self.config.control_hz)


def interval_errors(send_times: list[float], period: float) -> dict:
    """Command-interval error against the period (ms): mean absolute, 99th percentile, max."""
    gaps = np.abs(np.diff(send_times) - period)
    return {"mean_abs_ms": float(gaps.mean() * 1e3), "p99_ms": float(np.quantile(gaps, 0.99) * 1e3),
            "max_ms": float(gaps.max() * 1e3)}
