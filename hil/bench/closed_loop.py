"""The in-process closed loop (`hil run SCENARIO --in-process`): the pure autopilot drives the pure plant
model in one process, as fast as the CPU allows, through exactly the pieces the wire version uses:

    Simulator.state --sensor_truth--> SensorSuite.readings --SensorInputs--> Measurements
        --Autopilot.step--> Setpoints --> Simulator.step(rudder_order_rad, rpm_order / 60)

The plant side is the emulator's (`plant_emulator.scenario_plant`): the same Simulator, the same seeded
`SensorSuite` of the scenario's `[sensors]` table, called once per plant step as the emulator calls
it, so the readings are the samples the emulator would publish (rate grid, latency, noise, outages),
the same wave-frequency motion in a seaway (`waves_of`, `sensor_truth`), and the GNSS fixes are
converted to lat/lon by the same `Geodetic`. `SensorInputs` plays the wire
autopilot's receiving side: it holds the latest reading of each sensor, and at each control tick
(the scenario's control rate) the autopilot steps on what it holds, as the process does: position,
SOG and COG of the last fix with `fix_t` its publish time, heading and rate of turn with `heading_t`
the time of the last heading reading (stale during a heading outage: the tick is not skipped, so the
autopilot's own heading fall-back acts), rudder angle and shaft rpm as last published. Every value
crosses the wire as the default wire carries it (NMEA 2000 sensors, CAN orders): `WireResolution`
rounds it to the resolution of the scenario's CAN profile (`CanProfile.as_received`: 1e-7 deg
position, 1e-4 rad heading, ...), so with the same seed the autopilot sees the wire autopilot's
values and the plant the wire plant's orders (docs/bench.md says what remains different).

One states.csv row (`plant_emulator.scenario_plant.state_row`) is recorded per tick, before the orders
are applied. The run ends when the autopilot reports the last waypoint reached or at the scenario's
duration.
The autopilot's mode machine and the scenario's `[[operator]]` timeline run inside `Autopilot.step`
(as in the autopilot process); when a tick gives no order (standby) the helm steers, as the
emulator's does: the rudder of `plant_emulator.scenario_plant.helm_rudder`, the shaft at the last order.

This bench module imports both programs (the only kind of hil module allowed to).
"""

from __future__ import annotations

import math
import pathlib
import time
from dataclasses import dataclass

import numpy as np

from hil.wire.angles import wrap_2pi
from hil.wire.errors import ConfigError, UserError
from hil.bench.metrics import compute_metrics
from hil.wire.records import write_faults_csv, write_metrics_json, write_states_csv
from hil.wire.scenario import Scenario

from autopilot.alarms import alert_records, frozen_record
from autopilot.config import all_gains, navigation_from_table
from autopilot.core import Autopilot, AutopilotConfig
from autopilot.navigation import Measurements
from autopilot.speed import SpeedOrder


def load_scenario_ship(scenario: Scenario):
    from plant_emulator.scenario_plant import ship_of

    return ship_of(scenario)


def speed_order_from_scenario(scenario: Scenario, ship) -> SpeedOrder:
    """The scenario's speed order, checked against the ship: an RPM above the shaft limit, or a speed
    whose self-propulsion RPM is above it, is a ConfigError naming the [speed] field."""
    from plant_emulator.propulsion import self_propulsion_rps

    rpm_max = ship.n_max * 60.0
    sp = scenario.speed
    if sp.mode == "rpm":
        if sp.rpm > rpm_max:
            raise ConfigError(scenario.path, "speed.rpm", f"expected at most the shaft limit {rpm_max:.1f} rpm of {ship.name}, got {sp.rpm}")
        return SpeedOrder(mode="rpm", rpm=sp.rpm)
    try:
        n = self_propulsion_rps(ship, sp.setpoint_mps)
    except (UserError, ValueError, ArithmeticError) as exc:
        raise ConfigError(scenario.path, "speed.setpoint_mps", f"{ship.name} cannot reach {sp.setpoint_mps} m/s ({exc})") from None
    if not (math.isfinite(n) and n * 60.0 <= rpm_max):
        raise ConfigError(scenario.path, "speed.setpoint_mps",
                          f"{ship.name} cannot reach {sp.setpoint_mps} m/s: it needs {n * 60.0:.1f} rpm, the shaft limit is {rpm_max:.1f} rpm")
    return SpeedOrder(mode="speed", setpoint_mps=sp.setpoint_mps, feedforward_rpm=n * 60.0,
                      kp_rpm_per_mps=sp.kp_rpm_per_mps, ki_rpm_per_m=sp.ki_rpm_per_m)


def autopilot_config_from_scenario(scenario: Scenario, ship=None) -> AutopilotConfig:
    """The AutopilotConfig a scenario implies: route, radii, gains and the autopilot's [navigation]
    (its declared sensor noise, never the plant's [sensors]) from the file; Lpp, rudder limit
    and shaft limit from the ship; the speed order checked against the ship (see above)."""
    ship = ship if ship is not None else load_scenario_ship(scenario)
    gains = all_gains(scenario.gains, scenario.path)
    r = scenario.route
    return AutopilotConfig(
        waypoints_ne_m=r.waypoints_ne_m, origin=scenario.origin, lpp_m=ship.Lpp,
        rudder_limit_rad=ship.rudder_limit, rpm_max=ship.n_max * 60.0, speed=speed_order_from_scenario(scenario, ship),
        controller=scenario.controller, smc=gains["smc"], pid=gains["pid"], ilos=gains["ilos"],
        switch_radius_lpp=r.switch_radius_lpp, los_radius_lpp=r.los_radius_lpp, wheel_over=r.wheel_over,
        turn_radius_m=(r.turn_radius_lpp * ship.Lpp) if r.turn_radius_lpp else None,
        wheel_over_lag_s=r.wheel_over_lag_s, course_change_indication_s=r.course_change_indication_s,
        control_period_s=scenario.control_period_s, sources=bench_sources(scenario.sensors),
        rudder_rate_radps=ship.rudder_rate,
        navigation=navigation_from_table(scenario.navigation, scenario.path), start_mode=scenario.start_mode,
        operator=scenario.operator)


def bench_sources(sensors: dict | None = None):
    """Whom the bench's autopilot believes: each quantity from the plant's device that makes it, at
    its default address (hil.wire.node.PLANT_DEVICES; a field configuration names its own devices,
    docs/field.md): the gyro's heading and rate, the GNSS receiver's position, the steering gear's
    rudder angle, the engine controller's shaft speed; with a magnetic compass in the scenario's
    `sensors` (``[sensors.compass]``), the compass as the heading monitor's second source."""
    from hil.wire.addresses import COMPASS_ADDRESS, ENGINE_ADDRESS, GNSS_ADDRESS, GYRO_ADDRESS, PLANT_ADDRESS

    from autopilot.sources import source_policy_from_table

    table = {"heading": GYRO_ADDRESS, "position": GNSS_ADDRESS, "rudder": PLANT_ADDRESS, "engine": ENGINE_ADDRESS}
    if "compass" in (sensors or {}):
        table["heading_secondary"] = COMPASS_ADDRESS
    return source_policy_from_table(table)


class WireResolution:
    """What the default wire does to a value: `semantic` (a `hil.wire.codecs.can` semantic signal)
    rounded as the scenario's CAN profile carries it; a value the profile does not carry passes
    unchanged (over the wire it goes by MAVLink, as shaft speed by RAW_RPM). `limits` (semantic ->
    magnitude) are the sender's encoding limits: the autopilot encodes its rudder order within the
    rudder limit, so a hard-over order arrives one code inside it (34.996 deg for 35 deg), not
    rounded past it (35.002 deg, which the gear would clamp to 35). The received value depends on the
    value alone, so each semantic's last answer is kept and given again for an equal value (a rudder
    order held by the weather dead band, a steady shaft: a tenth to nine tenths of the calls)."""

    def __init__(self, profile, limits: dict | None = None):
        self.profile = profile
        self.carried = frozenset(profile.signal_maps)
        self.limits = dict(limits or {})
        self._last: dict = {}  # semantic -> (value, as received)

    def __call__(self, semantic: str, value):
        if value is None or semantic not in self.carried:
            return value
        last = self._last.get(semantic)
        if last is not None and last[0] == value:
            return last[1]
        received = self.profile.as_received(semantic, value, self.limits.get(semantic))
        self._last[semantic] = (value, received)
        return received


class SensorInputs:
    """The autopilot's view of the sensors in process: the latest published reading of each, held
    until the next, as the wire autopilot holds the last value it decoded (see module doc).

    `update(readings)` takes a plant step's `plant_emulator.sensors.Reading`s; `measurements(t)` is the
    control tick's `Measurements` (None until a GNSS fix and a heading have come in, when the
    process has nothing to steer on either). `geodetic` converts the fix's local position to lat/lon
    (the plant's `Geodetic`, as the emulator does before encoding); `wire` (a `WireResolution`,
    default none) rounds each value as the wire carries it.
    """

    def __init__(self, geodetic, wire=None):
        self.geodetic = geodetic
        self.wire = wire if wire is not None else (lambda _semantic, value: value)
        self.fix = None       # (t, lat_deg, lon_deg, sog_mps, cog_rad)
        self.heading = None   # (t, heading_rad, yaw_rate_radps)
        self.rudder_rad = None
        self.rpm = None
        self.compass = None   # (t, true heading_rad): the magnetic compass made true, as the autopilot does
        self.rudder_t = self.rpm_t = None  # when the rudder angle and the shaft speed were published

    def update(self, readings) -> None:
        wire = self.wire
        for reading in readings:
            v = reading.values
            if reading.sensor == "gnss":
                lat, lon = self.geodetic(v["north_m"], v["east_m"])
                self.fix = (reading.t, wire("lat", lat), wire("lon", lon), wire("sog", v["sog_mps"]),
                            wire("cog", v["cog_rad"]))
            elif reading.sensor == "heading":
                self.heading = (reading.t, wire("heading", v["heading_rad"]), wire("yaw_rate", v["yaw_rate_radps"]))
            elif reading.sensor == "rudder":
                self.rudder_rad, self.rudder_t = wire("rudder_position", v["rudder_rad"]), reading.t
            elif reading.sensor == "shaft":
                self.rpm, self.rpm_t = wire("rpm", v["rpm"]), reading.t
            elif reading.sensor == "compass":
                self.compass = (reading.t, wrap_2pi(wire("heading", v["heading_rad"]) + v["deviation_rad"]
                                                    + v["variation_rad"]))

    def measurements(self, t: float) -> Measurements | None:
        if self.fix is None or self.heading is None:
            return None
        fix_t, lat, lon, sog, cog = self.fix
        heading_t, psi, rate = self.heading
        second_t, second = self.compass if self.compass is not None else (None, None)
        # every field given: built as the autopilot builds its tick records (`frozen_record`)
        return frozen_record(Measurements, dict(
            t=t, lat_deg=lat, lon_deg=lon, heading_rad=psi, yaw_rate_radps=rate, sog_mps=sog, cog_rad=cog,
            rudder_rad=self.rudder_rad, rpm=self.rpm, fix_t=fix_t, heading_t=heading_t,
            heading_secondary_rad=second, heading_secondary_t=second_t, rudder_t=self.rudder_t, rpm_t=self.rpm_t))


@dataclass
class RunResult:
    scenario: Scenario
    config: AutopilotConfig
    rows: list
    metrics: dict
    wall_time_s: float
    measurements: list   # the Measurements of every tick the autopilot stepped on, in order
    mode_events: tuple = ()  # autopilot.modes.ModeEvent of the run, in order
    alerts: tuple = ()  # autopilot.alarms.AlertEvent of the run (state changes and repeats), in order


def run_metrics(rows, scenario: Scenario, config: AutopilotConfig, ship_name: str,
                rudder_rate_radps: float | None = None) -> dict:
    setpoint = config.speed.setpoint_mps if config.speed.mode == "speed" else None
    metrics = compute_metrics(rows, config.waypoints_ne_m, config.lpp_m, config.switch_radius_lpp * config.lpp_m,
                              speed_setpoint_mps=setpoint,
                              rudder_rate_degps=math.degrees(rudder_rate_radps) if rudder_rate_radps else None)
    out = {"scenario": scenario.name, "controller": config.controller, "ship": ship_name, "lpp_m": config.lpp_m,
           **metrics}
    if scenario.faults:
        from plant_emulator.faults import parse_faults

        out["faults"] = [f.as_record() for f in parse_faults(scenario.faults, scenario.path)]
    return out


def run_in_process(scenario: Scenario) -> RunResult:
    from hil.bench.runner import can_profile_of, wire_config
    from hil.wire.codecs.can import CanProfile
    from plant_emulator.scenario_plant import (Geodetic, faults_of, helm_rudder, sensor_suite_of, sensor_truth,
                                              simulator_of, state_row, waves_of)

    ship = load_scenario_ship(scenario)
    config = autopilot_config_from_scenario(scenario, ship)
    # the rudder order within the rudder limit, as the autopilot process encodes it (autopilot.service)
    wire = WireResolution(CanProfile.load(can_profile_of(scenario, wire_config(scenario.wire, scenario.path))),
                          limits={"rudder_order": config.rudder_limit_rad})
    faults = faults_of(scenario)  # [[faults]]: one set, in the gear and the sensors, as in the emulator
    sim = simulator_of(scenario, ship, faults=faults)
    waves = waves_of(scenario, ship)  # the wave-frequency motion the sensors see in a seaway (None: calm)
    sensors = sensor_suite_of(scenario, faults=faults)  # no clock mode: a heading outage is allowed in process
    geodetic = Geodetic(scenario.origin)
    inputs = SensorInputs(geodetic, wire)
    autopilot = Autopilot(config)
    steps_per_tick = max(1, round(scenario.control_period_s / scenario.dt_s))
    st = sim.state
    # until the autopilot's first answer the orders hold what the ship does at the start, as the
    # plant-emulator's do; XTE and waypoint as the plant records them before any report
    rudder_order, rpm_order, xte_m, wp_index = st.delta, st.n * 60.0, 0.0, 1
    rows, measurements, events, alerts = [], [], [], []
    step = 0
    wall0 = time.perf_counter()
    while True:
        state = sim.state
        inputs.update(sensors.readings(step, state.t, sensor_truth(state, waves)))
        if step % steps_per_tick == 0:
            meas = inputs.measurements(state.t)
            reached = False
            if meas is not None:
                sp = autopilot.step(meas)
                measurements.append(meas)
                events.extend(sp.mode_events)
                alerts.extend(sp.alerts)
                if sp.orders:  # the orders as the plant receives them (127245 angle order, TSC1)
                    rudder_order = wire("rudder_order", sp.rudder_order_rad)
                    rpm_order = wire("rpm_order", sp.rpm_order)
                else:  # no order (standby): the helm holds the rudder, the engine as it was
                    rudder_order = helm_rudder(scenario, state.t)
                # the XTE as the plant records it: NAV_CONTROLLER_OUTPUT's float32
                xte_m, wp_index, reached = float(np.float32(sp.xte_m)), sp.wp_index, sp.reached
            rows.append(state_row(state, geodetic(state.north, state.east), rudder_order, rpm_order, xte_m, wp_index,
                                  waves))
            if reached or state.t >= scenario.duration_s - 1e-9:
                break
        sim.step(rudder_order, rpm_order / 60.0)
        step += 1
    wall = time.perf_counter() - wall0
    metrics = run_metrics(rows, scenario, config, ship.name, ship.rudder_rate)
    metrics["alerts"] = alert_records(alerts)
    return RunResult(scenario, config, rows, metrics, wall, measurements, tuple(events), tuple(alerts))


def run_in_process_to_dir(scenario: Scenario, out_dir) -> dict:
    """Run, write out_dir/states.csv and out_dir/metrics.json, return the metrics."""
    result = run_in_process(scenario)
    out = pathlib.Path(out_dir)
    write_states_csv(out / "states.csv", result.rows)
    write_metrics_json(out / "metrics.json", result.metrics)
    write_faults_csv(out / "faults.csv", result.metrics.get("faults") or [])
    return result.metrics


COMPARISON_SCENARIOS = ("scenarios/seed_route.toml", "scenarios/seed_route_current.toml", "scenarios/kvlcc2_route.toml")


def comparison_table(paths=COMPARISON_SCENARIOS, controllers=("smc", "pid", "ilos")) -> str:
    """The Markdown table of docs/control.md: every scenario x controller, in process."""
    from hil.wire.scenario import load_scenario

    head = ("| scenario | controller | reached | all circles | max turn overshoot m | max abs XTE after turn m "
            "| RMS XTE settled m | max abs XTE settled per leg m | mean XTE settled per leg m "
            "| rudder reversals /min | max speed error settled m/s | rudder travel deg | duration s |")
    lines = [head, "|" + "---|" * 13]
    for path in paths:
        base = load_scenario(path)
        for kind in controllers:
            m = run_in_process(base.with_controller(kind)).metrics
            settled_max = ", ".join(f"{leg['max_abs_xte_settled_m']:.2f}" for leg in m["legs"])
            settled_mean = ", ".join(f"{leg['mean_xte_settled_m']:+.1f}" for leg in m["legs"])
            lines.append(f"| {m['scenario']} | {kind} | {m['reached']} | {m['entered_all_circles']} "
                         f"| {m['max_turn_overshoot_m']:.1f} | {m['max_abs_xte_after_turn_m']:.1f} "
                         f"| {m['rms_xte_settled_m']:.2f} | {settled_max} | {settled_mean} "
                         f"| {m['rudder_reversals_per_min']:.2f} | {m['max_abs_speed_error_settled_mps']:.2f} "
                         f"| {m['total_rudder_travel_deg']:.0f} | {m['duration_s']:.0f} |")
    return "\n".join(lines)


if __name__ == "__main__":  # python -m hil.bench.closed_loop: the comparison table of docs/control.md
    import sys

    print(comparison_table(sys.argv[1:] or COMPARISON_SCENARIOS))
