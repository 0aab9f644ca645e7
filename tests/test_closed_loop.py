"""Closed loop in one process on the shipped scenarios, against the issue's bounds:

- seed route, calm, SMC: reaches WP4 through every switching circle; turn overshoot and largest |XTE|
  after any turn below 0.5 Lpp; RMS XTE on settled legs below 5 m; < 2 rudder reversals per minute;
- seed route with the 0.5 m/s current: the largest |XTE| over every leg's settled samples (settling:
  docs/metrics.md) for SMC and ILOS against the issue's 2 m, and LOS + PID's settled mean offset over
  10 m on every leg;
- the speed loop holds SOG within 0.2 m/s of the setpoint on settled legs.
"""

import json
import math
import pathlib

import pytest

from hil.cli import main as hil_main
from autopilot.navigation import Measurements
from hil.bench.closed_loop import SensorInputs, run_in_process
from hil.wire.geodesy import GeoOrigin, to_local
from hil.wire.records import STATE_COLUMNS, read_states_csv
from hil.wire.scenario import load_scenario

ROOT = pathlib.Path(__file__).resolve().parents[1]
SEED = ROOT / "scenarios" / "seed_route.toml"
CURRENT = ROOT / "scenarios" / "seed_route_current.toml"
LPP = 172.0


@pytest.fixture(scope="module")
def calm_smc(tmp_path_factory):
    out = tmp_path_factory.mktemp("seed")
    rc = hil_main(["run", str(SEED), "--in-process", "--controller", "smc", "--out", str(out), "--json"])
    assert rc == 0
    return out


@pytest.fixture(scope="module")
def current_runs():
    scenario = load_scenario(CURRENT)
    return {kind: run_in_process(scenario.with_controller(kind)).metrics for kind in ("smc", "pid", "ilos")}


def test_measurements_are_what_the_sensors_see():
    """Ideal sensors (no [sensors] table): the tick's Measurements are the plant's true values."""
    from plant_emulator.model import PlantState
    from plant_emulator.scenario_plant import Geodetic, sensor_truth
    from plant_emulator.sensors import SensorSuite, sensor_config

    origin = GeoOrigin(38.8, 122.0)
    st = PlantState(t=3.0, north=1200.0, east=-300.0, psi=0.5, u=7.0, v=0.2, r=0.01, delta=0.1, n=1.5,
                    current_north=0.3, current_east=0.0)
    inputs = SensorInputs(Geodetic(origin))
    assert inputs.measurements(3.0) is None  # nothing published yet: nothing to steer on
    inputs.update(SensorSuite(sensor_config(None, 0.1, 0.1)).readings(30, st.t, sensor_truth(st)))
    m = inputs.measurements(3.0)
    assert to_local(m.lat_deg, m.lon_deg, origin) == pytest.approx((1200.0, -300.0), abs=1e-6)
    assert m.heading_rad == 0.5 and m.yaw_rate_radps == 0.01 and m.rudder_rad == 0.1
    assert m.rpm == pytest.approx(90.0)
    assert m.sog_mps == pytest.approx(st.sog) and m.cog_rad == pytest.approx(st.cog)
    assert m.fix_t == 3.0 and m.heading_t == 3.0
    # built with every field written at once (autopilot.core.frozen_record): the dataclass __init__'s twin
    import dataclasses

    names = {f.name for f in dataclasses.fields(Measurements)}
    assert set(vars(m)) == names and Measurements(**{n: getattr(m, n) for n in names}) == m


def test_cli_writes_states_and_metrics(calm_smc):
    rows = read_states_csv(calm_smc / "states.csv")
    header = (calm_smc / "states.csv").read_text().splitlines()[0]
    assert header == ",".join(STATE_COLUMNS)
    assert rows[1]["t_s"] - rows[0]["t_s"] == pytest.approx(0.1)  # one row per 10 Hz tick
    origin = GeoOrigin(38.80, 122.00)
    for r in rows[:: len(rows) // 5]:
        assert to_local(r["lat_deg"], r["lon_deg"], origin) == pytest.approx((r["north_m"], r["east_m"]), abs=1e-3)
    metrics = json.loads((calm_smc / "metrics.json").read_text())
    assert metrics["controller"] == "smc" and metrics["scenario"] == "seed_route"
    assert [leg["leg"] for leg in metrics["legs"]] == [1, 2, 3, 4]


def test_seed_route_calm_smc_bounds(calm_smc):
    m = json.loads((calm_smc / "metrics.json").read_text())
    assert m["reached"] and m["entered_all_circles"]
    assert all(c <= LPP for c in m["closest_approach_m"][1:])
    assert m["max_turn_overshoot_m"] < 0.5 * LPP
    assert m["max_abs_xte_after_turn_m"] < 0.5 * LPP
    assert m["rms_xte_settled_m"] < 5.0
    assert m["rudder_reversals_per_min"] < 2.0
    assert m["settled_time_s"] > 600.0  # the settled figures cover more than half the run
    # the speed loop has recovered the speed lost in the turns by the time the track has settled
    assert m["max_abs_speed_error_settled_mps"] < 0.2


def _settled_max(metrics):
    """Largest |XTE| over each leg's settled samples; every leg must have settled (NaN fails)."""
    legs = metrics["legs"]
    assert all(leg["settled_from_s"] is not None for leg in legs), "a leg never settled"
    return [leg["max_abs_xte_settled_m"] for leg in legs]


@pytest.mark.slow
def test_current_pid_keeps_a_steady_offset(current_runs):
    pid = current_runs["pid"]
    assert pid["reached"]
    # LOS + PID: the heading loop settles on the LOS heading, so the crab angle the current needs
    # comes from a cross-track offset (about Delta tan(crab) = 516 m x 0.04-0.07): over 10 m on every leg
    assert min(leg["mean_xte_settled_m"] for leg in pid["legs"]) > 10.0
    assert pid["settled_time_s"] > 500.0


@pytest.mark.slow
def test_current_smc_holds_settled_xte_below_2_m_on_every_leg(current_runs):
    """The issue's bound: max |XTE| over each leg's settled samples < 2 m (measured 0.98, 1.62, 1.53,
    1.99 m: leg 4 has little margin, see docs/control.md), against PID's settled mean offset."""
    smc, pid = current_runs["smc"], current_runs["pid"]
    assert smc["reached"] and smc["entered_all_circles"]
    smc_max = _settled_max(smc)
    assert max(smc_max) < 2.0, smc_max
    pid_mean = [abs(leg["mean_xte_settled_m"]) for leg in pid["legs"]]
    assert all(s < 0.2 * p for s, p in zip(smc_max, pid_mean))
    assert smc["settled_time_s"] > 500.0


@pytest.mark.slow
def test_current_ilos_removes_the_offset_to_a_few_metres(current_runs):
    ilos, pid = current_runs["ilos"], current_runs["pid"]
    assert ilos["reached"] and ilos["entered_all_circles"]
    ilos_max = _settled_max(ilos)
    pid_mean = [abs(leg["mean_xte_settled_m"]) for leg in pid["legs"]]
    assert max(ilos_max) < 3.0  # measured 0.60, 1.19, 0.96, 0.78 m (docs/control.md)
    assert all(s < 0.2 * p for s, p in zip(ilos_max, pid_mean))
    assert ilos["settled_time_s"] > 500.0


@pytest.mark.slow
def test_current_ilos_settled_xte_below_2_m(current_runs):
    """The issue's bound for ILOS + PID: max |XTE| over each leg's settled samples < 2 m (measured
    0.60, 1.19, 0.96, 0.78 m with the turn-rate bound, docs/control.md)."""
    assert max(_settled_max(current_runs["ilos"])) < 2.0


@pytest.mark.slow
def test_current_speed_loop_holds_the_setpoint_on_settled_legs(current_runs):
    for kind, m in current_runs.items():
        assert m["speed_setpoint_mps"] == pytest.approx(7.2)
        assert m["max_abs_speed_error_settled_mps"] < 0.2, kind


@pytest.mark.slow
def test_kvlcc2_route_smc_with_its_shipped_gains():
    m = run_in_process(load_scenario(ROOT / "scenarios" / "kvlcc2_route.toml")).metrics
    lpp = 320.0
    assert m["ship"] == "kvlcc2" and m["reached"] and m["entered_all_circles"]
    assert m["max_turn_overshoot_m"] < 0.5 * lpp
    assert m["max_abs_xte_after_turn_m"] < 0.5 * lpp
    assert m["rms_xte_settled_m"] < 0.05 * lpp
    assert max(abs(leg["steady_xte_m"]) for leg in m["legs"]) < 2.0
    assert m["rudder_reversals_per_min"] < 2.0
    assert m["max_abs_speed_error_settled_mps"] < 0.2


@pytest.mark.slow
def test_calm_bounds_hold_with_position_and_heading_only(monkeypatch):
    """No SOG/COG and no rate of turn: the navigation input estimates them from successive fixes and
    headings, and the calm SMC bounds still hold. Exact position and heading (the wire's resolution
    left out): differentiated, the 127250 heading's 1e-4 rad steps make a rate of turn noisy enough
    to dither the rudder (about 10 reversals a minute), which the estimator does not filter out."""
    import dataclasses

    import hil.bench.closed_loop as closed_loop

    monkeypatch.setattr(closed_loop.WireResolution, "__call__", lambda self, semantic, value: value)

    full = closed_loop.SensorInputs.measurements

    def position_and_heading_only(self, t):
        return dataclasses.replace(full(self, t), sog_mps=None, cog_rad=None, yaw_rate_radps=None)

    monkeypatch.setattr(closed_loop.SensorInputs, "measurements", position_and_heading_only)
    m = closed_loop.run_in_process(load_scenario(SEED)).metrics
    assert m["reached"] and m["entered_all_circles"]
    assert m["max_turn_overshoot_m"] < 0.5 * LPP
    assert m["rms_xte_settled_m"] < 5.0
    assert m["rudder_reversals_per_min"] < 2.0


def test_wire_resolution_kept_answers_are_the_profiles_own():
    # WireResolution gives its last answer again for an equal value: every answer must be the
    # profile's as_received of that value, to the bit, through repeats, signed zeros and the limit
    from hil.bench.closed_loop import WireResolution
    from hil.wire.codecs.can import CanProfile

    profile = CanProfile.load("default")
    limit = math.radians(35.0)
    wire = WireResolution(profile, limits={"rudder_order": limit})
    values = [0.3, 0.3, -0.0, 0.0, 0.0, limit, limit, -limit, 1.2 * limit, 1.2 * limit, 0.30001, 0.3, 7, 7.0]
    for semantic in ("rudder_order", "rudder_position", "heading", "rpm", "yaw_rate"):
        for v in values:
            expected = profile.as_received(semantic, v, limit if semantic == "rudder_order" else None)
            assert repr(wire(semantic, v)) == repr(expected), (semantic, v)
    assert wire("rudder_order", None) is None and wire("not_carried", 1.5) == 1.5
