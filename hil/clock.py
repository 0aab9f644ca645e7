"""The bench's three clock modes behind one interface, and the timing statistics of a run.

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

`make_clock(mode, speed)` builds the right one. `percentile` and `timing_summary` are pure helpers
for the latency and jitter figures the bench reports (metrics.json ``*_p50_ms`` / ``*_p99_ms``; the
plant computes the samples, `plant_emulator.emulator.answer_samples`); `wait_readable` (select with
optional busy polling), `set_realtime_priority` (SCHED_FIFO) and `CpuWakeupLatency` (PM QoS: idle
CPUs poll instead of sleeping) are the OS-facing helpers both programs use for their waits, and
`steal_seconds` the CPU time a hypervisor took, which the bench reports beside them;
`kernel_receive_wall` reads when the last datagram on a socket arrived in the kernel (Linux), and
`realtime_to_wall` moves such a stamp (CLOCK_REALTIME, as python-can's udp_multicast and SocketCAN
stamp frames too) onto the `perf_counter` clock the loops time themselves with.

Socket time-outs are not clock readings: in lockstep a time-out is only a safety net against a peer
that has gone, never an input to the simulation.
"""

from __future__ import annotations

import math
import struct
import time
from dataclasses import dataclass
from typing import Callable, Sequence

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

    def sleep_until(self, t_sim: float) -> None:
        self.advance_to(max(t_sim, self._t))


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

    def sleep_until(self, t_sim: float) -> None:
        deadline = self.wall_of(t_sim)
        while True:
            left = deadline - self._wall()
            if left <= 0:
                return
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


def percentile(values: Sequence[float], q: float) -> float:
    """The q-th percentile (0..100) with linear interpolation between order statistics; NaN if empty."""
    if not values:
        return math.nan
    xs = sorted(values)
    if len(xs) == 1:
        return float(xs[0])
    pos = (len(xs) - 1) * q / 100.0
    lo = math.floor(pos)
    hi = min(lo + 1, len(xs) - 1)
    return float(xs[lo] + (xs[hi] - xs[lo]) * (pos - lo))


@dataclass
class TimingSummary:
    """p50 / p99 / max of a sample of durations, in milliseconds."""

    count: int
    p50_ms: float
    p99_ms: float
    max_ms: float

    def as_dict(self, prefix: str) -> dict:
        return {f"{prefix}_p50_ms": self.p50_ms, f"{prefix}_p99_ms": self.p99_ms,
                f"{prefix}_max_ms": self.max_ms, f"{prefix}_samples": self.count}


def timing_summary(seconds: Sequence[float]) -> TimingSummary:
    ms = [1000.0 * s for s in seconds]
    return TimingSummary(len(ms), percentile(ms, 50), percentile(ms, 99), max(ms) if ms else math.nan)


# Linux ioctl: the kernel's receive time stamp (struct timespec, CLOCK_REALTIME) of the last datagram
# read from a socket; it turns stamping on for the socket at the first call
_SIOCGSTAMPNS = 0x8907


def kernel_receive_wall(sock) -> float | None:
    """When the last datagram read from `sock` arrived in the kernel, on the `time.perf_counter` clock
    (the realtime stamp minus the current realtime-monotonic offset); None where the system cannot say
    (not Linux, nothing read yet). The first call turns stamping on, which the kernel does a moment
    later (deferred work); a datagram that arrived before then is given the time of this call, a later
    instant, so a latency measured to it errs long, never short."""
    try:
        import fcntl  # Unix only

        raw = fcntl.ioctl(sock.fileno(), _SIOCGSTAMPNS, bytes(16))
    except (ImportError, OSError, ValueError):
        return None
    sec, nsec = struct.unpack("qq", raw)
    return realtime_to_wall(sec + nsec * 1e-9)


def realtime_to_wall(stamp: float) -> float:
    """A CLOCK_REALTIME stamp (`time.time`'s clock, as the kernel stamps datagrams and CAN frames) on
    the `time.perf_counter` clock, through the offset between the two read now."""
    return stamp - (time.time() - time.perf_counter())


def set_realtime_priority(priority: int) -> str:
    """Ask the OS to schedule this process SCHED_FIFO at `priority` (1-99) so that a datagram wakes it
    at once instead of after the time slice of whatever else runs on the core (a real HIL bench runs
    its programs this way, e.g. under `chrt`). Returns a one-line note of what happened; never raises.
    Linux keeps 5 % of each second for normal tasks (sched_rt_runtime_us), so a runaway loop cannot
    lock the machine."""
    import os

    if priority <= 0:
        return "normal scheduling"
    if not hasattr(os, "sched_setscheduler"):
        return "SCHED_FIFO not available on this system; normal scheduling"
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(min(int(priority), 99)))
    except OSError as exc:
        return f"SCHED_FIFO {priority} refused ({exc.strerror}); normal scheduling (run as root or grant CAP_SYS_NICE)"
    return f"SCHED_FIFO priority {priority}"


def steal_seconds() -> float | None:
    """CPU time the hypervisor has taken from this (virtual) machine since boot, all CPUs: time a
    virtual CPU was ready to run and the host ran something else (/proc/stat `steal`, counted in
    USER_HZ ticks, 10 ms here). 0 on bare metal; None where the system does not say. The guest's
    load average cannot show it, and no program in the guest can avoid it."""
    import os

    try:
        with open("/proc/stat") as f:
            fields = f.readline().split()
        return int(fields[8]) / os.sysconf("SC_CLK_TCK")
    except (OSError, IndexError, ValueError):
        return None


CPU_LATENCY_DEVICE = "/dev/cpu_dma_latency"


class CpuWakeupLatency:
    """A held limit on how long an idle CPU may take to wake (Linux PM QoS, `/dev/cpu_dma_latency`).

    An idle CPU goes to sleep in its idle state: on bare metal a C-state, in a virtual machine a HLT
    that hands the virtual CPU back to the host, which must then schedule it again when a datagram or
    a timer is due for it. A limit of 0 us leaves only the polling idle state, so an idle CPU spins
    and a datagram for a process waiting on it is seen at once; this is what `cyclictest` does by
    default and how real-time benches are run. The request is system-wide, lasts as long as the file
    stays open, and the kernel drops it when the holder exits, however it exits. It costs power (no
    CPU sleeps) and, in a virtual machine, makes idle time count as busy for the host, so steal time
    grows (it is counted while a virtual CPU is runnable, and a polling one always is).

    `hold(max_us)` never raises: `note` says what happened (held, or why not: no such device on this
    system, permission refused: it needs root or write access to the device)."""

    def __init__(self, device: str = CPU_LATENCY_DEVICE):
        self.device = device
        self._fd: int | None = None
        self.note = "not held"

    @property
    def held(self) -> bool:
        return self._fd is not None

    def hold(self, max_us: int) -> str:
        import os

        if self._fd is not None:  # held already: a write updates the request (never a moment without it)
            try:
                os.write(self._fd, struct.pack("i", int(max_us)))
            except OSError as exc:
                return f"CPU wake-up latency still at the last limit ({self.device}: {exc.strerror})"
            self.note = self._held_note(max_us)
            return self.note
        try:
            fd = os.open(self.device, os.O_WRONLY)
        except FileNotFoundError:
            self.note = f"CPU wake-up latency not limited ({self.device} not on this system)"
            return self.note
        except PermissionError as exc:
            self.note = f"CPU wake-up latency not limited ({self.device}: {exc.strerror}; run as root)"
            return self.note
        except OSError as exc:
            self.note = f"CPU wake-up latency not limited ({self.device}: {exc.strerror})"
            return self.note
        try:
            os.write(fd, struct.pack("i", int(max_us)))
        except OSError as exc:
            os.close(fd)
            self.note = f"CPU wake-up latency not limited ({self.device}: {exc.strerror})"
            return self.note
        self._fd = fd
        self.note = self._held_note(max_us)
        return self.note

    def _held_note(self, max_us: int) -> str:
        return f"CPU wake-up latency held at {int(max_us)} us ({self.device}" + ("; idle CPUs poll)" if int(max_us) == 0 else ")")

    def release(self) -> None:
        import os

        if self._fd is not None:
            os.close(self._fd)
            self._fd = None
            self.note = "released"

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.release()


def current_cpu_latency_us(device: str = CPU_LATENCY_DEVICE) -> int | None:
    """The system's CPU wake-up latency limit now (the strictest request held), in us; None if the
    device cannot be read."""
    try:
        with open(device, "rb") as f:
            return struct.unpack("i", f.read(4))[0]
    except (OSError, struct.error):
        return None


def wait_readable(fds, timeout: float | None, spin_polls: int = 0) -> list:
    """`select` for readability, first polling `spin_polls` times without blocking.

    A process that sleeps in `select` must be woken for every datagram, and on a virtual machine that
    wake-up (an inter-processor interrupt) costs the *sender* 50-150 us per `sendto`. In lockstep the
    next datagram is due within a fraction of a millisecond, so a short busy poll keeps the receiver
    awake and the exchange cheap; after `spin_polls` empty polls it blocks as usual. The poll count,
    not a clock, bounds the spin: lockstep reads no clock."""
    import select

    for _ in range(spin_polls):
        ready, _, _ = select.select(fds, [], [], 0.0)
        if ready:
            return ready
    ready, _, _ = select.select(fds, [], [], timeout)
    return ready


class IdleCollector:
    """Python's garbage collector moved off a realtime loop's critical path.

    A cyclic collection starts whenever enough objects have been allocated, so with the automatic
    collector on it may run in the middle of a tick (between a sensor reading's arrival and the answer)
    and add its fraction of a millisecond (more for an older generation) to the latency. `start()`
    freezes what start-up allocated (modules, codecs: never garbage, so never scanned again) and
    turns the automatic collector off; the loop calls `collect()` where it would otherwise idle
    (after the answer is out), which runs a young-generation collection, and a full one every
    `full_every` calls. Memory stays bounded as before; only the moment of collection moves."""

    def __init__(self, full_every: int = 200):
        self.full_every = max(1, int(full_every))
        self._calls = 0
        self.enabled = False

    def start(self) -> None:
        import gc

        gc.collect()
        gc.freeze()
        gc.disable()
        self.enabled = True

    def collect(self) -> None:
        if not self.enabled:
            return
        import gc

        self._calls += 1
        gc.collect(2 if self._calls % self.full_every == 0 else 0)

    def stop(self) -> None:
        import gc

        if self.enabled:
            gc.enable()
            self.enabled = False
