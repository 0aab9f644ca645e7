"""What the two programs (`autopilot`, `plant-emulator`) share as processes, beyond codecs, the clock
and their wire node (`hil.wire.node`): the per-phase cost timer the wire benchmark reads, the stop
request both raise from their signal handlers, the command-line flags both take for addresses, timing
and fault injection, and what those flags ask of the OS for realtime (`apply_realtime_tuning`).
Imports neither program."""

from __future__ import annotations

import argparse
import math
import os
import sys
import time
from collections import Counter


class PhaseTimer:
    """Per-phase accumulators (ns) for the wire benchmark, only with --profile-costs: wall time
    (`ns`, what the phase took, waiting included) and this thread's CPU time (`cpu_ns`, what it cost
    the machine: on a shared, loaded machine the wall split counts the time other programs held the
    CPU, the CPU split does not). Lockstep results never depend on them: nothing reads the timer but
    the stats file."""

    def __init__(self, enabled: bool):
        self.enabled = enabled
        self.ns: Counter = Counter()
        self.cpu_ns: Counter = Counter()
        self._t = 0
        self._c = 0

    def start(self) -> None:
        if self.enabled:
            self._t = time.perf_counter_ns()
            self._c = time.thread_time_ns()

    def lap(self, phase: str) -> None:
        if self.enabled:
            now, cpu = time.perf_counter_ns(), time.thread_time_ns()
            self.ns[phase] += now - self._t
            self.cpu_ns[phase] += cpu - self._c
            self._t, self._c = now, cpu

    def as_stats(self) -> dict:
        """The stats file's ``cost_ns`` (wall) and ``cost_cpu_ns`` (CPU) per phase."""
        return {"cost_ns": dict(self.ns), "cost_cpu_ns": dict(self.cpu_ns)}


class StopRequested(BaseException):
    """A stop signal (SIGTERM, SIGINT) raised out of a program's signal handler, whatever code was
    running. A BaseException, as KeyboardInterrupt is, so that no ``except Exception`` on its way (a
    rehearsal's guard, a best-effort close, a bus ignoring a datagram it cannot unpack) can swallow
    it: a signal landing in one of those must still end the program with its final order and logs.
    Each program raises its own subclass."""


def nmea_address(text: str) -> int:
    """argparse type: an NMEA 2000 source address 0..253 (decimal or 0x..)."""
    try:
        value = int(text, 0)
    except ValueError:
        raise argparse.ArgumentTypeError(f"NMEA 2000 source address 0..253 expected, got {text!r}") from None
    if not 0 <= value <= 253:
        raise argparse.ArgumentTypeError(f"NMEA 2000 source address 0..253 expected, got {text}")
    return value


def pgn_rate_arg(text: str) -> tuple[int, float]:
    """argparse type of --can-rate: PGN=HZ, a PGN number and a rate in Hz (more than 0, at most 100)."""
    pgn, sep, hz = text.partition("=")
    try:
        pgn_value, hz_value = int(pgn, 0), float(hz)
    except ValueError:
        pgn_value, hz_value = None, float("nan")
    if not sep or pgn_value is None or not 0 <= pgn_value <= 0x1FFFF or not 0 < hz_value <= 100:
        raise argparse.ArgumentTypeError(f"PGN=HZ expected (e.g. 129026=4, a rate more than 0 and at most 100 Hz), "
                                         f"got {text!r}")
    return pgn_value, hz_value


LOCKSTEP_SPIN_POLLS = 3000  # about 1-3 ms of polling: longer than one lockstep exchange (docs/bench.md)


def spin_polls_arg(text: str) -> int | None:
    """argparse type of --spin-polls: a count 0..10**6, or ``auto`` (None)."""
    if text.strip().lower() == "auto":
        return None
    return _bounded_int(text, 0, 1_000_000, "a poll count 0..1000000 or 'auto'")


def _bounded_int(text: str, lo: int, hi: int, expected: str) -> int:
    """An integer flag value in lo..hi, else an argparse error saying `expected`."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{expected} expected, got {text!r}") from None
    if not lo <= value <= hi:
        raise argparse.ArgumentTypeError(f"{expected} expected, got {text}")
    return value


def spin_polls_for(requested: int | None, lockstep: bool, cpus: int | None = None) -> int:
    """The busy polls a program makes before each blocking wait (`hil.wire.clock.wait_readable`).

    Only lockstep spins: there the other program answers within a fraction of a millisecond, and a
    receiver that is still polling spares the sender the wake-up of a sleeping peer (an inter-processor
    interrupt on a virtual machine, 30-150 us per datagram). ``None`` (auto) spins only with two or
    more CPUs, where each program has one to spin on; on one CPU a spinning receiver would only delay
    the sender it waits for. Realtime never spins here: its waits are timed to the wall clock and have
    their own polling window (``--rt-spin-ms``)."""
    if not lockstep:
        return 0
    if requested is not None:
        return max(0, requested)
    cpus = os.cpu_count() if cpus is None else cpus
    return LOCKSTEP_SPIN_POLLS if (cpus or 1) >= 2 else 0


def add_runtime_arguments(p: argparse.ArgumentParser) -> None:
    """The timing, profiling and fault-injection flags both programs take."""
    p.add_argument("--profile-costs", action="store_true", help="measure per-phase costs (benchmark)")
    p.add_argument("--spin-polls", type=spin_polls_arg, default=None, metavar="N|auto",
                   help="lockstep: non-blocking polls before each blocking wait (default auto: "
                        f"{LOCKSTEP_SPIN_POLLS} with 2 or more CPUs, 0 on one; 0 = always block at once)")
    p.add_argument("--rt-spin-ms", type=_spin_ms, default=None, metavar="MS",
                   help="realtime: poll without sleeping for MS around the expected next message "
                        "(default 3 for the plant, 2 for the autopilot; 0 = always sleep)")
    p.add_argument("--rehearse-ms", type=_lead_ms, default=2.0, metavar="MS",
                   help="realtime: run the next tick's code once on the last tick's data MS before it is "
                        "due, with no effect, to have it in the CPU caches (default 2)")
    p.add_argument("--no-rehearse", action="store_true", help="realtime: no rehearsal (cache warming)")
    p.add_argument("--rt-priority", type=rt_priority_arg, default=0, metavar="N",
                   help="run SCHED_FIFO at priority N (1-99) for low latency in realtime; 0 = normal (default)")
    p.add_argument("--rt-cpu-latency-us", type=cpu_latency_arg, default=None, metavar="US",
                   help="hold the CPUs' wake-up latency limit at US microseconds while running "
                        "(/dev/cpu_dma_latency, as cyclictest does; 0: idle CPUs poll instead of sleeping; "
                        "needs root; default: not held)")
    p.add_argument("--can-rate", type=pgn_rate_arg, action="append", default=[], metavar="PGN=HZ",
                   help="send PGN at most HZ times a second (repeatable; default: the NMEA 2000 rates in "
                        "docs/protocol.md). The plant: 127245, 127250, 127251, 61444 (EEC1), 127488, 129025, 129026 "
                        "(heading and rate of turn at least at the control rate); the autopilot: 129283, 127237")
    p.add_argument("--fault-crash-at", type=float, default=None, metavar="T",
                   help="fault injection: crash at simulated time T (bench tests)")


def ms_option(name: str, ms: float | None, zero=0.0) -> dict:
    """A millisecond flag as the keyword argument `name` (seconds) of a program's options: nothing
    when the flag was not given (the option's own default stands), `zero` for 0 (None where 0 means
    off), else ms / 1000."""
    if ms is None:
        return {}
    return {name: ms / 1000.0 if ms else zero}


def rehearsal_lead(args: argparse.Namespace) -> float | None:
    """Seconds before a tick to rehearse it (``--rehearse-ms``), None with ``--no-rehearse``."""
    return None if args.no_rehearse else args.rehearse_ms / 1000.0


def number_arg(accept, expected: str, what: str = "a number"):
    """An argparse type for a numeric flag: a number (`what`, in the error for text that is not one)
    for which `accept(value)` holds (NaN never does), else an error saying `expected`."""

    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{what} expected, got {text!r}") from None
        if not accept(value):
            raise argparse.ArgumentTypeError(f"{expected} expected, got {text}")
        return value

    return parse


def milliseconds_arg(accept, expected: str):
    """An argparse type for a duration flag in ms (`number_arg` saying milliseconds)."""
    return number_arg(accept, expected, "milliseconds")


def positive_arg(what: str):
    """An argparse type for a positive, finite number; `what` ("a number of seconds", "a factor") names it
    in the errors ("a positive number of seconds expected, got -1")."""
    return number_arg(lambda value: value > 0 and math.isfinite(value), f"a positive {what.removeprefix('a ')}", what)


_lead_ms = milliseconds_arg(lambda ms: 0 < ms < 1000, "more than 0 and under 1000 ms")  # --rehearse-ms
_spin_ms = milliseconds_arg(lambda ms: 0 <= ms < 1000, "0 to under 1000 ms")  # --rt-spin-ms


def rt_priority_arg(text: str) -> int:
    """argparse type of --rt-priority: 0 (normal scheduling) or a SCHED_FIFO priority 1..99."""
    return _bounded_int(text, 0, 99, "a priority 0..99 (0 = normal scheduling)")


def cpu_latency_arg(text: str) -> int:
    """argparse type of --rt-cpu-latency-us: a wake-up latency limit 0..1000000 us."""
    return _bounded_int(text, 0, 1_000_000, "a latency 0..1000000 us")


def apply_realtime_tuning(program: str, args: argparse.Namespace, say=None):
    """What ``--rt-priority`` and ``--rt-cpu-latency-us`` ask of the OS, each said in one line on
    stderr as `program: ...`. Returns the held `hil.wire.realtime.CpuWakeupLatency` (the caller keeps it for
    the life of its loop and releases it after), or None when none was asked for."""
    from hil.wire.realtime import CpuWakeupLatency, set_realtime_priority

    say = say or (lambda line: print(line, file=sys.stderr))
    if args.rt_priority:
        say(f"{program}: {set_realtime_priority(args.rt_priority)}")
    if args.rt_cpu_latency_us is None:
        return None
    limit = CpuWakeupLatency()
    say(f"{program}: {limit.hold(args.rt_cpu_latency_us)}")
    return limit
