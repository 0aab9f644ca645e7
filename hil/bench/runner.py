"""The two-process bench behind `hil run` (no `--in-process`): start `autopilot` and `plant-emulator` as
separate OS processes, wire their MAVLink port and CAN bus, supervise them, collect the results.

`run_over_wire(scenario, scenario_path, mode, speed, out_dir, progress) -> metrics` does, in order:

1. check the output directory (`hil.bench.outdir.check_out_dir`: a file there is a clear error) and
   validate the scenario's optional `[wire]` and `[sensors]` tables (`wire_config`, and
   `plant_emulator.sensors.sensor_config`) — a bad field fails before anything starts;
2. pre-flight the wire: the MAVLink UDP port (a free loopback port, or the configured one, which must
   be free), the CAN bus spec (opened once with `hil.wire.bus.open_bus` and closed) and the CAN
   profile, so "port in use", "bus cannot be opened" and a bad profile are clear errors, not a
   child's traceback (the bus and the profile while the programs start: a failure stops them);
3. write the autopilot's own configuration file (`autopilot.toml`, the form field integration uses)
   and the run manifest `run.json`;
4. start the plant emulator, which opens its bus first thing and prints LISTENING, then at once the
   autopilot (the two import their modules and open their links on a core each, so their
   start-ups overlap; the autopilot prints READY); the plant begins at the autopilot's HEARTBEAT,
   which the autopilot sends at start and again as soon as it hears the plant's devices claim
   their addresses, prints RUNNING, then DONE at the end; while they start, check the bus and the
   CAN profile (step 2) and write the manifest;
5. supervise: every wait has a time-out; a child that exits early is named with the tail of its
   stderr and the other is stopped (SIGTERM, then SIGKILL); progress is shown on a terminal;
6. stop the autopilot with SIGTERM (it sends its final midships order, says "run finished" and exits
   0; an interrupted or failed run stops what still runs with SIGINT instead), then compute
   `metrics.json` from the plant's `states.csv` (same keys as the in-process run, plus the latency
   and jitter figures the plant measured in realtime/accelerated) and build the report (its two
   plots drawn at once, `hil.bench.report.draw_plots`; what it imports, scipy.signal and matplotlib,
   imported in a thread during the run).

Outputs in `out_dir`: states.csv, can.log, mavlink.tlog, metrics.json, run.json, autopilot.toml,
autopilot.csv, plant_stats.json, autopilot_stats.json, report.md, track.png, timeseries.png, and each
child's stderr (`plant-emulator.stderr`, `autopilot.stderr`). `metrics["report"]` is the report path.
The process faults of `[[faults]]` (`kill_plant`, `kill_autopilot`) are done here, by `ProcessFaults`
(with them also plant_checkpoint.json and autopilot.killed-N.csv; docs/faults.md).
The protocol, the `[wire]` table and the failure handling are described in docs/bench.md.
"""

from __future__ import annotations

import json
import math
import os
import pathlib
import signal
import socket
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field

from hil.wire.realtime import steal_seconds
from hil.wire.errors import UserError, WireSetupError
from hil.wire.schema import Table

# wire defaults when the scenario has no [wire] table
DEFAULT_WIRE = {
    "bus": "udp_multicast",        # socketcan:vcan0 on a Linux bench
    "mavlink_port": 0,             # 0: pick a free loopback port
    "source": "nmea2000",          # where the autopilot reads position and heading: nmea2000 | mavlink
    "orders": "can",               # which orders the plant applies: can | mavlink (the other is logged)
    "lockstep_timeout_s": 2.0,     # the plant's wait for the answer to one tick (safety net only)
    "rt_priority": 0,              # realtime/accelerated: SCHED_FIFO priority of both programs (0 = normal)
    "rt_cpu_latency_us": -1,       # realtime/accelerated: CPU wake-up latency limit held while running (-1 = none)
    "can_profile": "default",      # CAN profile (name or TOML path) both programs use
}
START_TIMEOUT_S = 30.0   # a child must say READY within this (imports and socket setup)
STOP_TIMEOUT_S = 5.0     # after SIGTERM, before SIGKILL


@dataclass(frozen=True)
class WireConfig:
    bus: str
    mavlink_port: int
    source: str
    orders: str
    lockstep_timeout_s: float
    rt_priority: int = 0
    rt_cpu_latency_us: int = -1
    can_profile: str = "default"


def wire_config(table: dict | None, source="scenario") -> WireConfig:
    """Validate a scenario's `[wire]` table (None or {} gives the defaults)."""
    t = Table(source, "wire", dict(table or {}))
    d = DEFAULT_WIRE
    config = WireConfig(
        bus=t.string("bus", d["bus"]),
        mavlink_port=t.integer("mavlink_port", d["mavlink_port"], min_value=0, max_value=65535,
                               expected="0 (pick a free port) or 1-65535"),
        source=t.string("source", d["source"], choices=("nmea2000", "mavlink")),
        orders=t.string("orders", d["orders"], choices=("can", "mavlink")),
        lockstep_timeout_s=t.number("lockstep_timeout_s", d["lockstep_timeout_s"], positive=True),
        rt_priority=t.integer("rt_priority", d["rt_priority"], min_value=0, max_value=99,
                              expected="0 (normal scheduling) or a SCHED_FIFO priority 1-99"),
        rt_cpu_latency_us=t.integer("rt_cpu_latency_us", d["rt_cpu_latency_us"], min_value=-1, max_value=1_000_000,
                                    expected="-1 (not held) or a CPU wake-up latency limit 0-1000000 us"),
        can_profile=t.string("can_profile", d["can_profile"]))
    t.finish(known=DEFAULT_WIRE, what="key")
    return config


def can_profile_of(scenario, wire: WireConfig) -> str:
    """The CAN profile both programs load: `[wire] can_profile`, a name or a TOML path relative to
    the scenario file."""
    profile = wire.can_profile
    if profile.endswith(".toml") and not pathlib.Path(profile).is_absolute():
        profile = str((pathlib.Path(scenario.path).parent / profile).resolve())
    return profile


TIMING_KEYS = ("latency_p50_ms", "latency_p99_ms", "latency_max_ms", "jitter_p50_ms", "jitter_p99_ms", "jitter_max_ms",
               "late_ticks", "late_tick_tolerance_ms", "tick_late_p99_ms", "tick_late_max_ms")


def autopilot_clock(out: pathlib.Path, mode: str | None = None):
    """A function taking a time on the autopilot's clock to the plant's. Lockstep: the identity (the
    autopilot's time is the plant's: the plant logs each answer at its tick's own time, so the
    offsets below are all 0.0), returned at once when `mode` says "lockstep", without the parse of
    the whole tlog (about a second of pymavlink for the seed route). Realtime and accelerated: the
    autopilot runs its own clock from its start (a restart sets it back to 0), while the plant's
    time falls behind the wall clock when it runs late; so the offset is taken locally, from the
    answers (HIL_ACTUATOR_CONTROLS) in the tlog just before the time asked for: the plant's receive
    time minus the tick time the answer carries, the median of the last 20, over the autopilot run
    whose records are read (the answers after the last time their stamps went back)."""
    if mode == "lockstep":
        return lambda t: t
    import numpy as np

    from hil.wire.logs import read_tlog

    path = out / "mavlink.tlog"
    pairs = []
    if path.exists():
        pairs = [(msg.time_usec * 1e-6, t) for t, msg in read_tlog(path) if msg.get_type() == "HIL_ACTUATOR_CONTROLS"]
    for k in range(len(pairs) - 1, 0, -1):
        if pairs[k][0] < pairs[k - 1][0] - 1.0:
            pairs = pairs[k:]
            break
    if not pairs:
        return lambda t: t
    stamps = np.array([p[0] for p in pairs])
    diffs = np.array([p[1] - p[0] for p in pairs])

    def to_plant(t: float) -> float:
        k = int(np.searchsorted(stamps, t, side="right"))
        window = diffs[max(0, k - 20):k] if k > 0 else diffs[:20]
        return float(t + np.median(window))

    return to_plant


def autopilot_alerts(out_dir, mode: str | None = None) -> list:
    """metrics.json's ``alerts`` of a two-process run: every alert state change the autopilot kept
    in its stats file (``autopilot_stats.json``), {t_s, id, severity, state, text}, its times taken
    from the autopilot's clock to the plant's (`autopilot_clock`, given the run's `mode`: in realtime
    and accelerated runs the autopilot keeps its own clock from its start), so they stand on the time
    axis of states.csv and the faults' windows; empty without the file."""
    path = pathlib.Path(out_dir) / "autopilot_stats.json"
    try:
        alerts = json.loads(path.read_text()).get("alerts")
    except (OSError, ValueError, AttributeError):
        return []
    if not isinstance(alerts, list):
        return []
    clock = autopilot_clock(pathlib.Path(out_dir), mode)
    out = []
    for a in alerts:
        if isinstance(a, dict) and isinstance(a.get("t_s"), (int, float)):
            a = {**a, "t_s": round(clock(float(a["t_s"])), 3)}
        out.append(a)
    return out


def run_figures(mode: str | None, speed: float | None, stats: dict | None, host_steal_ms: float | None) -> dict:
    """The metrics.json keys of a two-process run beyond the track metrics, in their order: ``mode``;
    realtime/accelerated ``speed``, the plant's latency and jitter summaries (`stats`, its
    plant_stats.json) and ``host_steal_ms``; ``lockstep_timeouts``. `hil report DIR` calls it too, so a
    report rebuilt from a run directory has the run's own rows; without `stats` the plant's figures
    are left out (a directory holding only the logs)."""
    out: dict = {}
    if mode:
        out["mode"] = mode
    if mode and mode != "lockstep":
        out["speed"] = speed
        if stats is not None:
            out.update({key: stats.get(key) for key in TIMING_KEYS})
        out["host_steal_ms"] = host_steal_ms
    if stats is not None:
        out["lockstep_timeouts"] = stats.get("lockstep_timeouts", 0)
    return out


def _preload_report(plots: bool = True) -> None:
    """Import what the end of the run needs and the programs do not: scipy.signal (about 1 s, for the
    metrics' rudder-order filter) and, with `plots`, matplotlib (0.4-0.5 s, the report's plots),
    during the run, off the path to the first tick: the two programs start at once, one on each core,
    but in lockstep they then take turns (one waits while the other works), so a core is mostly free.
    The end of the run then finds them imported; a failure here is left for it to raise itself."""
    try:
        import scipy.signal  # noqa: F401
    except Exception:
        pass
    if not plots:
        return
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot  # noqa: F401
    except Exception:
        pass


def realtime_tuning_flags(wire: WireConfig, mode: str) -> list[str]:
    """The OS tuning flags `[wire]` gives both programs: none in lockstep (its handshake sets the pace
    and its waits spin already), else ``--rt-priority`` and ``--rt-cpu-latency-us`` as configured.
    They go before the caller's own child flags, so an explicit flag there wins."""
    if mode == "lockstep":
        return []
    flags = ["--rt-priority", str(wire.rt_priority)] if wire.rt_priority else []
    if wire.rt_cpu_latency_us >= 0:
        flags += ["--rt-cpu-latency-us", str(wire.rt_cpu_latency_us)]
    return flags


# ---------------------------------------------------------------- pre-flight of the wire

def free_udp_port(host: str = "127.0.0.1") -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind((host, 0))
        return s.getsockname()[1]


def free_udp6_port() -> int:
    """A UDP port no socket holds on IPv6 (used to give each run its own udp_multicast bus port)."""
    with socket.socket(socket.AF_INET6, socket.SOCK_DGRAM) as s:
        s.bind(("::", 0))
        return s.getsockname()[1]


def check_udp_port_free(port: int, host: str = "127.0.0.1") -> None:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        try:
            s.bind((host, port))
        except OSError as exc:
            raise WireSetupError(f"MAVLink UDP port {host}:{port} is in use ({exc.strerror}); "
                                 f"free it or set [wire] mavlink_port = 0 to pick a free port") from None


def preflight_bus(spec: str) -> None:
    """Open and close the bus once so a bus that cannot exist fails here, clearly."""
    from hil.wire.bus import open_bus

    try:
        bus = open_bus(spec)
    except UserError:
        raise
    except Exception as exc:  # python-can raises its own types; name the spec
        raise WireSetupError(f"CAN bus {spec!r} cannot be opened: {exc}") from None
    try:
        bus.shutdown()
    except Exception:
        pass


# ---------------------------------------------------------------- child processes

@dataclass
class Child:
    """One supervised program: stdout lines collected by a thread, stderr kept in a file."""

    name: str
    argv: list
    stderr_path: pathlib.Path
    env: dict | None = None
    proc: subprocess.Popen | None = None
    lines: list = field(default_factory=list)
    _cond: threading.Condition = field(default_factory=threading.Condition)
    _reader: threading.Thread | None = None

    def start(self, append: bool = False) -> None:
        """Start the program; `append`: its stderr goes on after an earlier run's (a restart)."""
        self.lines = []
        self._stderr = open(self.stderr_path, "ab" if append else "wb")
        self.proc = subprocess.Popen(self.argv, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                                     stderr=self._stderr, env=self.env, start_new_session=True)
        self._reader = threading.Thread(target=self._read, name=f"{self.name}-stdout", daemon=True)
        self._reader.start()

    def _read(self) -> None:
        for raw in self.proc.stdout:
            line = raw.decode("utf-8", "replace").rstrip("\n")
            with self._cond:
                self.lines.append(line)
                self._cond.notify_all()
        with self._cond:
            self._cond.notify_all()

    def alive(self) -> bool:
        return self.proc is not None and self.proc.poll() is None

    def wait_line(self, prefix: str, timeout: float, others=()) -> str:
        """Wait for a stdout line starting with `prefix`; fail if this child or one of `others` dies."""
        deadline = time.monotonic() + timeout
        seen = 0
        while True:
            with self._cond:
                for line in self.lines[seen:]:
                    if line.startswith(prefix):
                        return line
                seen = len(self.lines)
                self._cond.wait(timeout=0.05)
            for c in (self, *others):
                if not c.alive():
                    raise c.died_error(f"while the bench waited for {self.name} to report {prefix}")
            if time.monotonic() > deadline:
                raise UserError(f"{self.name} did not report {prefix} within {timeout:.0f} s; "
                                f"end of its stderr:\n{self.stderr_tail()}")

    def stderr_tail(self, lines: int = 15) -> str:
        try:
            self._stderr.flush()
        except Exception:
            pass
        try:
            text = self.stderr_path.read_text(errors="replace").rstrip()
        except OSError:
            return "(no stderr)"
        tail = text.splitlines()[-lines:]
        return "\n".join("    " + t for t in tail) if tail else "    (stderr empty)"

    def died_error(self, when: str) -> UserError:
        rc = self.proc.poll()
        how = f"was killed by signal {-rc}" if rc is not None and rc < 0 else f"exited with status {rc}"
        return UserError(f"{self.name} {how} {when}; end of its stderr ({self.stderr_path}):\n{self.stderr_tail()}")

    def kill(self) -> None:
        """SIGKILL, as a crash: no handler runs, nothing is flushed or said; wait for the exit."""
        if self.proc is not None and self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait(timeout=STOP_TIMEOUT_S)
        self._release()

    def _release(self) -> None:
        """After the exit: the stdout reader joined, the stderr file closed."""
        if self._reader is not None:
            self._reader.join(timeout=1.0)
        try:
            self._stderr.close()
        except Exception:
            pass

    def stop(self, timeout: float = STOP_TIMEOUT_S, signum: int = signal.SIGTERM) -> int | None:
        """`signum` (SIGTERM: the run finished; SIGINT: it was interrupted or failed), wait, then
        SIGKILL. Returns the exit status."""
        if self.proc is None:
            return None
        if self.proc.poll() is None:
            try:
                self.proc.send_signal(signum)
                self.proc.wait(timeout=timeout)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                try:
                    self.proc.wait(timeout=timeout)
                except subprocess.TimeoutExpired:
                    pass
        self._release()
        return self.proc.poll()


def _stop_all(children) -> None:
    """Stop what still runs of an interrupted or failed run: SIGINT, as a Ctrl-C at each program
    would be (SIGTERM is kept for the end of a finished run, which the autopilot reports as such)."""
    for c in children:
        if c is not None:
            c.stop(signum=signal.SIGINT)


# ---------------------------------------------------------------- progress

class Progress:
    """A one-line progress display on a terminal (stderr); silent otherwise."""

    def __init__(self, enabled: bool, total_s: float, label: str):
        self.enabled = enabled
        self.total = max(total_s, 1e-9)
        self.label = label
        self.last = 0.0

    def update(self, t_sim: float, wp: str = "") -> None:
        if not self.enabled:
            return
        now = time.monotonic()
        if now - self.last < 0.2:
            return
        self.last = now
        frac = min(1.0, t_sim / self.total)
        bar = "#" * int(30 * frac) + "-" * (30 - int(30 * frac))
        sys.stderr.write(f"\r{self.label} [{bar}] t={t_sim:7.1f}/{self.total:.0f} s {wp}   ")
        sys.stderr.flush()

    def done(self) -> None:
        if self.enabled:
            sys.stderr.write("\n")
            sys.stderr.flush()


# ---------------------------------------------------------------- the run

def _python_module(module: str) -> list:
    return [sys.executable, "-m", module]


def child_env() -> dict:
    env = dict(os.environ)
    env.setdefault("PYTHONUNBUFFERED", "1")
    env["MPLBACKEND"] = "Agg"
    return env


def run_info(scenario, ship, mode: str):
    from hil.bench.report import RunInfo

    points = scenario.route.waypoints_ne_m
    return RunInfo(name=scenario.name, mode=mode, route_north_m=[p[0] for p in points],
                   route_east_m=[p[1] for p in points],
                   switching_radius_m=scenario.route.switch_radius_lpp * ship.Lpp, ship=ship.name,
                   lpp_m=ship.Lpp, beam_m=ship.B)


def _clean_outputs(out: pathlib.Path) -> None:
    for name in ("faults.csv", "states.csv", "can.log", "mavlink.tlog", "metrics.json", "plant_stats.json", "autopilot_stats.json",
                 "autopilot.csv", "report.md", "track.png", "timeseries.png", "states_from_logs.csv",
                 "plant_checkpoint.json", "plant_checkpoint.json.tmp"):
        try:
            (out / name).unlink()
        except FileNotFoundError:
            pass
    for path in out.glob("autopilot.killed-*.csv"):
        path.unlink()


class ProcessFaults:
    """The process faults of a run (`kill_plant`, `kill_autopilot`; docs/faults.md), done by the bench:
    at the first PROGRESS of the plant at or after a fault's start_s the program is killed with
    SIGKILL (a crash: no handler, no final order, nothing flushed), and restart_after_s of simulated
    time later (wall: / speed) started again with the same arguments (the plant with ``--resume``
    added: it goes on from its checkpoint, appending to the logs; the autopilot's autopilot.csv of
    the killed run is kept as autopilot.killed-N.csv). `records` are the faults' windows as they
    happened: killed_at_s (the plant's time of the kill: its last checkpoint for the plant), back_at_s
    (the plant resumed, or the plant's time when the new autopilot said READY)."""

    def __init__(self, faults, speed: float):
        self.pending = sorted(faults, key=lambda f: f.start_s)
        self.speed = speed
        self.outage = None  # (fault, wall time of the restart, record)
        self.records: dict[int, dict] = {}
        self.killed = 0

    def due(self, t_plant: float):
        """The fault to do now (killing), or None."""
        if self.outage is None and self.pending and t_plant >= self.pending[0].start_s - 1e-9:
            return self.pending.pop(0)
        return None

    def kill(self, fault, child: "Child", t_plant: float) -> None:
        child.kill()
        record = {"killed_at_s": round(t_plant, 3)}
        self.records[fault.index] = record
        self.outage = (fault, time.monotonic() + fault.params["restart_after_s"] / self.speed, record)

    def restart_due(self):
        if self.outage is not None and time.monotonic() >= self.outage[1]:
            outage, self.outage = self.outage, None
            return outage
        return None

    def gone(self, name: str) -> bool:
        """Whether `name` (plant-emulator or autopilot) is down by a fault now."""
        return self.outage is not None and self.outage[0].kind == ("kill_plant" if name == "plant-emulator"
                                                                   else "kill_autopilot")

    def apply_to(self, records: list) -> None:
        """The run's fault records (metrics.json ``faults``) with the windows as they happened."""
        kills = [f for f in records if f.get("kind") in ("kill_plant", "kill_autopilot")]
        for record, index in zip(kills, sorted(self.records)):
            done = self.records[index]
            record.update(done)
            if "back_at_s" in done:
                record["end_s"] = done["back_at_s"]


def run_over_wire(scenario, scenario_path, mode: str = "lockstep", speed: float = 1.0, out_dir="out/run",
                  progress: bool = False, *, child_args: dict | None = None, timeout_s: float | None = None,
                  report: bool = True, timings: dict | None = None) -> dict:
    """Run `scenario` with autopilot and plant-emulator as two OS processes; see the module doc.

    `child_args` ({"plant-emulator": [...], "autopilot": [...]}) appends flags to a child's command
    line (bench tests use it for fault injection); `timeout_s` bounds the whole run (default: from
    the scenario's duration and the mode); `report=False` skips report.md and its plots (a campaign's
    runs, whose directories are thrown away). `timings` (a dict, for the wire benchmark) is filled with
    the wall seconds from the call to each stage: ``plant_listening``, ``autopilot_ready``,
    ``first_tick`` (the plant's RUNNING: its first tick goes out next), ``done`` (its DONE),
    ``stopped`` (both programs ended), ``report`` (report.md and plots written; with `report`).
    """
    t_call = time.monotonic()
    stage = (lambda name: timings.__setitem__(name, time.monotonic() - t_call)) if timings is not None \
        else (lambda name: None)
    from hil.bench.closed_loop import autopilot_config_from_scenario, load_scenario_ship, run_metrics
    from hil.wire.addresses import AUTOPILOT_ADDRESS, ENGINE_ADDRESS, PLANT_ADDRESS
    from hil.wire.records import read_states_csv, write_faults_csv, write_metrics_json
    from hil.bench.report import build_report, write_manifest

    from autopilot.config import autopilot_config_to_toml
    from hil.bench.outdir import check_out_dir
    from plant_emulator.scenario_plant import faults_of
    from plant_emulator.sensors import sensor_config

    out = check_out_dir(out_dir)  # before any check that takes time, and long before any program starts
    if mode not in ("realtime", "accelerated", "lockstep"):
        raise UserError(f"unknown mode {mode!r}; expected realtime, accelerated or lockstep")
    if mode == "realtime":
        speed = 1.0
    if not (speed > 0 and math.isfinite(speed)):
        raise UserError(f"speed must be a positive factor, got {speed}")
    scenario_path = pathlib.Path(scenario_path).resolve()
    wire = wire_config(scenario.wire, scenario.path)
    ship = load_scenario_ship(scenario)
    config = autopilot_config_from_scenario(scenario, ship)
    sensor_config(scenario.sensors, scenario.dt_s, scenario.control_period_s, scenario.path, mode=mode)
    from plant_emulator.faults import PROCESS_KINDS

    fault_set = faults_of(scenario, mode=mode)  # a bad [[faults]] entry fails here, naming it
    kills = ProcessFaults([f for f in fault_set.faults if f.kind in PROCESS_KINDS], speed)

    # pre-flight: MAVLink port and bus, before any child starts
    if wire.mavlink_port:
        check_udp_port_free(wire.mavlink_port)
        port = wire.mavlink_port
    else:
        port = free_udp_port()
    bus = wire.bus
    if bus == "udp_multicast":
        bus = f"udp_multicast:{free_udp6_port()}"  # a private bus per run: parallel runs never cross-talk
    profile = can_profile_of(scenario, wire)

    out.mkdir(parents=True, exist_ok=True)
    _clean_outputs(out)
    (out / "autopilot.toml").write_text(autopilot_config_to_toml(config))
    info = run_info(scenario, ship, mode)
    info.extra.update({"bus": bus, "mavlink_port": port, "source": wire.source, "orders": wire.orders,
                       "speed": speed if mode != "lockstep" else None, "scenario_path": str(scenario_path),
                       "control_period_s": scenario.control_period_s, "dt_s": scenario.dt_s,
                       "origin_lat_deg": scenario.origin.lat_deg, "origin_lon_deg": scenario.origin.lon_deg,
                       "plant_address": PLANT_ADDRESS,
                       "autopilot_address": AUTOPILOT_ADDRESS,
                       "engine_address": ENGINE_ADDRESS,
                       "can_profile": profile, "controller": scenario.controller,
                       "duration_s": scenario.duration_s})

    extra = {k: list(v) for k, v in (child_args or {}).items()}
    for name in ("plant-emulator", "autopilot"):
        extra.setdefault(name, [])[:0] = realtime_tuning_flags(wire, mode)
    if any(f.kind == "kill_plant" for f in kills.pending):
        extra["plant-emulator"].append("--checkpoint")  # so a killed plant can go on (--resume)
    progress_every = 1.0 if kills.pending else max(1.0, scenario.duration_s / 200)
    env = child_env()
    plant = Child("plant-emulator", _python_module("plant_emulator") + [
        str(scenario_path), "--mode", mode, "--speed", repr(float(speed)), "--mavlink", f"udpin:127.0.0.1:{port}",
        "--bus", bus, "--can-profile", profile, "--orders", wire.orders, "--source", wire.source, "--out", str(out), "--lockstep-timeout", repr(wire.lockstep_timeout_s),
        "--duration", repr(float(scenario.duration_s)),
        "--progress-every", repr(progress_every)] + list(extra.get("plant-emulator", [])),
        out / "plant-emulator.stderr", env=env)
    autopilot = Child("autopilot", _python_module("autopilot") + [
        "--config", str(out / "autopilot.toml"), "--mode", mode, "--speed", repr(float(speed)),
        "--mavlink", f"udpout:127.0.0.1:{port}", "--bus", bus, "--can-profile", profile, "--source", wire.source,
        "--log", str(out / "autopilot.csv"), "--stats", str(out / "autopilot_stats.json"), "--bench-run"]
        + list(extra.get("autopilot", [])), out / "autopilot.stderr", env=env)

    if timeout_s is None:
        sim = scenario.duration_s
        # a paced run that cannot keep up with its speed runs late, as fast as the pair can go: then
        # the lockstep bound (no slower than 5x real time) holds, not the speed's
        lockstep_s = sim * 0.2 + 60
        timeout_s = START_TIMEOUT_S * 2 + (max(sim / speed * 1.5 + 30, lockstep_s) if mode != "lockstep" else lockstep_s)
        timeout_s += sum(START_TIMEOUT_S + f.params["restart_after_s"] / speed for f in kills.pending)
    bar = Progress(progress, scenario.duration_s, f"{scenario.name} ({mode})")
    children = [plant, autopilot]
    steal_before = steal_seconds() if mode != "lockstep" else None
    try:
        # the two programs' start-ups (imports, profile, sockets: most of the time to the first tick)
        # overlap, each on its core: the plant opens its bus first thing and says LISTENING, and the
        # autopilot starts then, so everything it sends reaches the plant (its address claim, its
        # ISO Request) and can.log holds the same start-up frames run after run; the autopilot
        # announces itself until the plant answers, the plant waits for it
        plant.start()
        # meanwhile, here (python-can and the codecs are imported only now, off the path to the
        # programs' start): the pre-flight of the bus and the profile (a failure stops the programs)
        preflight_bus(bus)
        plant.wait_line("LISTENING", START_TIMEOUT_S)
        stage("plant_listening")
        autopilot.start()
        from hil.wire.codecs.can import CanProfile
        from hil.wire.node import plant_device_addresses

        CanProfile.load(profile)  # a bad profile fails here, naming its file and field
        info.extra["plant_addresses"] = plant_device_addresses()
        write_manifest(out, info)
        autopilot.wait_line("READY", START_TIMEOUT_S, others=(plant,))
        stage("autopilot_ready")
        plant.wait_line("RUNNING", START_TIMEOUT_S, others=(autopilot,))
        stage("first_tick")
        preload = threading.Thread(target=_preload_report, args=(report,), name="preload-report", daemon=True)
        preload.start()
        deadline = time.monotonic() + timeout_s
        seen = 0
        t_plant = 0.0
        cut_short = False  # the run ended while a killed autopilot was starting again
        while True:
            with plant._cond:
                plant._cond.wait(timeout=0.1)
                new = plant.lines[seen:]
                seen = len(plant.lines)
            for line in new:
                if line.startswith("PROGRESS"):
                    parts = line.split()
                    t_plant = float(parts[1])
                    bar.update(t_plant, f"WP{parts[3]}")
            if any(line == "DONE" for line in new):
                stage("done")
                break
            fault = kills.due(t_plant)
            if fault is not None:
                kills.kill(fault, plant if fault.kind == "kill_plant" else autopilot, t_plant)
            back = kills.restart_due()
            if back is not None:
                fault, _wall, record = back
                if fault.kind == "kill_plant":
                    plant.argv = [a for a in plant.argv if a != "--resume"] + ["--resume"]
                    plant.start(append=True)
                    resumed = plant.wait_line("RESUMED", START_TIMEOUT_S, others=(autopilot,)).split()
                    record.update(killed_at_s=float(resumed[1]), back_at_s=float(resumed[2]))
                    plant.wait_line("RUNNING", START_TIMEOUT_S, others=(autopilot,))
                    seen = 0
                else:
                    kills.killed += 1
                    log = out / "autopilot.csv"
                    if log.exists():
                        log.rename(out / f"autopilot.killed-{kills.killed}.csv")
                    autopilot.start(append=True)
                    try:
                        autopilot.wait_line("READY", START_TIMEOUT_S, others=(plant,))
                    except UserError:
                        if plant.alive() or plant.proc.returncode != 0:
                            raise
                        # the plant finished the run while the autopilot was starting again: it is
                        # stopped as it is, before it could say READY (so no exit status is asked of it)
                        autopilot.stop()
                        cut_short = True
                        break
                    with plant._cond:  # the plant's time now: its last PROGRESS, read or not
                        progress = [line for line in plant.lines if line.startswith("PROGRESS")]
                    record["back_at_s"] = round(float(progress[-1].split()[1]) if progress else t_plant, 3)
                children[:] = [plant, autopilot]
            if not plant.alive() and not kills.gone("plant-emulator"):
                if plant.proc.returncode == 0:
                    break
                raise plant.died_error("during the run")
            if not autopilot.alive() and not kills.gone("autopilot"):
                raise autopilot.died_error("during the run")
            if time.monotonic() > deadline:
                raise UserError(f"the run did not finish within {timeout_s:.0f} s of wall time; "
                                f"end of plant-emulator's stderr:\n{plant.stderr_tail()}")
        try:
            rc = plant.proc.wait(timeout=STOP_TIMEOUT_S * 4)
        except subprocess.TimeoutExpired:
            raise UserError("plant-emulator printed DONE but did not exit") from None
        if rc != 0:
            raise plant.died_error("at the end of the run")
        rc = autopilot.stop()
        if rc not in (0, None) and not cut_short:
            raise autopilot.died_error("when stopped with SIGTERM (expected exit status 0)")
    except BaseException:
        _stop_all(children)
        bar.done()
        raise
    finally:
        _stop_all(children)
    bar.done()
    stage("stopped")

    # the imports done (one that failed is tried again where it is needed, and raises there); the
    # report's forked child (`hil.bench.report.draw_plots`) needs this process to run no other thread
    preload.join()
    rows = read_states_csv(out / "states.csv")
    metrics = run_metrics(rows, scenario, config, ship.name, ship.rudder_rate)
    stats = json.loads((out / "plant_stats.json").read_text())
    host_steal_ms = None
    if mode != "lockstep":
        # the CPU time the hypervisor took from this machine meanwhile: stalls no program can avoid,
        # beside the figures they explain (0 on bare metal; None where the system does not say)
        steal_after = steal_seconds()
        if steal_before is not None and steal_after is not None:
            host_steal_ms = round(1000.0 * (steal_after - steal_before), 1)
        info.extra["host_steal_ms"] = host_steal_ms
        write_manifest(out, info)  # so `hil report DIR` finds it
    metrics.update(run_figures(mode, speed, stats, host_steal_ms))
    kills.apply_to(metrics.get("faults") or [])
    metrics["alerts"] = autopilot_alerts(out, mode)
    write_metrics_json(out / "metrics.json", metrics)
    write_faults_csv(out / "faults.csv", metrics.get("faults") or [])
    if report:
        metrics["report"] = str(build_report(out, info, metrics))
        stage("report")
    return metrics
