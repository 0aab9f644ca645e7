"""`hil run --in-process` honours `[sensors]`: the in-process loop runs the emulator's seeded sensor
suite (rate grid, latency, noise, outages) and hands the autopilot what the wire autopilot holds.

- with a noisy table, the in-process run and a lockstep run over the wire (two processes) see the
  same samples (the plant's published 129025 position and 127250 heading against the in-process
  Measurements) and agree within 1 % on the turn and settled metrics;
- the table is honoured: a noisy run differs from the ideal one, its fixes carry the configured
  noise, come at the GNSS rate and are held between fixes with `fix_t` the fix's time;
- a heading outage (allowed in process, refused in lockstep) steps the autopilot on the stale
  heading with its `heading_t` instead of skipping the tick, and the autopilot's heading fall-back
  (midships) acts.
"""

import math
import pathlib

import numpy as np
import pytest

from hil.bench.closed_loop import run_in_process
from hil.wire.codecs.can import CanProfile
from hil.wire.geodesy import to_local
from hil.wire.logs import read_candump
from hil.wire.records import read_states_csv
from hil.wire.scenario import load_scenario

ROOT = pathlib.Path(__file__).resolve().parents[1]
SEED = ROOT / "scenarios" / "seed_route.toml"

# the example of docs/bench.md: GNSS at 5 Hz, 1.5 m, 0.2 s old; heading 0.1 deg, rate of turn 0.01 deg/s
NOISY = """
[sensors]
seed = 7
gnss = { rate_hz = 5, latency_s = 0.2, position_noise_m = 1.5 }
heading = { heading_noise_deg = 0.1, yaw_rate_noise_degps = 0.01 }
"""


def seed_route(tmp_path, name, duration_s, sensors=""):
    """The seed route cut at `duration_s`, with a `[sensors]` table appended."""
    text = SEED.read_text()
    assert "duration_s = 1800.0" in text
    path = tmp_path / name
    path.write_text(text.replace("duration_s = 1800.0", f"duration_s = {duration_s}") + sensors)
    return path


def close(a, b, rel=0.01):
    return abs(a - b) <= rel * max(abs(a), abs(b))


@pytest.mark.slow
def test_noisy_in_process_and_lockstep_see_the_same_samples_and_agree_within_one_percent(tmp_path):
    from hil.bench.runner import run_over_wire

    # 360 s: the first leg settled (260 s of settled samples), the turn at WP1 and its whole overshoot
    path = seed_route(tmp_path, "noisy.toml", 360.0, NOISY)
    scenario = load_scenario(path)
    inproc = run_in_process(scenario)
    wire = run_over_wire(scenario, path, mode="lockstep", out_dir=tmp_path / "wire", progress=False)
    assert wire["lockstep_timeouts"] == 0

    # same samples: what the plant published (its can.log, simulated time stamps) is what the
    # in-process autopilot stepped on, to the bit (both went through the profile's resolution)
    profile = CanProfile.load("default")
    fixes, headings = {}, {}
    for frame in read_candump(tmp_path / "wire" / "can.log"):
        decoded = profile.decode_frame(frame, sources=(0x12, 0x14))  # the plant's gyro and GNSS receiver
        if decoded is None:
            continue
        t = round(frame.timestamp, 3)
        if "lat" in decoded.values:
            fixes[t] = (decoded.values["lat"], decoded.values["lon"])
        if "heading" in decoded.values:
            headings[t] = decoded.values["heading"]
    meas = inproc.measurements
    assert len(meas) == len(read_states_csv(tmp_path / "wire" / "states.csv"))
    new_fixes = [m for m in meas if m.fix_t == m.t]
    assert len(fixes) == len(new_fixes) == pytest.approx(len(meas) / 2, abs=1)  # 5 Hz against 10 Hz
    for m in new_fixes:
        assert fixes[round(m.t, 3)] == (m.lat_deg, m.lon_deg), m.t
    assert len(headings) == len(meas)
    assert all(headings[round(m.t, 3)] == m.heading_rad for m in meas)
    # and those samples are noisy: the fixes scatter about the true track by the configured 1.5 m
    truth = {round(r["t_s"], 3): r for r in inproc.rows}
    errors = []
    for m in new_fixes[10:]:
        # published at t, sampled 0.2 s before (the latency)
        before = truth[round(m.t - 0.2, 3)]
        north, east = to_local(m.lat_deg, m.lon_deg, scenario.origin)
        errors += [north - before["north_m"], east - before["east_m"]]
    assert 1.3 < float(np.std(errors)) < 1.7

    # same results: turn and settled metrics within 1 %
    ref = inproc.metrics
    print({key: (ref[key], wire[key]) for key in ("max_turn_overshoot_m", "rms_xte_settled_m",
                                                  "rudder_reversals_per_min", "settled_time_s")})
    assert ref["settled_time_s"] > 200.0 and ref["max_turn_overshoot_m"] > 5.0  # a turn and a settled stretch
    assert ref["rudder_reversals_per_min"] > 10.0  # the noise reaches the rudder
    for key in ("max_turn_overshoot_m", "max_abs_xte_after_turn_m", "rms_xte_settled_m", "max_abs_xte_settled_m",
                "rudder_reversals_per_min", "total_rudder_travel_deg"):
        assert close(ref[key], wire[key]), (key, ref[key], wire[key])
    assert ref["settled_time_s"] == pytest.approx(wire["settled_time_s"], abs=0.11)


def test_the_sensor_table_is_honoured_in_process(tmp_path):
    duration = 200.0
    ideal = run_in_process(load_scenario(seed_route(tmp_path, "ideal.toml", duration)))
    noisy = run_in_process(load_scenario(seed_route(tmp_path, "noisy.toml", duration, NOISY)))
    # the noise reaches the rudder: the ideal first leg is steered smoothly, the noisy one is not
    assert ideal.metrics["rudder_reversals_per_min"] < 1.0
    assert noisy.metrics["rudder_reversals_per_min"] > 10.0
    assert noisy.metrics["total_rudder_travel_deg"] > 5 * ideal.metrics["total_rudder_travel_deg"]
    assert noisy.metrics["rms_xte_settled_m"] > 2 * ideal.metrics["rms_xte_settled_m"]
    # 5 Hz fixes held over the 10 Hz ticks, fix_t the time each was published
    fix_times = [m.fix_t for m in noisy.measurements]
    assert fix_times[:6] == pytest.approx([0.0, 0.0, 0.2, 0.2, 0.4, 0.4])
    assert [m.lat_deg for m in noisy.measurements[:4:2]] == [m.lat_deg for m in noisy.measurements[1:4:2]]
    # the heading carries its noise (0.1 deg) and its time
    psi = np.array([m.heading_rad for m in noisy.measurements])
    true = np.radians([r["heading_deg"] for r in noisy.rows[: len(psi)]])
    err = np.degrees((psi - true + math.pi) % (2 * math.pi) - math.pi)
    assert 0.08 < float(np.std(err)) < 0.12
    assert all(m.heading_t == m.t for m in noisy.measurements)
    # the ideal run's measurements are the truth to the wire's resolution (1e-7 deg, 1e-4 rad)
    for m, r in zip(ideal.measurements[::100], ideal.rows[::100]):
        north, east = to_local(m.lat_deg, m.lon_deg, ideal.scenario.origin)
        assert math.hypot(north - r["north_m"], east - r["east_m"]) < 0.02
        assert abs(math.degrees(m.heading_rad) - r["heading_deg"]) < 0.006


def test_a_heading_outage_in_process_steps_on_the_stale_heading_with_its_time(tmp_path):
    table = "\n[sensors]\nheading = { outages = [[20.0, 23.0]] }\n"
    run = run_in_process(load_scenario(seed_route(tmp_path, "out.toml", 40.0, table)))
    assert len(run.measurements) == len(run.rows) == 401  # no tick skipped
    during = [m for m in run.measurements if 20.0 <= m.t < 23.0 - 1e-9]
    assert len(during) == 30
    last = run.measurements[199]  # t = 19.9, the last heading before the outage
    assert last.heading_t == pytest.approx(19.9)
    assert all(m.heading_t == last.heading_t and m.heading_rad == last.heading_rad for m in during)
    after = run.measurements[230]
    assert after.t == pytest.approx(23.0) and after.heading_t == after.t
    # the autopilot's heading fall-back acted on it: midships from 2 s after the last heading (19.9 s)
    # to the heading's return, rpm held
    lost = [r for r in run.rows if 21.95 <= r["t_s"] < 23.0 - 1e-9]
    assert len(lost) == 10 and all(r["rudder_order_deg"] == 0.0 for r in lost)
    assert len({r["rpm_order"] for r in lost}) == 1
