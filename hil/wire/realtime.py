"""What a realtime loop asks of the OS, and what the OS can tell it: SCHED_FIFO
(`set_realtime_priority`), the CPU wake-up latency limit (`CpuWakeupLatency`, PM QoS: idle CPUs poll
instead of sleeping), the CPU time a hypervisor took (`steal_seconds`), the kernel's receive stamp of a
datagram (`kernel_receive_wall`, `realtime_to_wall`), when a periodic sensor's next reading is due
(`next_reading_due`), how early to end a sleep before it (`next_wake_margin`) and the garbage
collector moved off the critical path (`IdleCollector`). Both programs use these in realtime and
accelerated modes; lockstep needs none."""

from __future__ import annotations

import math
import struct
import time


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


LATE_ARRIVAL_WEIGHT = 0.1  # how far one late reading moves the estimate of a sensor's grid


def next_reading_due(predicted: float | None, arrival: float, period: float) -> float:
    """When the next reading of a periodic sensor is due (wall seconds), from when this one arrived
    and when it was predicted to (None: no prediction yet). The sensor sends on a grid of its own; a
    reading arrives on it or later, never earlier (on a virtual machine a loopback datagram can reach
    the socket milliseconds late, and a process woken by it starts later still). So a reading earlier
    than predicted moves the estimate at once, and a later one only a tenth of the way
    (`LATE_ARRIVAL_WEIGHT`): enough to follow a grid that really moved within a few dozen periods.
    Readings that did not come (an outage, a skipped tick) count whole periods: the prediction moves
    on by them first. Timing the next reading from the last one's arrival alone would, after one late
    arrival, put the moment before the next reading (the autopilot's rehearsal) after it."""
    if predicted is None or arrival <= predicted:
        return arrival + period
    predicted += math.floor((arrival - predicted) / period) * period  # the grid point at or before it
    return predicted + LATE_ARRIVAL_WEIGHT * (arrival - predicted) + period


WAKE_MARGIN_DECAY = 0.95  # per sleep: how fast the margin shrinks again once wake-ups are prompt


def next_wake_margin(margin: float, late: float | None, cap: float) -> float:
    """How much earlier than its target a timed sleep should end (seconds), from the margin so far
    and how late the last sleep ended past its own target (None: it ended early, woken by other
    traffic, which says nothing). A virtual CPU can wake a timer milliseconds late for seconds at a
    time while the host is busy, then promptly again: the margin jumps to the last lateness and
    shrinks by `WAKE_MARGIN_DECAY` a sleep, at most `cap` (the time polled instead of slept)."""
    margin *= WAKE_MARGIN_DECAY
    if late is not None and late > margin:
        margin = late
    return min(margin, cap)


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
