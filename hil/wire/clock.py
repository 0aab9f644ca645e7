"""The bench's three clock modes behind one interface, and the socket wait of both programs' loops.

Both programs run one loop whatever the mode; only the clock object differs:

- `LockstepClock` (mode ``lockstep``): simulated time is a number the loop advances itself
  (`advance_to`). It never sleeps and never reads the wall clock: the pace is set by the lockstep
  handshake (the plant steps when the autopilot's answer for the tick is in), so a run is
  deterministic and as fast as the pair can go.
- `PacedClock` (modes ``realtime``, speed 1, and ``accelerated``, speed N): simulated time is wall
  time since `start()` times `speed`; `sleep_until(t)` waits until simulated time `t` is due.
  Sleeping is a coarse `sleep` to about half a millisecond before the deadline and then a short
  spin, because a plain `time.sleep` overshoots by 0.1-1 ms on a loaded Linux box and that would
  show up as control-period jitter.

`make_clock(mode, speed)` builds the right one. `wait_readable` is the one wait both programs make
on their sockets (select, with optional busy polling that a poll count bounds, never a clock).
The OS side of realtime lives in `hil.wire.realtime`, the timing statistics in `hil.wire.timing`.

Socket time-outs are not clock readings: in lockstep a time-out is only a safety net against a peer
that has gone, never an input to the simulation.
"""

from __future__ import annotations

import math
import time
from typing import Callable

MODES = ("realtime", "accelerated", "lockstep")

# below this many wall seconds before a deadline `PacedClock.sleep_until` spins instead of sleeping
_SPIN_S = 0.0006


class LockstepClock:
    """Simulated time that moves only when the loop says so. Never reads or waits on the wall clock."""

    mode = "lockstep"
    lockstep = True
    speed = math.inf

    def __init__(self, t0: float = 0.0):
        self._t = float(t0)

    def start(self) -> None:
        """Nothing to anchor: lockstep time does not follow the wall clock."""

    def now(self) -> float:
        return self._t

    def advance_to(self, t_sim: float) -> None:
        if t_sim < self._t:
            raise ValueError(f"lockstep clock cannot go back from {self._t} to {t_sim}")
        self._t = float(t_sim)

    def seconds_until(self, t_sim: float) -> float:
        """Wall seconds until `t_sim` is due: always 0 (due as soon as the handshake allows)."""
        return 0.0

    def sleep_until(self, t_sim: float) -> float:
        """Advance to `t_sim` (never back); never late: returns 0."""
        self.advance_to(max(t_sim, self._t))
        return 0.0


class PacedClock:
    """Simulated time = (wall time since start) x speed. speed 1 is realtime, N > 1 accelerated."""

    lockstep = False

    def __init__(self, speed: float = 1.0, t0: float = 0.0,
                 wall: Callable[[], float] = time.perf_counter, sleep: Callable[[float], None] = time.sleep):
        if not (speed > 0 and math.isfinite(speed)):
            raise ValueError(f"clock speed must be a positive finite factor, got {speed}")
        self.speed = float(speed)
        self.mode = "realtime" if self.speed == 1.0 else "accelerated"
        self._t0 = float(t0)
        self._wall = wall
        self._sleep = sleep
        self._wall0: float | None = None

    def start(self) -> None:
        """Anchor simulated time t0 to this wall instant."""
        self._wall0 = self._wall()

    def _anchor(self) -> float:
        if self._wall0 is None:
            self.start()
        return self._wall0  # type: ignore[return-value]

    def wall(self) -> float:
        """The wall clock this clock reads (seconds, monotonic)."""
        return self._wall()

    def wall_of(self, t_sim: float) -> float:
        """The wall instant at which simulated time `t_sim` is due."""
        return self._anchor() + (t_sim - self._t0) / self.speed

    def now(self) -> float:
        return self._t0 + (self._wall() - self._anchor()) * self.speed

    def advance_to(self, t_sim: float) -> None:
        """Paced time advances by itself; kept so both clocks share the loop's calls."""

    def seconds_until(self, t_sim: float) -> float:
        return max(0.0, self.wall_of(t_sim) - self._wall())

    def sleep_until(self, t_sim: float) -> float:
        """Wait until `t_sim` is due; returns how late (wall seconds, >= 0) it returned after that.
        A deadline already past returns at once: the caller is late, which it counts, and no sleep
        is ever asked for a negative time."""
        deadline = self.wall_of(t_sim)
        while True:
            left = deadline - self._wall()
            if left <= 0:
                return -left
            if left > _SPIN_S:
                self._sleep(left - _SPIN_S)
            # else: spin the last fraction of a millisecond


def make_clock(mode: str, speed: float | None = None):
    """The clock for a bench mode: lockstep, realtime (speed 1) or accelerated (speed N, default 10)."""
    if mode == "lockstep":
        return LockstepClock()
    if mode == "realtime":
        if speed not in (None, 1, 1.0):
            raise ValueError(f"realtime runs at speed 1, got {speed}; use mode accelerated")
        return PacedClock(1.0)
    if mode == "accelerated":
        return PacedClock(10.0 if speed is None else speed)
    raise ValueError(f"unknown clock mode {mode!r}; expected one of {', '.join(MODES)}")


def wait_readable(fds, timeout: float | None, spin_polls: int = 0) -> list:
    """`select` for readability, first polling `spin_polls` times without blocking.

    A process that sleeps in `select` must be woken for every datagram, and on a virtual machine that
    wake-up (an inter-processor interrupt) costs the *sender* 50-150 us per `sendto`. In lockstep the
    next datagram is due within a fraction of a millisecond, so a short busy poll keeps the receiver
    awake and the exchange cheap; after `spin_polls` empty polls it blocks as usual. The poll count,
    not a clock, bounds the spin: lockstep reads no clock.

    `timeout` is clamped at 0: a caller that computed its wait from a deadline it has already missed
    (it runs late) polls once instead of failing (`select` refuses a negative time-out). None blocks."""
    import os
    import select

    if timeout is not None and not timeout > 0:  # negative or NaN: poll
        timeout = 0.0

    yield_cpu = os.sched_yield
    for _ in range(spin_polls):
        ready, _, _ = select.select(fds, [], [], 0.0)
        if ready:
            return ready
        yield_cpu()  # a runnable program waiting for this CPU (the peer, on a loaded machine) runs now
    ready, _, _ = select.select(fds, [], [], timeout)
    return ready
