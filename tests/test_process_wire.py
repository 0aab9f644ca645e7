"""The two-process bench: `autopilot` and `plant-emulator` as separate OS processes over MAVLink UDP and
CAN (python-can udp_multicast on a private port per run), on a short scenario written into tmp.

- lockstep over the wire equals the in-process run within 1 % (encoding resolution only);
- lockstep is deterministic: two runs give byte-identical states.csv (and can.log);
- the wire logs decode (candump through the DBC, tlog through pymavlink) to the states.csv values;
- a realtime smoke run: orders flow, states advance (behaviour, not timing).
"""

import csv
import json
import math
import os
import sys

import cantools
import pytest

from hil.wire.realtime import CPU_LATENCY_DEVICE, current_cpu_latency_us
from hil.bench.closed_loop import run_in_process
from hil.wire.codecs.can import DBC_DIR
from hil.wire.logs import read_candump, read_tlog
from hil.wire.node import GNSS_ADDRESS
from hil.wire.records import read_states_csv
from hil.bench.report import states_from_logs
from hil.bench.runner import run_over_wire
from plant_emulator.emulator import TickTiming, answer_samples
from hil.wire.scenario import load_scenario

pytestmark = pytest.mark.slow

# container ship A on a short dog-leg: a 45 deg turn at WP1 about 90 s in, run for 200 s
SHORT = """
[scenario]
name = "short_dogleg"
duration_s = {duration}
dt_s = 0.1
control_rate_hz = 10.0

[ship]
name = "container_a"

[origin]
lat_deg = 38.80
lon_deg = 122.00

[initial]
heading_deg = {heading}
u_mps = 7.2

[route]
waypoints_ne_m = [[0.0, 0.0], [800.0, 400.0], [1000.0, 1300.0]]

[controller]
kind = "smc"

[speed]
mode = "speed"
setpoint_mps = 7.2
{extra}
"""


def write_scenario(tmp_path, name="short.toml", duration=200.0, heading=26.56, extra=""):
    path = tmp_path / name
    path.write_text(SHORT.format(duration=duration, heading=heading, extra=extra))
    return path


@pytest.fixture(scope="module")
def lockstep_runs(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("wire")
    path = write_scenario(tmp)
    scenario = load_scenario(path)
    first = run_over_wire(scenario, path, mode="lockstep", speed=1.0, out_dir=tmp / "a", progress=False)
    second = run_over_wire(scenario, path, mode="lockstep", speed=1.0, out_dir=tmp / "b", progress=False)
    in_process = run_in_process(scenario)
    return {"tmp": tmp, "scenario": scenario, "a": first, "b": second, "in_process": in_process}


def close(a, b, rel=0.01, floor=0.0):
    return abs(a - b) <= max(rel * max(abs(a), abs(b)), floor)


def test_lockstep_over_the_wire_equals_the_in_process_run_within_one_percent(lockstep_runs):
    wire, ref = lockstep_runs["a"], lockstep_runs["in_process"].metrics
    assert wire["lockstep_timeouts"] == 0
    assert wire["mode"] == "lockstep"
    # same record: one row per tick, same end
    rows = read_states_csv(lockstep_runs["tmp"] / "a" / "states.csv")
    assert len(rows) == len(lockstep_runs["in_process"].rows)
    assert wire["reached"] == ref["reached"]
    assert close(wire["duration_s"], ref["duration_s"], floor=0.1)
    # track keeping: 1 % of the value, or 2 cm (the NMEA 2000 position resolution is 1e-7 deg ~ 1 cm)
    for key in ("max_abs_xte_m", "max_abs_xte_settled_m", "rms_xte_settled_m", "max_turn_overshoot_m"):
        if ref[key] is None or (isinstance(ref[key], float) and math.isnan(ref[key])):
            continue
        assert close(wire[key], ref[key], floor=0.02), (key, wire[key], ref[key])
    for got, want in zip(wire["closest_approach_m"], ref["closest_approach_m"]):
        assert close(got, want, floor=0.02)
    # the turn really happened in both (the comparison is not of two straight lines)
    assert ref["max_abs_xte_m"] > 1.0
    # rudder work: the 127245 angle order moves in 0.0001 rad (0.0057 deg) steps, so an order that
    # hovers at a step boundary dithers by one step; that adds at most one step of travel per tick
    step_deg = math.degrees(0.0001)
    assert abs(wire["total_rudder_travel_deg"] - ref["total_rudder_travel_deg"]) <= step_deg * len(rows)
    assert close(wire["rudder_reversals_per_min"], ref["rudder_reversals_per_min"], floor=0.05)
    # and state by state: the track never departs from the in-process one by more than 0.5 m
    ref_rows = lockstep_runs["in_process"].rows
    worst = max(math.hypot(a["north_m"] - b["north_m"], a["east_m"] - b["east_m"]) for a, b in zip(rows, ref_rows))
    assert worst < 0.5


def test_lockstep_is_deterministic(lockstep_runs):
    a, b = lockstep_runs["tmp"] / "a", lockstep_runs["tmp"] / "b"
    assert (a / "states.csv").read_bytes() == (b / "states.csv").read_bytes()
    assert (a / "can.log").read_bytes() == (b / "can.log").read_bytes()
    assert json.loads((a / "metrics.json").read_text())["max_abs_xte_m"] == \
        json.loads((b / "metrics.json").read_text())["max_abs_xte_m"]


# sha256 of the short scenario's lockstep states.csv, as main's code wrote it before the lockstep
# speed-ups of issue 17 (compiled encode plans, leaner receive and log paths): they change speed, not
# values. A deliberate change of the plant, the autopilot or the wire resolution changes it: take the
# new hash then, and say why in the commit.
GOLDEN_STATES_SHA256 = "4a7bf5f61219990f9da49cfa5ae8462eff49b70cba1caa66bb7caa827501b379"


def test_lockstep_states_csv_is_the_golden_one(lockstep_runs):
    import hashlib

    got = hashlib.sha256((lockstep_runs["tmp"] / "a" / "states.csv").read_bytes()).hexdigest()
    assert got == GOLDEN_STATES_SHA256, "states.csv changed: the run's values moved (see GOLDEN_STATES_SHA256)"


def test_run_directory_holds_every_output(lockstep_runs):
    out = lockstep_runs["tmp"] / "a"
    for name in ("states.csv", "can.log", "mavlink.tlog", "metrics.json", "report.md", "track.png",
                 "timeseries.png", "run.json", "autopilot.toml"):
        assert (out / name).stat().st_size > 0, name
    assert lockstep_runs["a"]["report"].endswith("report.md")


def test_wire_logs_decode_to_the_states_csv_values(lockstep_runs):
    out = lockstep_runs["tmp"] / "a"
    rows = read_states_csv(out / "states.csv")
    rebuilt = states_from_logs(out)
    assert len(rebuilt) == len(rows)
    # tolerance: half a wire resolution step, plus the csv's printed precision
    half = {"heading_deg": math.degrees(0.0001) / 2 + 1e-4, "rudder_deg": math.degrees(0.0001) / 2 + 1e-4,
            "rudder_order_deg": 1e-4, "rpm": 0.125 + 1e-3, "rpm_order": 1e-3, "lat_deg": 0.5e-7 + 1e-9,
            "lon_deg": 0.5e-7 + 1e-9, "north_m": 0.012, "east_m": 0.012, "r_degps": 1e-5,
            "xte_m": 1e-4, "u_mps": 0.01, "v_mps": 0.01}
    for got, want in zip(rebuilt, rows):
        assert got["t_s"] == pytest.approx(want["t_s"], abs=1e-6)
        assert got["wp_index"] == want["wp_index"]
        for key, tol in half.items():
            printed = 5e-6 * abs(want[key])  # states.csv prints 6 significant digits
            assert abs(got[key] - want[key]) <= tol + printed, (key, want["t_s"], got[key], want[key])

    # and independently of hil's profile layer: raw cantools on the shipped DBC, raw pymavlink fields
    db = cantools.database.load_file(str(DBC_DIR / "nmea2000_shiphil.dbc"))
    rudder = db.get_message_by_name("Rudder")
    orders = [f for f in read_candump(out / "can.log")
              if (f.arbitration_id >> 8) & 0x1FFFF == 127245 and (f.arbitration_id & 0xFF) == 0x20]
    by_t = {round(r["t_s"], 3): r for r in rows}
    checked = 0
    for frame in orders:
        row = by_t.get(round(frame.timestamp, 3))
        if row is None:
            continue
        angle = rudder.decode(bytes(frame.data))["AngleOrder"]
        assert math.degrees(angle) == pytest.approx(row["rudder_order_deg"], abs=1e-4)
        checked += 1
    assert checked >= len(rows) - 1
    hac = [(msg.time_usec * 1e-6, msg) for _t, msg in read_tlog(out / "mavlink.tlog")
           if msg.get_type() == "HIL_ACTUATOR_CONTROLS"]
    assert len(hac) == len(rows)
    rpm_max = lockstep_runs["in_process"].config.rpm_max
    for t, msg in hac:
        row = by_t[round(t, 3)]
        assert msg.flags & 1  # HIL_ACTUATOR_CONTROLS_FLAGS_LOCKSTEP
        assert msg.controls[2] * rpm_max == pytest.approx(row["rpm_order"], abs=0.13)  # CAN 0.125 rpm steps


def test_the_lockstep_tick_carries_on_mavlink_only_what_is_read(lockstep_runs):
    # the autopilot reads NMEA 2000 (the default source): the plant's MAVLink is the tick marker
    # alone, no HIL_GPS or RAW_RPM; the autopilot's NAV_CONTROLLER_OUTPUT goes every tick (its XTE is
    # states.csv's) and MISSION_CURRENT on a change and once a second, not every tick
    from hil.wire.node import AUTOPILOT_COMPONENT, PLANT_COMPONENT

    rows = read_states_csv(lockstep_runs["tmp"] / "a" / "states.csv")
    log = [(t, msg) for t, msg in read_tlog(lockstep_runs["tmp"] / "a" / "mavlink.tlog")]
    plant = [msg.get_type() for _t, msg in log if msg.get_srcComponent() == PLANT_COMPONENT]
    assert set(plant) == {"HIL_STATE_QUATERNION"} and len(plant) == len(rows)
    pilot = [(t, msg) for t, msg in log if msg.get_srcComponent() == AUTOPILOT_COMPONENT]
    kinds = [msg.get_type() for _t, msg in pilot]
    assert kinds.count("NAV_CONTROLLER_OUTPUT") == kinds.count("HIL_ACTUATOR_CONTROLS") == len(rows)
    mission = [(t, int(msg.seq), int(msg.mission_state)) for t, msg in pilot if msg.get_type() == "MISSION_CURRENT"]
    changed = [t for (t, *now), (_t, *before) in zip(mission[1:], mission) if now != before]
    duration = rows[-1]["t_s"] - rows[0]["t_s"]
    assert abs(len(mission) - duration - len(changed)) <= 2
    # each change went out at the tick it happened: states.csv's waypoint column moves at those ticks
    moved = [r["t_s"] for a, r in zip(rows, rows[1:]) if r["wp_index"] != a["wp_index"]]
    assert moved and moved == pytest.approx(changed, abs=1e-6)  # waypoint 1 -> 2 at the turn


def test_every_tsc1_goes_to_the_engine_controller_and_the_rates_hold_on_the_bus(lockstep_runs):
    # as canboat would see the bus: every TSC1 goes to the plant's engine controller at 0x00 (its claim:
    # test_both_programs_claim_their_nmea2000_address_on_the_bus); the autopilot's 129283 and 127237 go
    # at 1 Hz, the plant's 129026 with each fix (10 Hz)
    from hil.wire.codecs import nmea2000 as n2k

    frames = read_candump(lockstep_runs["tmp"] / "a" / "can.log")
    by_pgn: dict = {}
    for frame in frames:
        cid = n2k.parse_id(frame.arbitration_id)
        by_pgn.setdefault((cid.pgn, cid.source), []).append((frame.timestamp, cid.destination))
    tsc1 = by_pgn[(0, 0x20)]
    rows = read_states_csv(lockstep_runs["tmp"] / "a" / "states.csv")
    assert len(tsc1) >= len(rows) - 1 and {dest for _t, dest in tsc1} == {0x00}
    duration = rows[-1]["t_s"] - rows[0]["t_s"]
    xte = [t for t, _d in by_pgn[(129283, 0x20)]]
    assert abs(len(xte) - duration) <= 2 and min(b - a for a, b in zip(xte, xte[1:])) >= 1.0 - 1e-3
    track_starts = [f for f in frames if n2k.parse_id(f.arbitration_id).pgn == 127237 and f.data[0] & 0x1F == 0]
    assert abs(len(track_starts) - duration) <= 2  # a fast packet's first frame has index 0
    assert abs(len(by_pgn[(129026, GNSS_ADDRESS)]) - len(by_pgn[(129025, GNSS_ADDRESS)])) <= 1


@pytest.mark.serial  # realtime timing: run alone (make test)
def test_realtime_smoke_orders_flow_and_states_advance(tmp_path):
    # start 20 deg off the track so the autopilot must steer: a rudder order has to come back
    # and hold the CPUs' wake-up latency at 0 us while it runs ([wire] rt_cpu_latency_us)
    path = write_scenario(tmp_path, duration=4.0, heading=6.56, extra="[wire]\nrt_cpu_latency_us = 0\n")
    limit_before = current_cpu_latency_us()
    metrics = run_over_wire(load_scenario(path), path, mode="realtime", speed=1.0, out_dir=tmp_path / "rt")
    rows = read_states_csv(tmp_path / "rt" / "states.csv")
    assert 30 <= len(rows) <= 42                      # 10 Hz for 4 s of wall-clock time
    ts = [r["t_s"] for r in rows]
    assert all(b > a for a, b in zip(ts, ts[1:]))
    assert rows[-1]["north_m"] > rows[0]["north_m"] + 20      # 7.2 m/s for ~4 s
    assert max(r["rpm_order"] for r in rows) > 50             # the speed order arrived
    assert max(abs(r["rudder_order_deg"]) for r in rows[5:]) > 1.0   # and the rudder order
    assert max(abs(r["rudder_deg"]) for r in rows) > 0.5      # the gear followed it
    assert metrics["mode"] == "realtime"
    # the hypervisor's steal over the run is reported beside the timing figures (Linux: a number)
    on_disk = json.loads((tmp_path / "rt" / "metrics.json").read_text())
    if sys.platform.startswith("linux"):
        assert isinstance(metrics["host_steal_ms"], float) and 0.0 <= metrics["host_steal_ms"] < 1000.0 * 4 * 2
        assert on_disk["host_steal_ms"] == metrics["host_steal_ms"]
    for key in ("latency_p50_ms", "latency_p99_ms", "jitter_p50_ms", "jitter_p99_ms"):
        assert metrics[key] is not None and metrics[key] >= 0
    # both programs rehearsed (cache warming), without a word on stderr: the plant (on its own
    # clock) before most ticks; the autopilot before each tick whose heading did not come first, and
    # every tick after the first with data is one or the other (how many are missed is the
    # machine's: a busy host's steal time delays the wake-ups, docs/bench.md)
    plant_stats = json.loads((tmp_path / "rt" / "plant_stats.json").read_text())
    assert plant_stats.get("rehearsals", 0) >= 25, plant_stats.get("rehearsals")
    pilot_stats = json.loads((tmp_path / "rt" / "autopilot_stats.json").read_text())
    with_data = pilot_stats["ticks"] - pilot_stats.get("ticks_without_data", 0)
    assert pilot_stats.get("rehearsals", 0) >= 1
    assert with_data - 3 <= pilot_stats["rehearsals"] + pilot_stats.get("rehearsals_missed", 0) <= with_data - 1
    for name in ("plant-emulator.stderr", "autopilot.stderr"):
        err = (tmp_path / "rt" / name).read_text()
        assert "rehearsal switched off" not in err
        # each program said what became of the wake-up latency limit: held where the device is
        # writable (Linux, root), else why not; and it was dropped with the programs
        program = name.split(".")[0]
        if os.access(CPU_LATENCY_DEVICE, os.W_OK):
            assert f"{program}: CPU wake-up latency held at 0 us" in err
        else:
            assert f"{program}: CPU wake-up latency not limited" in err
    assert current_cpu_latency_us() == limit_before
    # the autopilot held its orders to the fixed output instant (0.8 ms after the heading, default)
    pilot = json.loads((tmp_path / "rt" / "autopilot_stats.json").read_text())
    assert pilot["output_phase_ms"] == pytest.approx(0.8) and pilot["ready_samples"] >= 25
    # timing.csv: a row per tick, and its samples are the ones metrics.json summarises
    with (tmp_path / "rt" / "timing.csv").open(newline="") as f:
        timing = list(csv.DictReader(f))
    assert len(timing) == len(rows)
    assert [float(r["t_s"]) for r in timing] == pytest.approx(ts, abs=1e-3)
    latencies = [float(r["latency_ms"]) for r in timing if r["latency_ms"]]
    jitters = [float(r["jitter_ms"]) for r in timing if r["jitter_ms"]]
    assert len(latencies) >= len(rows) - 3 and len(jitters) == len(latencies) - 1
    assert min(latencies) > 0
    assert max(latencies[1:]) == pytest.approx(metrics["latency_max_ms"], abs=1e-3)
    assert max(jitters[1:]) == pytest.approx(metrics["jitter_max_ms"], abs=1e-3)
    # on Linux every answer carries the kernel's receive stamp: latency ends at the arrival, and the
    # plant's own parse delay after it is recorded apart (never negative)
    plant = json.loads((tmp_path / "rt" / "plant_stats.json").read_text())
    if sys.platform.startswith("linux"):
        assert plant.get("answers_kernel_stamped", 0) >= len(latencies) and not plant.get("answers_not_stamped")
        parses = [float(r["parse_ms"]) for r in timing if r["parse_ms"]]
        assert len(parses) == len(latencies) and min(parses) >= 0.0


def test_a_gnss_outage_is_alerted_dead_reckoned_through_and_reported(tmp_path):
    # fault injection: no fix for 10 s of a lockstep run. The autopilot alerts after its 5 s
    # position time-out, steers on dead reckoning, alerts when the fixes are back; the plant keeps
    # the alerts, the tlog has them, and the report lists them
    from hil.bench.report import read_alerts

    path = write_scenario(tmp_path, duration=40.0, extra="[sensors]\ngnss = { outages = [[10.0, 20.0]] }\n")
    metrics = run_over_wire(load_scenario(path), path, mode="lockstep", out_dir=tmp_path / "out", progress=False)
    out = tmp_path / "out"
    alerts = json.loads((out / "plant_stats.json").read_text())["alerts"]
    assert [(sev, text) for _t, sev, text in alerts] == [(4, "Position lost: dead reckoning"), (5, "Position back")]
    assert alerts[0][0] == pytest.approx(14.9, abs=0.11) and alerts[1][0] == pytest.approx(20.0, abs=0.11)
    logged = read_alerts(out / "mavlink.tlog")       # the tlog says the same (to its microseconds)
    assert [(name, text) for _t, name, text in logged] == [("WARNING", alerts[0][2]), ("NOTICE", alerts[1][2])]
    assert [t for t, _n, _x in logged] == pytest.approx([alerts[0][0], alerts[1][0]], abs=1e-5)
    report = (out / "report.md").read_text()
    assert "## Alerts" in report and "| WARNING | Position lost: dead reckoning |" in report
    assert "| NOTICE | Position back |" in report
    err = (out / "autopilot.stderr").read_text()
    assert "no position fix for 5.0 s: dead reckoning" in err and "position back" in err
    # dead reckoning on the first leg's straight line kept the track: XTE stayed small throughout
    rows = read_states_csv(out / "states.csv")
    assert max(abs(r["xte_m"]) for r in rows if 10.0 <= r["t_s"] <= 25.0) < 5.0
    assert metrics["lockstep_timeouts"] == 0


def test_a_heading_outage_in_lockstep_fails_before_anything_starts(tmp_path):
    from hil.wire.errors import ConfigError

    path = write_scenario(tmp_path, duration=40.0, extra="[sensors]\nheading = { outages = [[10.0, 11.0]] }\n")
    with pytest.raises(ConfigError, match="sensors.heading.outages: a heading outage stops a lockstep run"):
        run_over_wire(load_scenario(path), path, mode="lockstep", out_dir=tmp_path / "out", progress=False)
    assert not (tmp_path / "out" / "plant-emulator.stderr").exists()


def test_lockstep_with_mavlink_sensors_and_orders_also_equals_the_in_process_run(lockstep_runs, tmp_path):
    # the autopilot reads HIL_GPS / HIL_STATE_QUATERNION, the plant applies HIL_ACTUATOR_CONTROLS
    path = write_scenario(tmp_path, extra='[wire]\nsource = "mavlink"\norders = "mavlink"\n')
    wire = run_over_wire(load_scenario(path), path, mode="lockstep", speed=1.0, out_dir=tmp_path / "m")
    ref = lockstep_runs["in_process"].metrics
    assert wire["lockstep_timeouts"] == 0
    assert wire["reached"] == ref["reached"]
    for key in ("max_abs_xte_m", "rms_xte_settled_m", "max_turn_overshoot_m"):
        assert close(wire[key], ref[key], floor=0.02), (key, wire[key], ref[key])
    rows = read_states_csv(tmp_path / "m" / "states.csv")
    # MAVLink carries the orders as float32 fractions of the limits: no 1e-4 rad steps here
    assert max(abs(a["rudder_order_deg"] - b["rudder_order_deg"])
               for a, b in zip(rows, lockstep_runs["in_process"].rows)) < 0.5


def test_accelerated_runs_at_n_times_the_wall_clock(tmp_path):
    path = write_scenario(tmp_path, duration=20.0, heading=6.56)
    metrics = run_over_wire(load_scenario(path), path, mode="accelerated", speed=10.0, out_dir=tmp_path / "x")
    rows = read_states_csv(tmp_path / "x" / "states.csv")
    assert metrics["mode"] == "accelerated" and metrics["speed"] == 10.0
    assert len(rows) == 201                       # 20 simulated seconds at 10 Hz, in about 2 s of wall time
    assert max(abs(r["rudder_order_deg"]) for r in rows[10:]) > 1.0
    assert json.loads((tmp_path / "x" / "plant_stats.json").read_text())["control_period_wall_s"] == pytest.approx(0.01)


def test_a_speed_the_machine_cannot_keep_up_with_runs_late_finishes_and_says_how_late(tmp_path):
    # 1000x: a 0.1 ms wall control period, far below what two Python processes on this machine can
    # step, sample, send and answer in; the plant runs late from the first tick on (the case that
    # once ended in `select`'s "timeout must be non-negative")
    path = write_scenario(tmp_path, duration=10.0, heading=6.56)
    metrics = run_over_wire(load_scenario(path), path, mode="accelerated", speed=1000.0, out_dir=tmp_path / "x")
    stats = json.loads((tmp_path / "x" / "plant_stats.json").read_text())
    assert len(read_states_csv(tmp_path / "x" / "states.csv")) == 101   # every tick ran, none dropped
    assert stats["late_ticks"] > 0 and stats["tick_late_max_ms"] > stats["late_tick_tolerance_ms"] > 0
    assert stats["tick_late_p99_ms"] > 0
    for key in ("late_ticks", "tick_late_p99_ms", "tick_late_max_ms"):
        assert metrics[key] == stats[key]
    report = (tmp_path / "x" / "report.md").read_text()
    assert f"| late_ticks | {stats['late_ticks']} |" in report and "ran late" in report
    assert "went out late" in (tmp_path / "x" / "plant-emulator.stderr").read_text()


def test_hil_report_rebuilds_the_report_from_the_wire_logs_alone(lockstep_runs, tmp_path, capsys):
    import shutil

    from hil.cli import main as hil_main

    src = lockstep_runs["tmp"] / "a"
    logs_only = tmp_path / "logs_only"
    logs_only.mkdir()
    for name in ("can.log", "mavlink.tlog", "run.json"):   # no states.csv, no metrics.json
        shutil.copy(src / name, logs_only / name)
    assert hil_main(["report", str(logs_only)]) == 0
    assert str(logs_only / "report.md") in capsys.readouterr().out
    rebuilt = json.loads((logs_only / "metrics_from_logs.json").read_text())
    wire = lockstep_runs["a"]
    assert rebuilt["reached"] == wire["reached"]
    assert close(rebuilt["max_abs_xte_m"], wire["max_abs_xte_m"], floor=0.05)
    assert (logs_only / "track.png").stat().st_size > 20_000 and (logs_only / "timeseries.png").exists()


def test_both_programs_claim_their_nmea2000_address_on_the_bus(lockstep_runs):
    from hil.wire.codecs import nmea2000 as n2k
    from hil.wire.logs import read_candump

    claims = {}
    for frame in read_candump(lockstep_runs["tmp"] / "a" / "can.log"):
        can_id = n2k.parse_id(frame.arbitration_id)
        if can_id.pgn == n2k.PGN_ADDRESS_CLAIM:
            claims[can_id.source] = n2k.IsoName.from_bytes(bytes(frame.data))
    # the plant is the devices of a real bus, each with its own NAME and address (docs/protocol.md)
    assert set(claims) == {0x00, 0x10, 0x12, 0x14, 0x20}
    functions = {address: (name.device_class, name.device_function) for address, name in claims.items()}
    assert functions == {0x10: (40, 155),   # the steering gear: steering, rudder
                         0x12: (60, 140),   # the gyro: navigation, ownship attitude
                         0x14: (60, 145),   # the GNSS receiver: navigation, ownship position (GNSS)
                         0x00: (50, 140),   # the J1939 engine controller the TSC1 orders go to: propulsion, engine
                         0x20: (40, 150)}   # the autopilot: steering, autopilot
    assert len({name.to_int() for name in claims.values()}) == 5
    # each device sends its own PGNs from its own address, and nothing else of the plant's; every
    # device its 126993 Heartbeat every 60 s of simulated time, the first at the start
    sent: dict = {}
    beats: dict = {}
    for frame in read_candump(lockstep_runs["tmp"] / "a" / "can.log"):
        can_id = n2k.parse_id(frame.arbitration_id)
        if can_id.pgn not in (n2k.PGN_ADDRESS_CLAIM, n2k.PGN_ISO_REQUEST):
            sent.setdefault(can_id.source, set()).add(can_id.pgn)
        if can_id.pgn == n2k.PGN_HEARTBEAT:
            beats.setdefault(can_id.source, []).append((round(frame.timestamp, 3), n2k.parse_heartbeat(frame)["sequence"]))
    beat = n2k.PGN_HEARTBEAT
    assert sent[0x12] == {127250, 127251, beat} and sent[0x14] == {129025, 129026, beat}
    assert sent[0x00] == {61444, beat} and sent[0x10] == {127245, beat}  # the engine: EEC1 alone
    end = read_states_csv(lockstep_runs["tmp"] / "a" / "states.csv")[-1]["t_s"]
    expected = [(60.0 * k, k) for k in range(int(end // 60) + 1)]
    assert len(expected) >= 3 and beats == {address: expected for address in claims}


def test_answer_samples_take_the_kernel_arrival_and_fall_back_to_the_parse_time():
    period = 0.05
    ticks = [TickTiming(0.00, 10.000, 0.0, 0.002, answer_wire=10.0010, answer_parsed=10.0012),
             TickTiming(0.05, 10.050, 0.0, 0.002, answer_wire=10.0515, answer_parsed=10.0530),
             TickTiming(0.10, 10.100, 0.0, 0.002),                                   # no answer
             TickTiming(0.15, 10.150, 0.0, 0.002, answer_parsed=10.1520)]            # no stamp
    (l0, j0, p0), (l1, j1, p1), (l2, j2, p2), (l3, j3, p3) = answer_samples(ticks, period)
    assert l0 == pytest.approx(0.0010) and j0 is None and p0 == pytest.approx(0.0002)
    # the plant parsing late (1.5 ms after arrival) adds nothing to the autopilot's latency or jitter
    assert l1 == pytest.approx(0.0015) and j1 == pytest.approx(0.0005) and p1 == pytest.approx(0.0015)
    assert (l2, j2, p2) == (None, None, None)
    # spacing against the last answered tick (two periods back): 0.1005 s -> 0.0505 s off one period
    assert l3 == pytest.approx(0.0020) and j3 == pytest.approx(abs(10.1520 - 10.0515 - period)) and p3 is None
