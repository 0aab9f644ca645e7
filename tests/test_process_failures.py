"""Bad set-ups of the two-process bench fail fast and clearly: a MAVLink port in use, a bus that cannot
be opened, a scenario error in the bench's own tables, a child that dies (named, with the end of its
stderr, the other one stopped). And the autopilot process on its own: SIGTERM gives a final midships
order on the bus and exit status 0."""


import json
import math
import os
import re
import signal
import socket
import subprocess
import sys
import threading
import time

import pytest

from hil.wire.bus import open_bus
from hil.cli import main as hil_main
from hil.wire.codecs.can import CanProfile
from hil.wire.errors import ConfigError, UserError, WireSetupError
from hil.wire.node import PLANT_SOURCE
from hil.bench.runner import free_udp6_port, run_over_wire, wire_config
from hil.wire.scenario import load_scenario
from plant_emulator.sensors import sensor_config

from test_process_wire import write_scenario

pytestmark = pytest.mark.serial  # realtime timing / wall-clock work counts: run alone (make test)


def test_port_in_use_fails_before_anything_starts(tmp_path):
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as holder:
        holder.bind(("127.0.0.1", 0))
        port = holder.getsockname()[1]
        path = write_scenario(tmp_path, duration=5.0, extra=f"[wire]\nmavlink_port = {port}\n")
        t0 = time.monotonic()
        with pytest.raises(WireSetupError, match=f"{port} is in use"):
            run_over_wire(load_scenario(path), path, mode="lockstep", out_dir=tmp_path / "out")
        assert time.monotonic() - t0 < 5.0
        assert not (tmp_path / "out" / "plant-emulator.stderr").exists()  # no child was started


@pytest.mark.parametrize("bus, message", [("socketcan:vcan0", "udp_multicast"), ("carrier-pigeon", "unknown kind")])
def test_a_bus_that_cannot_be_opened_is_a_clear_error(tmp_path, bus, message):
    path = write_scenario(tmp_path, duration=5.0, extra=f'[wire]\nbus = "{bus}"\n')
    with pytest.raises(WireSetupError, match=message):
        run_over_wire(load_scenario(path), path, mode="lockstep", out_dir=tmp_path / "out")


def test_wire_and_sensor_tables_are_validated_with_the_field_named():
    with pytest.raises(ConfigError, match="wire.bogus"):
        wire_config({"bogus": 1}, "s.toml")
    with pytest.raises(ConfigError, match="wire.source.*nmea2000"):
        wire_config({"source": "carrier"}, "s.toml")
    with pytest.raises(ConfigError, match="wire.mavlink_port"):
        wire_config({"mavlink_port": "14550"}, "s.toml")
    with pytest.raises(ConfigError, match="sensors.gnss.rate_hz"):
        sensor_config({"gnss": {"rate_hz": -5}}, 0.1, 0.1, "s.toml")
    with pytest.raises(ConfigError, match="sensors.gnss.rate_hz.*whole number"):
        sensor_config({"gnss": {"rate_hz": 3}}, 0.1, 0.1, "s.toml")
    with pytest.raises(ConfigError, match="sensors.heading.rate_hz"):
        sensor_config({"heading": {"rate_hz": 5}}, 0.1, 0.1, "s.toml")
    with pytest.raises(ConfigError, match="sensors.sonar"):
        sensor_config({"sonar": {}}, 0.1, 0.1, "s.toml")
    assert wire_config(None).bus == "udp_multicast"
    with pytest.raises(ConfigError, match=r"wire.rt_cpu_latency_us: expected -1 \(not held\) or .* got -2"):
        wire_config({"rt_cpu_latency_us": -2}, "s.toml")


def test_wire_os_tuning_reaches_both_programs_in_realtime_only():
    from hil.bench.runner import realtime_tuning_flags

    default = wire_config(None)
    assert (default.rt_priority, default.rt_cpu_latency_us) == (0, -1)   # nothing asked of the OS
    assert realtime_tuning_flags(default, "realtime") == []
    tuned = wire_config({"rt_priority": 20, "rt_cpu_latency_us": 0})
    assert realtime_tuning_flags(tuned, "realtime") == ["--rt-priority", "20", "--rt-cpu-latency-us", "0"]
    assert realtime_tuning_flags(tuned, "accelerated") == ["--rt-priority", "20", "--rt-cpu-latency-us", "0"]
    assert realtime_tuning_flags(tuned, "lockstep") == []


def test_scenario_error_through_the_cli_exits_2_without_traceback(tmp_path, capsys):
    path = write_scenario(tmp_path, duration=5.0, extra="[sensors]\ngnss = { rate_hz = 0 }\n")
    assert hil_main(["run", str(path), "--mode", "lockstep", "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert "sensors.gnss.rate_hz" in err and "Traceback" not in err


@pytest.mark.slow
@pytest.mark.parametrize("who", ["autopilot", "plant-emulator"])
def test_a_child_that_dies_is_named_with_its_stderr_and_the_other_is_stopped(tmp_path, who):
    path = write_scenario(tmp_path, duration=30.0)
    t0 = time.monotonic()
    with pytest.raises(UserError) as info:
        run_over_wire(load_scenario(path), path, mode="lockstep", out_dir=tmp_path / "out",
                      child_args={who: ["--fault-crash-at", "2.0"]})
    message = str(info.value)
    assert message.startswith(f"{who} exited with status 1")
    assert "fault injection" in message  # the end of its stderr is shown
    assert time.monotonic() - t0 < 30.0
    other = "plant-emulator" if who == "autopilot" else "autopilot"
    other_err = (tmp_path / "out" / f"{other}.stderr").read_text()
    assert "SIGINT" in other_err and "run finished" not in other_err  # it was stopped, and said so


@pytest.mark.slow
def test_autopilot_sigterm_sends_a_final_midships_order_and_exits_0(tmp_path):
    from autopilot.config import autopilot_config_to_toml
    from hil.bench.closed_loop import autopilot_config_from_scenario

    path = write_scenario(tmp_path, duration=5.0)
    config_path = tmp_path / "autopilot.toml"
    config_path.write_text(autopilot_config_to_toml(autopilot_config_from_scenario(load_scenario(path))))
    bus_spec = f"udp_multicast:{free_udp6_port()}"
    bus = open_bus(bus_spec)
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    proc = subprocess.Popen([sys.executable, "-m", "autopilot", "--config", str(config_path), "--mode", "realtime",
                             "--bus", bus_spec, "--mavlink", f"udpout:127.0.0.1:{port}"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        assert proc.stdout.readline().strip() == "READY"
        profile = CanProfile.load("default")
        proc.send_signal(signal.SIGTERM)
        rc = proc.wait(timeout=10)
        seen = {}
        deadline = time.monotonic() + 2.0
        while time.monotonic() < deadline:
            frame = bus.recv(timeout=0.2)
            if frame is None:
                if "rudder_order" in seen:
                    break
                continue
            decoded = profile.decode_frame(frame, sources=(0x20,))
            if decoded is not None:
                seen.update({k: v for k, v in decoded.values.items() if v is not None})
        assert rc == 0, proc.stderr.read()
        assert seen.get("rudder_order") == 0.0
        # on its own (no --bench-run), a SIGTERM is a stop, and says so
        assert "autopilot: stopping (SIGTERM): final order rudder midships, rpm held" in proc.stderr.read()
    finally:
        if proc.poll() is None:
            proc.kill()
        bus.shutdown()


def free_udp4_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def autopilot_on_a_test_bus(tmp_path):
    """An autopilot's config for the short scenario, and a bus of its own on which this test plays
    the sensors: (scenario, config path, bus spec, open bus, CAN profile)."""
    from autopilot.config import autopilot_config_to_toml
    from hil.bench.closed_loop import autopilot_config_from_scenario

    scenario = load_scenario(write_scenario(tmp_path, duration=30.0))
    config_path = tmp_path / "autopilot.toml"
    config_path.write_text(autopilot_config_to_toml(autopilot_config_from_scenario(scenario)))
    bus_spec = f"udp_multicast:{free_udp6_port()}"
    return scenario, config_path, bus_spec, open_bus(bus_spec), CanProfile.load("default")


def test_autopilot_sends_midships_when_the_heading_is_lost_and_stays_in_standby_when_it_is_back(tmp_path):
    # a gyro (here: this test on the bus) that goes silent for longer than --heading-timeout-ms: the
    # gear gets rudder midships once, with a line on stderr, and the pilot falls back to standby; when
    # the heading is back it gives no order (angle order "not available": the helm steers) until engaged
    scenario, config_path, bus_spec, bus, profile = autopilot_on_a_test_bus(tmp_path)
    port = free_udp4_port()
    proc = subprocess.Popen([sys.executable, "-m", "autopilot", "--config", str(config_path), "--mode", "realtime",
                             "--bus", bus_spec, "--mavlink", f"udpout:127.0.0.1:{port}", "--heading-timeout-ms", "500"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    lat0, lon0 = scenario.origin.lat_deg, scenario.origin.lon_deg

    last_heading = []

    def feed(seconds):
        # 10 Hz: position, COG/SOG and the heading 20 deg off the route's course, so the rudder works
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            for values in ({"lat": lat0, "lon": lon0}, {"cog": 0.8, "sog": 7.0}, {"yaw_rate": 0.0},
                           {"heading": 0.8}):
                for frame in profile.encode(values, PLANT_SOURCE[next(iter(values))]):  # from its device
                    bus.send(frame)
            last_heading.append(time.monotonic())
            time.sleep(0.1)

    def rudder_orders(seconds, with_none=False):
        orders, end = [], time.monotonic() + seconds
        while time.monotonic() < end:
            frame = bus.recv(timeout=0.05)
            decoded = profile.decode_frame(frame, sources=(0x20,)) if frame is not None else None
            if decoded is not None and "rudder_order" in decoded.values and (
                    with_none or decoded.values["rudder_order"] is not None):
                orders.append((time.monotonic(), decoded.values["rudder_order"]))
        return orders

    try:
        assert proc.stdout.readline().strip() == "READY"
        feed(1.0)
        while bus.recv(timeout=0.0) is not None:
            pass
        orders = rudder_orders(1.5)                     # nothing comes in: one midships order, not before 0.5 s
        assert [value for _t, value in orders] == [0.0]
        assert orders[0][0] - last_heading[-1] >= 0.5 - 1e-3   # after the last heading was sent (same clock)
        feeder = threading.Thread(target=feed, args=(0.8,))  # the heading is back: standby, no order
        feeder.start()
        standby = [value for _t, value in rudder_orders(0.6, with_none=True)]
        feeder.join()
        assert len(standby) >= 3 and all(value is None for value in standby)
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(timeout=10) == 0
        err = proc.stderr.read()
        assert "no heading for" in err and "heading back" in err, err
        assert "track -> standby: heading lost" in err, err
    finally:
        if proc.poll() is None:
            proc.kill()
        bus.shutdown()


def test_autopilot_alerts_when_the_position_is_lost_steers_on_dead_reckoning_and_when_it_is_back(tmp_path):
    # a GNSS receiver (here: this test on the bus) that stops while the gyro goes on: after
    # --position-timeout-ms an alert on stderr and as STATUSTEXT to the ground station, orders keep
    # coming (dead reckoning), and a second alert when the fixes are back
    from hil.wire.links import open_mavlink

    scenario, config_path, bus_spec, bus, profile = autopilot_on_a_test_bus(tmp_path)
    ports = [free_udp4_port(), free_udp4_port()]
    gcs = open_mavlink(f"udpin:127.0.0.1:{ports[1]}", 255, 190)
    stats_path = tmp_path / "stats.json"
    proc = subprocess.Popen([sys.executable, "-m", "autopilot", "--config", str(config_path), "--mode", "realtime",
                             "--bus", bus_spec, "--mavlink", f"udpout:127.0.0.1:{ports[0]}",
                             "--gcs", f"udpout:127.0.0.1:{ports[1]}", "--position-timeout-ms", "400",
                             "--stats", str(stats_path)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    from hil.wire.geodesy import to_geodetic

    rudder = []
    start = time.monotonic()

    def feed(seconds, with_position):
        # 10 Hz, the heading 20 deg off the route's course so the rudder works; rudder orders collected;
        # the fixes move as their COG/SOG say (a receiver repeating one position at 7 m/s is a frozen one)
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            run = 7.0 * (time.monotonic() - start)
            lat, lon = to_geodetic(run * math.cos(0.8), run * math.sin(0.8), scenario.origin)
            sent = ({"lat": lat, "lon": lon}, {"cog": 0.8, "sog": 7.0}) if with_position else ()
            for values in sent + ({"yaw_rate": 0.0}, {"heading": 0.8}):
                for frame in profile.encode(values, PLANT_SOURCE[next(iter(values))]):  # from its device
                    bus.send(frame)
            until = time.monotonic() + 0.1
            while time.monotonic() < until:
                frame = bus.recv(timeout=0.02)
                decoded = profile.decode_frame(frame, sources=(0x20,)) if frame is not None else None
                if decoded is not None and decoded.values.get("rudder_order") is not None:
                    rudder.append((with_position, decoded.values["rudder_order"]))

    def statustexts(seconds):
        texts, end = [], time.monotonic() + seconds
        while time.monotonic() < end:
            msg = gcs.recv(timeout=0.05)
            if msg is not None and msg.get_type() == "STATUSTEXT":
                texts.append((msg.severity, msg.text))
        return texts

    try:
        assert proc.stdout.readline().strip() == "READY"
        feed(1.0, True)
        assert statustexts(0.1) == []                  # fixes coming: no alert
        feed(1.0, False)                               # the receiver is gone for 1 s, the gyro is not
        lost = statustexts(0.1)
        feed(0.5, True)
        back = statustexts(0.2)
        assert lost == [(4, "Position lost: dead reckoning")]   # MAV_SEVERITY_WARNING
        assert back == [(5, "Position back")]                   # MAV_SEVERITY_NOTICE
        without = [value for had_fix, value in rudder if not had_fix]
        assert len(without) >= 7 and any(value != 0.0 for value in without)   # it steered on meanwhile
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(timeout=10) == 0
        err = proc.stderr.read()
        assert re.search(r"autopilot: no position fix for 0\.[45] s: dead reckoning", err) and "position back" in err, err
        assert json.loads(stats_path.read_text())["position_lost"] == 1
    finally:
        if proc.poll() is None:
            proc.kill()
        bus.shutdown()
        gcs.close()


def test_an_autopilot_started_before_the_plant_keeps_announcing_itself(tmp_path):
    # a bench started by hand in the "wrong" order: the plant's port opens 1 s after the autopilot
    # is up, and must still hear a HEARTBEAT within a second (not only the one sent at start-up)
    from autopilot.config import autopilot_config_to_toml
    from hil.bench.closed_loop import autopilot_config_from_scenario
    from hil.wire.codecs.mavlink import MavlinkCodec

    path = write_scenario(tmp_path, duration=5.0)
    config_path = tmp_path / "autopilot.toml"
    config_path.write_text(autopilot_config_to_toml(autopilot_config_from_scenario(load_scenario(path))))
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    proc = subprocess.Popen([sys.executable, "-m", "autopilot", "--config", str(config_path), "--mode", "lockstep",
                             "--bus", f"udp_multicast:{free_udp6_port()}", "--mavlink", f"udpout:127.0.0.1:{port}"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        assert proc.stdout.readline().strip() == "READY"
        time.sleep(1.0)
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as plant:
            plant.bind(("127.0.0.1", port))
            plant.settimeout(1.0)
            opened = time.monotonic()
            data = plant.recv(2048)
            waited = time.monotonic() - opened
        types = [msg.get_type() for msg in MavlinkCodec(255, 0).parse(data)]
        assert "HEARTBEAT" in types and waited < 0.5
    finally:
        proc.terminate()
        proc.wait(timeout=10)


@pytest.mark.slow
def test_a_ground_station_sees_a_surface_boat_with_its_cross_track_error(tmp_path):
    from pymavlink import mavutil

    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    gcs = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}")
    seen, stop = {}, threading.Event()

    def listen():
        while not stop.is_set():
            msg = gcs.recv_match(blocking=True, timeout=0.1)
            if msg is not None:
                seen.setdefault(msg.get_type(), msg)

    listener = threading.Thread(target=listen, daemon=True)
    listener.start()
    try:
        path = write_scenario(tmp_path, duration=5.0)
        run_over_wire(load_scenario(path), path, mode="lockstep", out_dir=tmp_path / "out",
                      child_args={"autopilot": ["--gcs", f"udpout:127.0.0.1:{port}"]})
        time.sleep(0.3)
    finally:
        stop.set()
        listener.join(timeout=2)
        gcs.close()
    assert seen["HEARTBEAT"].type == 11                       # MAV_TYPE_SURFACE_BOAT
    assert {"GLOBAL_POSITION_INT", "NAV_CONTROLLER_OUTPUT", "ATTITUDE", "VFR_HUD", "MISSION_CURRENT"} <= set(seen)
    assert seen["GLOBAL_POSITION_INT"].lat == pytest.approx(38.80e7, abs=1e5)
    assert seen["VFR_HUD"].groundspeed == pytest.approx(7.2, abs=0.2)
