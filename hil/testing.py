"""shiphil's public API for protocol-level tests of anyone's device: the plant emulator as a real OS
process on a real bus, a probe to inject and observe CAN frames through the profile's DBC, a
MAVLink endpoint on the plant's link, and replay of recorded candump logs.

The pytest plugin (`hil.pytest_plugin`, fixtures ``shiphil_plant``, ``shiphil_bus``,
``shiphil_mavlink``) is a thin layer over this module; a test suite, or a script, may use it directly::

    from hil.testing import BusProbe, Plant, private_bus_spec

    bus = private_bus_spec("udp_multicast")          # or "socketcan:vcan0" on a bench
    with BusProbe(bus) as probe, Plant("seed_route.toml", bus=bus, mode="realtime",
                                       device_address=0x30, out_dir="out/dut") as plant:
        probe.wait_for(127250, source=plant.addresses["gyro"])  # the gyro is on the bus
        probe.send({"rudder_order": 0.1}, source=0x30)       # an order as the device would send it
        plant.run_until(t_s=60)
        print(plant.metrics()["max_abs_xte_m"])

Stability promise: the names exported in ``__all__`` and the fixtures of `hil.pytest_plugin` keep their
meaning and signatures within a major version of shiphil (0.x included: a change that breaks them is
named in the changelog of the release that makes it and kept working, with a warning, for one minor
release). Everything else in `hil` is internal and may change at any time.

What a device under test needs (docs/testing.md):
- over CAN, it sends the orders of the profile (default: NMEA 2000 127245 rudder angle order, J1939 TSC1
  requested speed) from `device_address`, and reads the plant's sensor PGNs; the plant then starts at
  once (``--no-wait-peer``), in realtime (or accelerated, when the device paces itself on the plant's
  frames);
- over MAVLink, it connects to ``udpin:127.0.0.1:<plant.mavlink_port>`` and sends HEARTBEAT and
  HIL_ACTUATOR_CONTROLS (``orders="mavlink"``);
- lockstep needs shiphil's handshake (an answer per tick, stamped with the tick's time): it is available
  with ``autopilot="shiphil"`` only, and refused by name for an external device.
"""

from __future__ import annotations

import math
import pathlib
import threading
import time
from dataclasses import dataclass, field

import can

from hil.wire.bus import open_bus
from hil.wire.codecs import nmea2000 as n2k
from hil.wire.codecs.can import CanProfile, DecodedFrame
from hil.wire.errors import UserError
from hil.wire.node import PLANT_ADDRESS, plant_device_addresses

__all__ = ["BusProbe", "Plant", "SeenFrame", "find_scenario", "private_bus_spec", "replay_log", "MODES"]

MODES = ("realtime", "accelerated", "lockstep")
SHIPPED_SCENARIOS = pathlib.Path(__file__).resolve().parents[1] / "scenarios"


def find_scenario(name: str | pathlib.Path) -> pathlib.Path:
    """A scenario file: `name` as a path (absolute, or relative to the working directory), else the file
    of that name among shiphil's shipped scenarios (``seed_route.toml``, ``seed_route_current.toml``, ...;
    ``.toml`` may be left out). Raises UserError listing the shipped ones."""
    path = pathlib.Path(name)
    if path.is_file():
        return path.resolve()
    for candidate in (SHIPPED_SCENARIOS / path.name, SHIPPED_SCENARIOS / f"{path.name}.toml"):
        if candidate.is_file():
            return candidate
    shipped = ", ".join(sorted(p.name for p in SHIPPED_SCENARIOS.glob("*.toml"))) or "none found"
    raise UserError(f"scenario {str(name)!r}: no such file, and not a shipped scenario ({shipped})")


def private_bus_spec(spec: str = "udp_multicast") -> str:
    """The bus a test runs on: ``udp_multicast`` gets a port of its own (so tests and parallel runs never
    hear each other), any other spec (``socketcan:vcan0``, ``udp_multicast:PORT``, ``virtual:NAME``) is
    kept as given."""
    if spec.strip() == "udp_multicast":
        from hil.bench.runner import free_udp6_port

        return f"udp_multicast:{free_udp6_port()}"
    return spec.strip()


@dataclass(frozen=True)
class SeenFrame:
    """One frame the probe received: when (``time.monotonic``), the frame, its 29-bit id fields, and
    the DBC message and semantic values when the profile knows it (else ``message`` is None)."""

    t_wall: float
    frame: can.Message
    pgn: int | None
    source: int | None
    destination: int | None
    message: str | None = None
    values: dict = field(default_factory=dict)


class BusProbe:
    """A python-can bus to inject and observe frames, decoding through the profile's DBC.

    It listens from the moment it is opened (a python-can Notifier thread keeps every frame), so
    `saw_pgn` and `frames` see everything since then; `wait_for` and `collect` look at what arrives
    from the call on. Frames it sends itself are not received back (shiphil's buses drop their own)."""

    def __init__(self, spec: str, can_profile: str = "default"):
        self.spec = spec
        self.profile = CanProfile.load(can_profile)
        self.bus = open_bus(spec)
        self._frames: list[SeenFrame] = []
        self._cond = threading.Condition()
        self._notifier = can.Notifier(self.bus, [self._on_frame], timeout=0.05)

    # ------------------------------------------------------------------ observe
    def _on_frame(self, frame: can.Message) -> None:
        seen = self._describe(frame, time.monotonic())
        with self._cond:
            self._frames.append(seen)
            self._cond.notify_all()

    def _describe(self, frame: can.Message, t_wall: float) -> SeenFrame:
        pgn = source = destination = None
        if frame.is_extended_id:
            cid = n2k.parse_id(frame.arbitration_id)
            pgn, source, destination = cid.pgn, cid.source, cid.destination
        decoded: DecodedFrame | None = self.profile.decode_frame(frame)
        if decoded is None:
            return SeenFrame(t_wall, frame, pgn, source, destination)
        return SeenFrame(t_wall, frame, pgn, source, destination, decoded.message, dict(decoded.values))

    @staticmethod
    def _matches(seen: SeenFrame, pgn: int | None, source: int | None, message: str | None) -> bool:
        return ((pgn is None or seen.pgn == pgn) and (source is None or seen.source == source)
                and (message is None or seen.message == message))

    def frames(self, pgn: int | None = None, source: int | None = None, message: str | None = None) -> list[SeenFrame]:
        """Every frame seen since the probe opened, optionally of one PGN, source or DBC message."""
        with self._cond:
            return [s for s in self._frames if self._matches(s, pgn, source, message)]

    def saw_pgn(self, pgn: int, source: int | None = None) -> bool:
        """Whether a frame of `pgn` (from `source`, if given) has been seen since the probe opened."""
        return bool(self.frames(pgn, source))

    def wait_for(self, pgn: int | None = None, source: int | None = None, timeout_s: float = 5.0, *,
                 message: str | None = None, where=None) -> SeenFrame:
        """The next frame of `pgn` (and `source`, DBC `message`, and `where(seen)` if given) that arrives
        after this call, within `timeout_s` of wall time; AssertionError naming what was awaited if none."""
        deadline = time.monotonic() + timeout_s
        with self._cond:
            start = len(self._frames)
            while True:
                for seen in self._frames[start:]:
                    if self._matches(seen, pgn, source, message) and (where is None or where(seen)):
                        return seen
                start = len(self._frames)
                left = deadline - time.monotonic()
                if left <= 0:
                    raise AssertionError(f"no frame of PGN {pgn} from source {source} within {timeout_s:g} s on {self.spec}")
                self._cond.wait(timeout=left)

    def collect(self, pgn: int | None, seconds: float, source: int | None = None, *,
                message: str | None = None) -> list[SeenFrame]:
        """The frames of `pgn` (from `source`) that arrive during the next `seconds` of wall time."""
        t0 = time.monotonic()
        time.sleep(max(0.0, seconds))
        with self._cond:
            return [s for s in self._frames if s.t_wall >= t0 and self._matches(s, pgn, source, message)]

    # ------------------------------------------------------------------ inject
    def send(self, values: dict, source: int, priority: int | None = None) -> list[can.Message]:
        """Encode semantic values (the profile's names: ``rudder_order`` rad, ``rpm_order`` rpm, ...)
        through the DBC as a device at `source` would send them, put the frames on the bus, return them."""
        frames = self.profile.encode(values, source, priority=priority)
        for frame in frames:
            self.bus.send(frame)
        return frames

    def send_frame(self, frame: can.Message) -> None:
        """Put one raw frame on the bus (malformed frames included: that is what fuzzing tests do)."""
        self.bus.send(frame)

    def replay(self, log_path, speed: float = 1.0, sources=None) -> int:
        """Play a recorded candump log onto this bus (see `replay_log`); returns the frames sent."""
        return replay_log(log_path, self.bus, speed=speed, sources=sources)

    def close(self) -> None:
        self._notifier.stop()
        self.bus.shutdown()

    def __enter__(self) -> "BusProbe":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def replay_log(log_path, bus, speed: float = 1.0, sources=None, skip_s: float = 60.0) -> int:
    """Play a candump log (``can.log`` of a bench run, or ``candump -L`` from a ship) onto `bus` (a
    python-can bus or a bus spec) with python-can's own player: `can.LogReader` reads it and
    `can.MessageSync` paces it to the recorded time stamps, divided by `speed`; silences longer than
    `skip_s` (recorded) are cut short as `can.player` does. `sources`: only frames from these NMEA 2000
    source addresses (e.g. the plant's sensors, without the recorded autopilot's orders). Returns the
    number of frames sent."""
    from hil.bench.replay import replay

    return replay(log_path, bus, speed=speed, sources=sources, skip_s=skip_s)


class Plant:
    """A `plant-emulator` process (and, with ``autopilot="shiphil"``, shiphil's own autopilot process)
    on `bus`, for one scenario; the device under test plays the autopilot otherwise.

    `start()` (or the context manager) launches it; `run_until(t_s)` waits until the plant's simulated
    time reaches `t_s` (or its run ends); `stop()` ends it (its results are written: states.csv,
    can.log, mavlink.tlog, plant_stats.json); `metrics()` stops it if needed and returns the tracking
    metrics of the run so far (as in metrics.json). `out_dir` keeps everything, with each process's
    stderr beside. `faults` are `[[faults]]` tables (dicts: kind, start_s, end_s, fields) added to the
    scenario's own, in simulated time (docs/faults.md)."""

    def __init__(self, scenario, *, bus: str, mode: str = "realtime", speed: float = 10.0, out_dir,
                 autopilot: str | None = None, device_address: int = 0x20, orders: str = "can",
                 can_profile: str = "default", duration_s: float | None = None, start_timeout_s: float = 30.0,
                 faults=()):
        from hil.wire.scenario import load_scenario

        if mode not in MODES:
            raise UserError(f"mode {mode!r}: expected one of {', '.join(MODES)}")
        if autopilot not in (None, "shiphil"):
            raise UserError(f"autopilot {autopilot!r}: expected None (the device under test) or 'shiphil'")
        if mode == "lockstep" and autopilot is None:
            raise UserError("lockstep needs shiphil's handshake (an answer per tick, stamped with its time), which "
                            "a device under test does not give: use mode 'realtime', or 'accelerated' for a device "
                            "that paces itself on the plant's frames, or autopilot='shiphil'")
        if not (speed > 0 and math.isfinite(speed)):
            raise UserError(f"speed must be a positive factor, got {speed}")
        self.scenario_path = find_scenario(scenario)
        self.scenario = load_scenario(self.scenario_path)
        if duration_s is not None:
            import dataclasses

            self.scenario = dataclasses.replace(self.scenario, duration_s=float(duration_s))
        self.faults = [dict(f) for f in faults]  # [[faults]] added to the scenario's (docs/faults.md)
        if self.faults:
            import dataclasses

            from plant_emulator.faults import parse_faults

            parse_faults(self.faults, "faults=")  # a bad fault fails here, before any process starts
            self.scenario = dataclasses.replace(self.scenario, faults=tuple(self.scenario.faults) + tuple(self.faults))
        self.bus_spec = bus
        self.mode = mode
        self.speed = 1.0 if mode == "realtime" else float(speed)
        self.out_dir = pathlib.Path(out_dir)
        self.autopilot = autopilot
        self.device_address = int(device_address)
        self.orders = orders
        self.can_profile = can_profile
        self.start_timeout_s = start_timeout_s
        self.plant_address = PLANT_ADDRESS  # the steering gear's, the plant's own
        # the plant's devices, key -> source address (docs/protocol.md, device map): steering, gyro, gnss, engine
        self.addresses = plant_device_addresses()
        self.mavlink_port: int | None = None
        self.bus: BusProbe | None = None  # the pytest fixture opens one on the plant's bus before it starts
        self.t_s = 0.0          # the plant's simulated time, from its PROGRESS lines
        self.finished = False   # the plant's run ended by itself (route done or duration reached)
        self._children: list = []
        self._plant = None
        self._seen_lines = 0

    # ------------------------------------------------------------------ life cycle
    def start(self) -> "Plant":
        from hil.bench import runner
        from hil.bench.closed_loop import autopilot_config_from_scenario, load_scenario_ship

        from autopilot.config import autopilot_config_to_toml

        self.out_dir.mkdir(parents=True, exist_ok=True)
        self.mavlink_port = runner.free_udp_port()
        env = runner.child_env()
        duration = self.scenario.duration_s
        plant_argv = runner._python_module("plant_emulator") + [
            str(self.scenario_path), "--mode", self.mode, "--speed", repr(self.speed),
            "--mavlink", f"udpin:127.0.0.1:{self.mavlink_port}", "--bus", self.bus_spec,
            "--can-profile", self.can_profile, "--orders", self.orders, "--out", str(self.out_dir),
            "--duration", repr(float(duration)), "--progress-every", "1",
            "--autopilot-address", str(self.device_address), "--address", str(self.plant_address)]
        if self.autopilot is None:
            plant_argv.append("--no-wait-peer")
        if self.faults:
            import tomli_w

            (self.out_dir / "faults.toml").write_text(tomli_w.dumps({"faults": self.faults}))
            plant_argv += ["--faults", str(self.out_dir / "faults.toml")]
        self._plant = runner.Child("plant-emulator", plant_argv, self.out_dir / "plant-emulator.stderr", env=env)
        self._children.append(self._plant)
        self._plant.start()
        self._plant.wait_line("LISTENING", self.start_timeout_s)
        if self.autopilot == "shiphil":
            ship = load_scenario_ship(self.scenario)
            config = autopilot_config_from_scenario(self.scenario, ship)
            (self.out_dir / "autopilot.toml").write_text(autopilot_config_to_toml(config))
            pilot = runner.Child("autopilot", runner._python_module("autopilot") + [
                "--config", str(self.out_dir / "autopilot.toml"), "--mode", self.mode, "--speed", repr(self.speed),
                "--mavlink", f"udpout:127.0.0.1:{self.mavlink_port}", "--bus", self.bus_spec,
                "--can-profile", self.can_profile, "--address", str(self.device_address),
                "--log", str(self.out_dir / "autopilot.csv"), "--stats", str(self.out_dir / "autopilot_stats.json")],
                self.out_dir / "autopilot.stderr", env=env)
            self._children.append(pilot)
            pilot.start()
            pilot.wait_line("READY", self.start_timeout_s, others=(self._plant,))
        self._plant.wait_line("RUNNING", self.start_timeout_s, others=tuple(self._children[1:]))
        return self

    def _read_progress(self) -> None:
        plant = self._plant
        with plant._cond:
            new = plant.lines[self._seen_lines:]
            self._seen_lines = len(plant.lines)
        for line in new:
            if line.startswith("PROGRESS"):
                self.t_s = max(self.t_s, float(line.split()[1]))
            elif line == "DONE":
                self.finished = True

    def run_until(self, t_s: float, timeout_s: float | None = None) -> float:
        """Wait until the plant's simulated time reaches `t_s` (to its 1 s progress grain), or its run
        ends; returns the simulated time reached. Fails naming the process if one dies, and after
        `timeout_s` of wall time (default: the time `t_s` takes at the run's speed, plus a minute)."""
        if self._plant is None:
            self.start()
        wall = (t_s / self.speed if self.mode != "lockstep" else t_s * 0.05) + 60.0
        deadline = time.monotonic() + (timeout_s if timeout_s is not None else wall)
        while True:
            self._read_progress()
            if self.t_s >= t_s - 1e-9 or self.finished:
                return self.t_s
            for child in self._children:
                if not child.alive():
                    if child is self._plant and child.proc.returncode == 0:
                        self._read_progress()
                        self.finished = True
                        return self.t_s
                    raise AssertionError(str(child.died_error(f"while the test waited for t = {t_s:g} s")))
            if time.monotonic() > deadline:
                raise AssertionError(f"the plant did not reach t = {t_s:g} s within the wall-time limit "
                                     f"(at t = {self.t_s:g} s); see {self.out_dir}")
            with self._plant._cond:
                self._plant._cond.wait(timeout=0.1)

    def stop(self) -> None:
        """Stop the processes (the plant first, so its results are written), never leaving one behind."""
        for child in self._children:
            child.stop()

    def metrics(self) -> dict:
        """The run's tracking metrics (metrics.json's keys: docs/metrics.md), from the plant's states.csv;
        the processes are stopped first if they still run. With a device under test, which reports no
        active waypoint, the leg of each sample follows the route's switching circles."""
        import json

        from hil.bench.closed_loop import autopilot_config_from_scenario, load_scenario_ship, run_metrics
        from hil.bench.metrics import route_progress
        from hil.wire.records import read_states_csv, write_metrics_json

        self.stop()
        rows = read_states_csv(self.out_dir / "states.csv")
        if not rows:
            raise AssertionError(f"the plant recorded no states; see {self.out_dir}")
        ship = load_scenario_ship(self.scenario)
        config = autopilot_config_from_scenario(self.scenario, ship)
        if self.autopilot is None:
            wp = route_progress(rows, config.waypoints_ne_m, config.switch_radius_lpp * config.lpp_m)
            rows = [{**row, "wp_index": k} for row, k in zip(rows, wp)]
        metrics = run_metrics(rows, self.scenario, config, ship.name)
        stats_path = self.out_dir / "plant_stats.json"
        if stats_path.exists():
            stats = json.loads(stats_path.read_text())
            metrics["mode"] = self.mode
            metrics["orders_from"] = "shiphil autopilot" if self.autopilot else f"device at {self.device_address:#04x}"
            metrics["can_stats"] = stats.get("can_stats", {})
        write_metrics_json(self.out_dir / "metrics.json", metrics)
        return metrics

    def report(self) -> pathlib.Path:
        """Stop the run and write its report beside its logs: metrics.json, track.png, timeseries.png and
        report.md (hil.bench.report), as `hil run` does; returns the report's path."""
        from hil.bench.closed_loop import load_scenario_ship
        from hil.bench.report import build_report, write_manifest
        from hil.bench.runner import run_info

        metrics = self.metrics()
        info = run_info(self.scenario, load_scenario_ship(self.scenario), self.mode)
        write_manifest(self.out_dir, info)
        return build_report(self.out_dir, info, metrics)

    def __enter__(self) -> "Plant":
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()
