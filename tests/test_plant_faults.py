"""The plant's declared faults ([[faults]], plant_emulator.faults): each kind's effect on what the
sensors publish or what the gear and engine do, the validation of the list, and a run with faults
in process and over the wire (the same faults, the same states), recorded in metrics.json,
faults.csv and the report."""

import json
import math
import textwrap

import pytest

from hil.wire.errors import ConfigError
from plant_emulator.faults import FaultSet, parse_faults
from plant_emulator.sensors import Reading
from plant_emulator.simulator import Simulator, initial_state

DEG = math.pi / 180


def faults(*entries, seed=1):
    return FaultSet(parse_faults(list(entries)), seed=seed)


def heading(t, value=1.0, rate=0.01):
    return [Reading("heading", t, {"heading_rad": value, "yaw_rate_radps": rate})]


def gnss(t, north=100.0, east=50.0):
    return [Reading("gnss", t, {"north_m": north, "east_m": east, "sog_mps": 7.0, "cog_rad": 0.5,
                                "vn_mps": 6.1, "ve_mps": 3.4})]


def test_heading_faults():
    fs = faults({"kind": "heading_frozen", "start_s": 10.0, "end_s": 20.0})
    assert fs.readings(5.0, heading(5.0, 1.0))[0].values["heading_rad"] == 1.0
    assert fs.readings(10.0, heading(10.0, 1.1))[0].values["heading_rad"] == 1.1
    assert fs.readings(15.0, heading(15.0, 1.5, 0.02))[0].values == {"heading_rad": 1.1, "yaw_rate_radps": 0.01}
    assert fs.readings(20.0, heading(20.0, 2.0))[0].values["heading_rad"] == 2.0  # over
    fs = faults({"kind": "heading_bias", "start_s": 0.0, "value": 3.0})
    assert fs.readings(1.0, heading(1.0, 1.0))[0].values["heading_rad"] == pytest.approx(1.0 + 3 * DEG)
    fs = faults({"kind": "heading_drift", "start_s": 10.0, "rate_per_s": 0.1})
    assert fs.readings(40.0, heading(40.0, 1.0))[0].values["heading_rad"] == pytest.approx(1.0 + 3 * DEG)


def test_gnss_faults():
    fs = faults({"kind": "gnss_frozen", "start_s": 0.0})
    fs.readings(0.0, gnss(0.0, 100.0))
    assert fs.readings(1.0, gnss(1.0, 107.0))[0].values["north_m"] == 100.0
    fs = faults({"kind": "gnss_jump", "start_s": 0.0, "value": 50.0, "direction_deg": 0.0})
    v = fs.readings(1.0, gnss(1.0))[0].values
    assert (v["north_m"], v["east_m"]) == pytest.approx((150.0, 50.0))
    burst = lambda seed: [faults({"kind": "gnss_noise_burst", "start_s": 0.0, "value": 10.0}, seed=seed)  # noqa: E731
                          .readings(k, gnss(k))[0].values["north_m"] for k in range(1)]
    fs = faults({"kind": "gnss_noise_burst", "start_s": 0.0, "value": 10.0}, seed=3)
    north = [fs.readings(k, gnss(k))[0].values["north_m"] - 100.0 for k in range(2000)]
    mean, std = sum(north) / len(north), (sum(x * x for x in north) / len(north)) ** 0.5
    assert abs(mean) < 1.0 and 9.0 < std < 11.0
    assert burst(3) == burst(3) and burst(3) != burst(4)  # seeded


def test_rudder_feedback_and_outage_faults():
    rudder = lambda t, d: [Reading("rudder", t, {"rudder_rad": d})]  # noqa: E731
    fs = faults({"kind": "rudder_feedback_frozen", "start_s": 0.0})
    fs.readings(0.0, rudder(0.0, 0.1))
    assert fs.readings(1.0, rudder(1.0, 0.3))[0].values["rudder_rad"] == 0.1
    fs = faults({"kind": "rudder_feedback_bias", "start_s": 0.0, "value": -2.0})
    assert fs.readings(1.0, rudder(1.0, 0.1))[0].values["rudder_rad"] == pytest.approx(0.1 - 2 * DEG)
    fs = faults({"kind": "sensor_outage", "start_s": 5.0, "end_s": 6.0, "sensor": "gnss"})
    both = gnss(5.5) + heading(5.5)
    assert [r.sensor for r in fs.readings(5.5, both)] == ["heading"]
    assert [r.sensor for r in fs.readings(6.0, gnss(6.0) + heading(6.0))] == ["gnss", "heading"]


def gear_run(entry, seconds=20.0, order_deg=20.0, rpm=90.0, start_delta_deg=0.0):
    sim = Simulator("container_a", dt=0.1, faults=faults(entry))
    sim.state = initial_state(sim.ship, 7.2, 0.0)
    state = sim.state
    import dataclasses

    sim.state = dataclasses.replace(state, delta=start_delta_deg * DEG)
    rudder, shaft = [], []
    for _ in range(int(seconds / 0.1)):
        sim.step(order_deg * DEG, rpm / 60.0)
        rudder.append(math.degrees(sim.state.delta))
        shaft.append(sim.state.n * 60.0)
    return sim, rudder, shaft


def test_steering_gear_faults():
    _, free, _ = gear_run({"kind": "rpm_limited", "start_s": 1e6, "value": 1.0})  # no fault in the window
    rate = free[9] - free[0]  # deg per 0.9 s at full rate
    _, stuck, _ = gear_run({"kind": "rudder_stuck", "start_s": 0.0}, start_delta_deg=5.0)
    assert max(stuck) == min(stuck) == pytest.approx(5.0)
    _, half, _ = gear_run({"kind": "steering_pump_lost", "start_s": 0.0})
    assert half[9] - half[0] == pytest.approx(rate / 2, rel=0.02)
    _, held, _ = gear_run({"kind": "rudder_no_response", "start_s": 0.0}, order_deg=20.0)
    assert held[-1] == pytest.approx(20.0, abs=0.5)  # holds the order it had at onset
    sim, runaway, _ = gear_run({"kind": "rudder_runaway", "start_s": 0.0, "direction": "port"}, order_deg=10.0)
    assert runaway[-1] == pytest.approx(-math.degrees(sim.ship.rudder_limit), abs=0.5)


def test_propulsion_faults():
    _, _, shaft = gear_run({"kind": "engine_shutdown", "start_s": 0.0}, seconds=120.0)
    assert shaft[-1] < 5.0
    _, _, shaft = gear_run({"kind": "rpm_limited", "start_s": 0.0, "value": 60.0}, seconds=120.0)
    assert shaft[-1] == pytest.approx(60.0, abs=0.5) and shaft[-1] < shaft[100]  # down to the limit, not past it
    assert min(shaft) >= 60.0 - 1e-6


@pytest.mark.parametrize("entry, field, words", [
    ({"kind": "jam", "start_s": 1.0}, r"faults\[0\]\.kind", "expected one of"),
    ({"kind": "kill_plant", "start_s": 1.0}, r"faults\[0\]\.restart_after_s", "required"),
    ({"kind": "kill_autopilot", "start_s": 1.0, "restart_after_s": 5.0, "end_s": 9.0}, r"faults\[0\]\.end_s",
     "not a field"),
    ({"kind": "kill_plant", "start_s": 1.0, "restart_after_s": 0.0}, r"faults\[0\]\.restart_after_s", "positive"),
    ({"kind": "can_loss", "start_s": 1.0}, r"faults\[0\]\.probability", "required"),
    ({"kind": "can_loss", "start_s": 1.0, "probability": 1.5}, r"faults\[0\]\.probability", "0 to 1"),
    ({"kind": "bus_flood", "start_s": 1.0, "frames_per_s": 0}, r"faults\[0\]\.frames_per_s", "> 0"),
    ({"kind": "heading_bias", "start_s": 1.0}, r"faults\[0\]\.value", "required"),
    ({"kind": "rudder_stuck", "start_s": 10.0, "end_s": 5.0}, r"faults\[0\]\.end_s", "after start_s"),
    ({"kind": "rudder_stuck", "start_s": 1.0, "value": 3}, r"faults\[0\]\.value", "not a field"),
    ({"kind": "sensor_outage", "start_s": 1.0, "sensor": "radar"}, r"faults\[0\]\.sensor", "expected one of"),
    ({"kind": "rudder_stuck", "start_s": float("nan")}, r"faults\[0\]\.start_s", "finite"),
])
def test_bad_fault_entries_are_refused_by_name(entry, field, words):
    with pytest.raises(ConfigError, match=field) as info:
        parse_faults([entry], "s.toml")
    assert words in str(info.value)


SCENARIO_FAULTS = """
[[faults]]
kind = "rudder_stuck"
start_s = 100.0
end_s = 130.0

[[faults]]
kind = "heading_bias"
start_s = 150.0
value = 2.0
"""


def faulty_seed_route(tmp_path, duration=220.0):
    base = (__import__("pathlib").Path(__file__).resolve().parents[1] / "scenarios" / "seed_route.toml").read_text()
    text = base.replace("duration_s = 1800.0", f"duration_s = {duration}") + textwrap.dedent(SCENARIO_FAULTS)
    path = tmp_path / "faulty.toml"
    path.write_text(text)
    return path


def test_faults_in_process_are_recorded_and_reported(tmp_path):
    import subprocess
    import sys

    path = faulty_seed_route(tmp_path)
    out = tmp_path / "run"
    done = subprocess.run([sys.executable, "-m", "hil.cli", "run", str(path), "--in-process", "--out", str(out)],
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    metrics = json.loads((out / "metrics.json").read_text())
    assert [f["kind"] for f in metrics["faults"]] == ["rudder_stuck", "heading_bias"]
    assert (out / "faults.csv").read_text().splitlines()[1:] == ["rudder_stuck,100.0,130.0,", "heading_bias,150.0,,value=2.0"]
    report = (out / "report.md").read_text()
    assert "## Injected faults" in report and "| rudder_stuck | 100 | 130 |" in report.replace(".0 ", " ")
    from hil.wire.records import read_states_csv

    rows = read_states_csv(out / "states.csv")
    stuck = [r["rudder_deg"] for r in rows if 100.1 <= r["t_s"] < 130.0]
    assert max(stuck) - min(stuck) < 1e-9  # jammed for the window
    free = [r["rudder_deg"] for r in rows if 130.0 <= r["t_s"] < 160.0]
    assert max(free) - min(free) > 0.01  # and moving after it


def test_faults_act_the_same_over_the_wire_as_in_process(tmp_path):
    from hil.bench.closed_loop import run_in_process
    from hil.bench.runner import run_over_wire
    from hil.wire.records import read_states_csv
    from hil.wire.scenario import load_scenario

    path = faulty_seed_route(tmp_path, duration=200.0)
    scenario = load_scenario(path)
    inproc = run_in_process(scenario).rows
    run_over_wire(scenario, path, mode="lockstep", out_dir=tmp_path / "wire", report=False)
    wire = read_states_csv(tmp_path / "wire" / "states.csv")
    assert len(wire) == len(inproc)
    for a, b in zip(inproc, wire):
        assert b["rudder_deg"] == pytest.approx(a["rudder_deg"], abs=1e-6), a["t_s"]
        assert b["heading_deg"] == pytest.approx(a["heading_deg"], abs=1e-6), a["t_s"]
