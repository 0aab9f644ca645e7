"""A chart plotter steers a two-process run (lockstep) through the autopilot's ``--nmea0183`` input:
this test process plays the plotter. It reads the ship's reported position from the autopilot's
ground-station telemetry (GLOBAL_POSITION_INT, stamped with simulated time), and once a simulated
second sends pynmea2-built RMB, APB and RMC over real UDP, for a leg from the ship's position at
t = 5 s toward a waypoint that is not in the scenario; it puts the pilot in NAV (GUIDED) by a
MAVLink DO_SET_MODE. The ship turns onto that leg and holds it (settled |XTE| < 5 m on the plant's
states), the replies HDT/ROT/RSA come back, and no plotter alert is raised.

Lockstep runs as fast as the machine lets it, so a simulated second is a few wall milliseconds: the
plotter's time-outs are raised by a ``--params`` file (PLT_TIMEOUT, PLT_FALLBACK) so that a test
process that the machine starves for a moment does not look like a silent plotter."""

import json
import math
import socket
import threading
import time

import pynmea2
import pytest
from pymavlink import mavutil

from hil.bench.runner import run_over_wire
from hil.wire.geodesy import to_geodetic, to_local
from hil.wire.records import read_states_csv
from hil.wire.scenario import load_scenario

from autopilot.guidance import leg_errors
from autopilot.plotter import PLOTTER_PORT  # noqa: F401  (the port a ship's plotter uses; here a free one)

from test_autopilot_plotter import apb, dm, free_udp_port, rmb
from test_process_wire import write_scenario

pytestmark = pytest.mark.slow

DURATION_S = 200.0
LEG_AT_S = 3.0
# the plotter's destination, from the ship's position at LEG_AT_S: 3000 m on a bearing of 38.5 deg, 12
# deg to starboard of the ship's course (the scenario's route runs 26.6 deg to WP1 at 894 m, then 77
# deg). Container ship A, steered by ILOS + PID, swings 54 m to port of the new leg at 60 s and stays
# within 2.5 m of it over 160-200 s (measured in process). SMC, the default, swings about +-50, 32,
# 22, 8 m with a 120 s period and needs about 330 s to settle: too long for the suite.
LEG_M = 3000.0
LEG_BEARING_DEG = 38.5
SETTLED_FROM_S = 160.0


def test_a_chart_plotter_hands_the_ship_a_leg_it_turns_onto_and_holds(tmp_path):
    path = write_scenario(tmp_path, duration=DURATION_S)
    path.write_text(path.read_text().replace('kind = "smc"', 'kind = "ilos"'))
    scenario = load_scenario(path)
    params = tmp_path / "params.toml"
    params.write_text("PLT_TIMEOUT = 60.0\nPLT_FALLBACK = 120.0\n")
    gcs_port, nmea_port = free_udp_port(), free_udp_port()
    gcs = mavutil.mavlink_connection(f"udpin:127.0.0.1:{gcs_port}", source_system=255, source_component=190)
    plotter = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    plotter.bind(("127.0.0.1", 0))
    plotter.setblocking(False)
    result: dict = {}
    runner = threading.Thread(target=lambda: result.update(run_over_wire(
        scenario, path, mode="lockstep", out_dir=tmp_path / "run", timeout_s=120,
        child_args={"autopilot": ["--gcs", f"udpout:127.0.0.1:{gcs_port}", "--nmea0183",
                                  f"udpin:127.0.0.1:{nmea_port}", "--params", str(params)]})), daemon=True)
    leg = None  # (origin, destination) lat/lon
    next_send = 0.0
    modes: list = []
    replies: list = []
    nav_at = None
    try:
        runner.start()
        end = time.monotonic() + 150
        while runner.is_alive() and time.monotonic() < end:
            try:
                replies += plotter.recv(4096).decode().split()
            except BlockingIOError:
                pass
            msg = gcs.recv_match(type=["GLOBAL_POSITION_INT", "HEARTBEAT"], blocking=True, timeout=0.05)
            if msg is None:
                continue
            if msg.get_type() == "HEARTBEAT":
                modes.append(msg.custom_mode)
                continue
            t = msg.time_boot_ms * 1e-3
            ship = (msg.lat * 1e-7, msg.lon * 1e-7)
            if t < LEG_AT_S or t < next_send:
                continue
            next_send = t + 1.0
            if leg is None:
                n, e = to_local(*ship, scenario.origin)
                b = math.radians(LEG_BEARING_DEG)
                leg = (ship, to_geodetic(n + LEG_M * math.cos(b), e + LEG_M * math.sin(b), scenario.origin))
            n, e = to_local(*ship, scenario.origin)
            o, d = (to_local(*p, scenario.origin) for p in leg)
            xte_nm = leg_errors(n, e, o, d).xte_m / 1852.0
            steer = "L" if xte_nm > 0 else "R"
            rmc = str(pynmea2.RMC("GP", "RMC", ("120000", "A", *dm(ship[0], True), *dm(ship[1], False), "14.0",
                                                "95.0", "161226", "", "")))
            burst = [rmb("START", "PLT1", *leg[1], xte_nm=abs(xte_nm), steer=steer),
                     apb("PLT1", xte_nm=abs(xte_nm), steer=steer), rmc]
            plotter.sendto("".join(s + "\r\n" for s in burst).encode(), ("127.0.0.1", nmea_port))
            if modes and modes[-1] != 15 and t >= LEG_AT_S + 1.0:   # the leg is in: GUIDED is NAV
                gcs.mav.command_long_send(1, 0, mavutil.mavlink.MAV_CMD_DO_SET_MODE, 0,
                                          mavutil.mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 15, 0, 0, 0, 0, 0)
            if nav_at is None and modes and modes[-1] == 15:
                nav_at = t
        runner.join(timeout=30)
        assert not runner.is_alive(), "the run did not end"
    finally:
        plotter.close()
        gcs.close()
    assert result["duration_s"] == pytest.approx(DURATION_S, abs=0.5)
    assert nav_at is not None and nav_at < LEG_AT_S + 10.0, modes[-20:]
    stats = json.loads((tmp_path / "run" / "autopilot_stats.json").read_text())
    assert stats.get("plotter_lost", 0) == 0 and stats["nmea0183_RMB"] >= 140 and stats["nmea0183_APB"] >= 140
    assert stats.get("nmea0183_bad_checksum", 0) == 0 and stats["plotter_leg"]["destination_id"] == "PLT1"
    assert stats["plotter_leg"]["origin_from"] == "ship"           # origin START is no waypoint it knows
    # the plant's states: the ship turned onto the plotter's leg and holds it
    o, d = (to_local(*p, scenario.origin) for p in leg)
    rows = read_states_csv(tmp_path / "run" / "states.csv")
    xte = [(r["t_s"], leg_errors(r["north_m"], r["east_m"], o, d).xte_m) for r in rows]
    settled = [abs(x) for t, x in xte if t >= SETTLED_FROM_S]
    assert max(abs(x) for _, x in xte) > 20.0                     # the turn onto the leg was a real one
    assert settled and max(settled) < 5.0, max(settled)
    heading_end = rows[-1]["heading_deg"] % 360.0
    assert abs(heading_end - LEG_BEARING_DEG) < 3.0               # on the leg's course, not the route's
    # the plotter shows the ship: HDT, ROT and RSA came back, checksums good
    kinds = {pynmea2.parse(line, check=True).sentence_type for line in replies if line.startswith("$")}
    assert {"HDT", "ROT", "RSA"} <= kinds
