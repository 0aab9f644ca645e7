"""hil.wire.clock: lockstep never touches the wall clock, paced clocks follow it at their speed, and the
timing statistics are right on hand-computed samples."""


import math
import os
import socket
import sys
import time

import pytest

from hil.wire.clock import LockstepClock, PacedClock, make_clock, wait_readable
from hil.wire.realtime import kernel_receive_wall, next_reading_due, next_wake_margin, realtime_to_wall
from hil.wire.timing import percentile, timing_summary

pytestmark = pytest.mark.serial  # realtime timing / wall-clock work counts: run alone (make test)


def test_lockstep_clock_never_reads_or_waits_on_the_wall_clock(monkeypatch):
    def forbidden(*_a, **_k):
        raise AssertionError("lockstep read the wall clock")

    for name in ("time", "monotonic", "perf_counter", "sleep", "time_ns", "monotonic_ns", "perf_counter_ns"):
        monkeypatch.setattr(time, name, forbidden)
    clock = LockstepClock()
    clock.start()
    for k in range(1, 1001):
        clock.sleep_until(k * 0.1)
        assert clock.seconds_until(k * 0.1 + 5.0) == 0.0
    assert clock.now() == pytest.approx(100.0)
    with pytest.raises(ValueError):
        clock.advance_to(50.0)


class FakeWall:
    """A wall clock that moves when the clock under test sleeps, and by 10 us per reading (a spin)."""

    def __init__(self):
        self.t = 1000.0
        self.sleeps = []

    def wall(self):
        self.t += 1e-5
        return self.t

    def sleep(self, s):
        self.sleeps.append(s)
        self.t += s


def test_paced_clock_realtime_and_accelerated_map_sim_time_to_wall_time():
    for speed in (1.0, 25.0):
        fake = FakeWall()
        clock = PacedClock(speed, wall=fake.wall, sleep=fake.sleep)
        clock.start()
        clock.sleep_until(10.0)
        # the wall moved by 10 / speed seconds (the spin tail is done by re-reading the wall)
        assert fake.t - 1000.0 == pytest.approx(10.0 / speed, abs=1e-3)
        assert clock.now() == pytest.approx(10.0, abs=1e-3 * speed)
        assert clock.seconds_until(12.0) == pytest.approx(2.0 / speed, abs=1e-3)
        assert clock.mode == ("realtime" if speed == 1 else "accelerated")


def test_a_paced_clock_past_its_deadline_returns_at_once_and_says_how_late():
    fake = FakeWall()
    clock = PacedClock(10.0, wall=fake.wall, sleep=fake.sleep)
    clock.start()
    fake.t += 0.5                        # the caller ran 0.5 s of wall time = 5 simulated s late
    late = clock.sleep_until(1.0)        # due 0.1 s after the start: 0.4 s ago
    assert late == pytest.approx(0.4, abs=1e-3)
    assert fake.sleeps == []             # no sleep at all, in particular no negative one
    assert clock.seconds_until(1.0) == 0.0
    assert clock.sleep_until(clock.now() + 1.0) == pytest.approx(0.0, abs=1e-4)  # on time: not late
    assert min(fake.sleeps) > 0


def test_wait_readable_takes_a_negative_or_nan_timeout_as_a_poll():
    a, b = socket.socketpair()
    try:
        for timeout in (-0.25, -1e-9, math.nan):
            assert wait_readable([a.fileno()], timeout) == []      # select would raise ValueError
            assert wait_readable([a.fileno()], timeout, spin_polls=3) == []
        b.send(b"x")
        assert wait_readable([a.fileno()], -1.0) == [a.fileno()]
    finally:
        a.close()
        b.close()


def test_paced_clock_really_waits():
    clock = PacedClock(50.0)
    clock.start()
    w0 = time.perf_counter()
    clock.sleep_until(1.0)           # 1 simulated second at 50x = 20 ms of wall time
    assert time.perf_counter() - w0 >= 0.0199


def test_make_clock_modes_and_bad_input():
    assert make_clock("lockstep").lockstep
    assert make_clock("realtime").speed == 1.0
    assert make_clock("accelerated", 7).speed == 7.0
    with pytest.raises(ValueError):
        make_clock("warp")
    with pytest.raises(ValueError):
        make_clock("realtime", 3)
    with pytest.raises(ValueError):
        PacedClock(0.0)
    with pytest.raises(ValueError):
        PacedClock(math.inf)


def test_percentiles_and_summaries_by_hand():
    assert percentile([3, 1, 2], 50) == 2
    assert percentile([0, 10], 99) == pytest.approx(9.9)
    assert math.isnan(percentile([], 50))
    s = timing_summary([0.001, 0.002, 0.003])
    assert (s.count, s.p50_ms, s.max_ms) == (3, pytest.approx(2.0), pytest.approx(3.0))
    assert s.as_dict("latency")["latency_p50_ms"] == pytest.approx(2.0)


def test_idle_collector_turns_automatic_collection_off_and_collects_cycles_when_asked():
    import gc
    import weakref

    from hil.wire.realtime import IdleCollector

    class Node:
        pass

    collector = IdleCollector(full_every=3)
    collector.start()
    try:
        assert not gc.isenabled()
        a, b = Node(), Node()
        a.other, b.other = b, a            # a reference cycle: only the cyclic collector frees it
        probe = weakref.ref(a)
        del a, b
        for _ in range(2000):              # allocations that would trigger an automatic collection
            [Node() for _ in range(10)]
        assert probe() is not None         # nothing collected behind the loop's back
        collector.collect()                # the idle-time collection frees the young cycle
        assert probe() is None
    finally:
        collector.stop()
        gc.unfreeze()
    assert gc.isenabled()                  # stop() gives the automatic collector back


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="SIOCGSTAMPNS is Linux's")
def test_kernel_receive_stamp_is_the_arrival_not_the_read():
    rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        rx.bind(("127.0.0.1", 0))
        rx.settimeout(1.0)
        kernel_receive_wall(rx)  # the first call turns stamping on, which the kernel does a moment later:
        deadline = time.monotonic() + 5.0  # until then a datagram is given the time it is read
        while time.monotonic() < deadline:
            tx.sendto(b"probe", rx.getsockname())
            time.sleep(0.02)
            rx.recv(16)
            if time.perf_counter() - kernel_receive_wall(rx) > 0.01:
                break
        sent = time.perf_counter()
        tx.sendto(b"x", rx.getsockname())
        time.sleep(0.05)  # the datagram waits in the socket; its stamp must not move with the read
        rx.recv(16)
        read = time.perf_counter()
        arrived = kernel_receive_wall(rx)
        assert arrived is not None
        assert sent - 0.002 <= arrived <= sent + 0.02   # near the send (allowing clock-offset noise)
        assert read - arrived >= 0.03                   # well before the read
    finally:
        rx.close()
        tx.close()


def test_the_next_reading_is_due_on_the_sensor_s_grid_whatever_came_late():
    period = 0.1
    due = next_reading_due(None, 10.0003, period)  # the first reading: its arrival + a period
    assert due == pytest.approx(10.1003)
    # readings 0.3 ms after their grid point, then one 4 ms late (a late wake-up, a late datagram):
    # the late one moves the estimate a tenth of the way only, so the next window stays on the grid
    due = next_reading_due(due, 10.1043, period)
    assert due == pytest.approx(10.2003 + 0.1 * 0.004)
    # an early one moves it at once
    assert next_reading_due(10.3, 10.2995, period) == pytest.approx(10.3995)
    # readings that never came (an outage of 5 s) count whole periods: 3 ms late on the grid, not 5 s
    assert next_reading_due(10.3, 15.3033, period) == pytest.approx(15.4 + 0.1 * 0.0033)
    # a grid that really moved (the sensor restarted 30 ms later) is followed within a few dozen periods
    due, t = 10.0, 10.03
    for _ in range(40):
        due = next_reading_due(due, t, period)
        t += period
    assert abs(due - t) < 0.001


def test_the_wake_margin_jumps_to_a_late_wake_up_and_shrinks_again():
    margin = next_wake_margin(0.0, 0.004, cap=0.025)  # a timer that fired 4 ms late
    assert margin == pytest.approx(0.004)
    assert next_wake_margin(margin, 0.001, cap=0.025) == pytest.approx(0.004 * 0.95)  # prompt again: shrinks
    assert next_wake_margin(margin, None, cap=0.025) == pytest.approx(0.004 * 0.95)  # woken early: no news
    assert next_wake_margin(margin, 0.5, cap=0.025) == 0.025  # never more than the cap (polled, not slept)
    for _ in range(100):
        margin = next_wake_margin(margin, 0.0, cap=0.025)
    assert margin < 0.0001


def test_realtime_to_wall_maps_time_time_onto_perf_counter():
    now_wall, now_real = time.perf_counter(), time.time()
    assert realtime_to_wall(now_real) == pytest.approx(now_wall, abs=0.002)
    assert realtime_to_wall(now_real - 1.5) == pytest.approx(now_wall - 1.5, abs=0.002)


def _cpu_latency_writable() -> bool:
    import os

    from hil.wire.realtime import CPU_LATENCY_DEVICE

    return os.path.exists(CPU_LATENCY_DEVICE) and os.access(CPU_LATENCY_DEVICE, os.W_OK)


@pytest.mark.skipif(not _cpu_latency_writable(), reason="needs a writable /dev/cpu_dma_latency (Linux, root)")
def test_cpu_wakeup_latency_is_held_while_open_and_dropped_on_release():
    from hil.wire.realtime import CpuWakeupLatency, current_cpu_latency_us

    before = current_cpu_latency_us()
    assert before is not None and before > 0   # nothing else holds 0 during the tests
    with CpuWakeupLatency() as limit:
        assert limit.hold(0) == "CPU wake-up latency held at 0 us (/dev/cpu_dma_latency; idle CPUs poll)"
        assert limit.held and current_cpu_latency_us() == 0
        limit.hold(min(before - 1, 50))          # a second hold replaces the first request
        assert current_cpu_latency_us() == min(before - 1, 50)
    assert not limit.held and current_cpu_latency_us() == before


def test_cpu_wakeup_latency_that_cannot_be_held_says_why_and_never_raises(tmp_path):
    from hil.wire.realtime import CpuWakeupLatency, current_cpu_latency_us

    missing = CpuWakeupLatency(str(tmp_path / "no_such_device"))
    assert missing.hold(0) == f"CPU wake-up latency not limited ({tmp_path / 'no_such_device'} not on this system)"
    assert not missing.held
    refused = CpuWakeupLatency(str(tmp_path))  # a directory: open for writing fails (EISDIR)
    assert refused.hold(0).startswith(f"CPU wake-up latency not limited ({tmp_path}: ")
    assert not refused.held
    refused.release()  # releasing what was never held is harmless
    assert current_cpu_latency_us(str(tmp_path / "no_such_device")) is None


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="/proc/stat is Linux's")
def test_steal_seconds_reads_the_hypervisors_share_and_never_goes_back():
    from hil.wire.realtime import steal_seconds

    first = steal_seconds()
    busy_until = time.perf_counter() + 0.05
    while time.perf_counter() < busy_until:
        pass
    second = steal_seconds()
    assert first is not None and 0.0 <= first <= second
    assert second - first < 0.05 * (os.cpu_count() or 1) + 0.02  # at most all CPUs' time
