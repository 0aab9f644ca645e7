"""Scenario to plant: everything a scenario file says about the ship's world, built once for both
ways of running it, the plant-emulator process (`plant_emulator.emulator`) and the bench's in-process
loop (`hil.bench.closed_loop`):

- `ship_of(scenario)`: the scenario's ship;
- `environment_of(scenario)`: current and wind (`plant_emulator.environment.Environment`);
- `initial_state_of(scenario, ship)`: the start state, the shaft at `[initial] rps`, else at the speed
  order's rpm (the rpm order, or the self-propulsion rps of the speed setpoint);
- `simulator_of(scenario, ship)`: the plant `Simulator` (ship, environment, dt, start state);
- `sensor_suite_of(scenario, mode)`: the seeded `SensorSuite` of the `[sensors]` table;
- `faults_of(scenario)`: the `plant_emulator.faults.FaultSet` of `[[faults]]`, one per run, shared by
  its simulator (gear and engine faults) and its sensor suite (sensor faults);
- `waves_of(scenario, ship)`: the seeded `plant_emulator.waves.WaveField` of `[environment.waves]`,
  None in calm water;
- `sensor_truth(state, waves)`: the true values the sensors see at a plant state (`Truth`), the one
  place that says what a sensor measures of the ship's motion: the low-frequency state plus, in a
  seaway, the wave-frequency motion (output superposition, docs/model.md "Waves");
- `Geodetic(origin)`: the local -> geodetic conversion of the GNSS fixes and the recorded positions
  (lat/lon of a local position, warm-started from the last one);
- `helm_rudder(scenario, t)`: the rudder the helm holds at `t` while the autopilot gives no order
  (standby): the scenario's `[[helm]]` timeline, midships without one;
- `state_row(...)`: one states.csv row (`hil.wire.records.STATE_COLUMNS`).

Pure: no I/O beyond loading the ship file, no clock, no sockets; it imports no `autopilot` module.
"""

from __future__ import annotations

import math

from hil.wire.angles import wrap_2pi
from hil.wire.geodesy import GeoOrigin, to_geodetic
from hil.wire.scenario import Scenario

from plant_emulator.environment import Environment
from plant_emulator.faults import PROCESS_KINDS, WIRE_KINDS, FaultSet, parse_faults
from plant_emulator.model import PlantState
from plant_emulator.propulsion import self_propulsion_rps
from plant_emulator.sensors import SensorSuite, Truth, sensor_config
from plant_emulator.ships import Ship, load_ship
from plant_emulator.simulator import Simulator
from plant_emulator.waves import WaveField, WaveMotion, wave_field


def helm_rudder(scenario: Scenario, t: float) -> float:
    """The helm's rudder order (rad) at simulated time `t`: the last `[[helm]]` entry at or before it,
    midships before the first and without any."""
    rudder_deg = 0.0
    for t_s, deg in scenario.helm:
        if t_s > t + 1e-9:
            break
        rudder_deg = deg
    return math.radians(rudder_deg)


def ship_of(scenario: Scenario) -> Ship:
    return load_ship(scenario.ship)


def environment_of(scenario: Scenario) -> Environment:
    e = scenario.environment
    return Environment(current_speed=e.current_speed_mps, current_set=math.radians(e.current_set_deg),
                       wind_speed=e.wind_speed_mps, wind_from=math.radians(e.wind_from_deg))


def initial_state_of(scenario: Scenario, ship: Ship) -> PlantState:
    """The scenario's start state at t = 0; the shaft at `[initial] rps`, else at the speed order's
    rpm (`[speed] rpm`, or the self-propulsion rps of `[speed] setpoint_mps`, which is also the
    autopilot's feed-forward), so the ship starts in equilibrium with the first order."""
    init, sp = scenario.initial, scenario.speed
    if init.rps is not None:
        rps0 = init.rps
    elif sp.mode == "rpm":
        rps0 = sp.rpm / 60.0
    else:
        # through rpm, as the autopilot's feed-forward order is, so the start equals that order to the bit
        rps0 = (self_propulsion_rps(ship, sp.setpoint_mps) * 60.0) / 60.0
    return PlantState(t=0.0, north=init.north_m, east=init.east_m, psi=math.radians(init.heading_deg),
                      u=init.u_mps, v=init.v_mps, r=math.radians(init.r_degps), delta=math.radians(init.rudder_deg),
                      n=rps0)


def faults_of(scenario: Scenario, mode: str | None = None) -> FaultSet:
    """The scenario's `[[faults]]`, validated (ConfigError naming ``faults[i].field``), seeded from
    `[sensors] seed`. `mode` None is the in-process loop, which refuses the wire kinds (it has no
    wire). In lockstep a heading outage is refused, as in `[sensors]`: the heading is the tick marker.
    The process kinds (`kill_plant`, `kill_autopilot`) are refused but in realtime and accelerated."""
    faults = parse_faults(scenario.faults, scenario.path)
    for f in faults:
        if f.kind in PROCESS_KINDS and mode not in ("realtime", "accelerated"):
            from hil.wire.errors import ConfigError

            raise ConfigError(scenario.path, f"faults[{f.index}].kind",
                              f"{f.kind!r} kills a program of the two-process bench, which runs on a clock: "
                              + ("lockstep would wait for the killed program's answer at every tick"
                                 if mode == "lockstep" else "the in-process loop has no process to kill")
                              + "; run it realtime or accelerated")
    if mode is None:
        for f in faults:
            if f.kind in WIRE_KINDS:
                from hil.wire.errors import ConfigError

                raise ConfigError(scenario.path, f"faults[{f.index}].kind",
                                  f"{f.kind!r} acts on the wire; the in-process loop has none: run it lockstep, "
                                  "realtime or accelerated")
    if mode == "lockstep":
        for f in faults:
            if f.kind == "sensor_outage" and f.params["sensor"] == "heading":
                from hil.wire.errors import ConfigError

                raise ConfigError(scenario.path, f"faults[{f.index}].sensor",
                                  "a heading outage cannot run in lockstep: the heading reading is the tick marker the "
                                  "autopilot answers; use realtime, accelerated or --in-process")
    seed = scenario.sensors.get("seed", 1) if isinstance(scenario.sensors, dict) else 1
    return FaultSet(faults, seed=int(seed) if isinstance(seed, int) else 1)


def simulator_of(scenario: Scenario, ship: Ship | None = None, faults: FaultSet | None = None) -> Simulator:
    """The plant of a scenario: its ship, environment and step dt, at its start state, with the
    gear and engine faults of `faults`."""
    ship = ship if ship is not None else ship_of(scenario)
    return Simulator(ship, env=environment_of(scenario), dt=scenario.dt_s, state=initial_state_of(scenario, ship),
                     faults=faults)


def sensor_suite_of(scenario: Scenario, mode: str | None = None, faults: FaultSet | None = None) -> SensorSuite:
    """The scenario's `[sensors]` as a seeded `SensorSuite`, validated for the clock `mode` of the run
    (lockstep refuses a heading outage; None, the in-process loop, allows it), publishing through the
    sensor faults of `faults`."""
    return SensorSuite(sensor_config(scenario.sensors, scenario.dt_s, scenario.control_period_s, scenario.path,
                                     mode=mode), faults=faults)


def waves_of(scenario: Scenario, ship: Ship) -> WaveField | None:
    """The scenario's sea for its ship (None: calm, no [environment.waves] or Hs 0)."""
    w = scenario.environment.waves
    if w is None:
        return None
    return wave_field(w.hs_m, w.tp_s, w.from_deg, w.spectrum, w.gamma, w.seed, ship)


def wave_motion(state: PlantState, waves: WaveField | None) -> WaveMotion | None:
    """The wave-frequency motion at a plant state (None in calm water); computed once per state,
    however many callers ask (the sensors each step, the states.csv row each tick)."""
    if waves is None:
        return None
    key = (state.t, state.north, state.east, state.psi)
    if waves.last is not None and waves.last[0] == key:
        return waves.last[1]
    motion = waves.motion(state.t, state.north, state.east, state.psi, state.vn, state.ve)
    waves.last = (key, motion)
    return motion


def sensor_truth(state: PlantState, waves: WaveField | None = None) -> Truth:
    """What the sensors see of the plant state: position, heading, rate of turn, velocity over
    ground, rudder angle and shaft speed, before their noise, latency and rate; in a seaway the
    low-frequency state plus the wave-frequency motion."""
    w = wave_motion(state, waves)
    if w is None:
        return Truth(state.north, state.east, state.psi, state.r, state.vn, state.ve, state.delta, state.n * 60.0)
    return Truth(state.north + w.north_m, state.east + w.east_m, wrap_2pi(state.psi + w.heading_rad),
                 state.r + w.yaw_rate_radps, state.vn + w.vn_mps, state.ve + w.ve_mps, state.delta, state.n * 60.0)


class Geodetic:
    """lat/lon of local positions about `origin`: the last one answered again at once, and the Newton
    solve started from it (a ship moves a metre a tick: two steps instead of four or five). One per
    run, called in the order of the run, so both ways of running convert to the same bits."""

    def __init__(self, origin: GeoOrigin):
        self.origin = origin
        self._last = None  # ((north, east), (lat, lon))

    def __call__(self, north: float, east: float) -> tuple[float, float]:
        key = (north, east)
        last = self._last
        if last is not None and last[0] == key:
            return last[1]
        latlon = to_geodetic(north, east, self.origin, last[1] if last is not None else None)
        self._last = (key, latlon)
        return latlon


def state_row(state: PlantState, latlon: tuple[float, float], rudder_order_rad: float, rpm_order: float,
              xte_m: float, wp_index: int, waves: WaveField | None = None) -> dict:
    """One states.csv row: the true (low-frequency) state (`latlon`: its geodetic position), the orders
    in force, the XTE and active waypoint the autopilot reported, and the wave-frequency heading and
    sway on top of it (0 in calm water)."""
    w = wave_motion(state, waves)
    return {"wave_heading_deg": math.degrees(w.heading_rad) if w else 0.0, "wave_sway_m": w.sway_m if w else 0.0,
            "t_s": state.t, "north_m": state.north, "east_m": state.east, "lat_deg": latlon[0],
            "lon_deg": latlon[1], "heading_deg": math.degrees(wrap_2pi(state.psi)), "u_mps": state.u,
            "v_mps": state.v, "r_degps": math.degrees(state.r), "rudder_deg": math.degrees(state.delta),
            "rudder_order_deg": math.degrees(rudder_order_rad), "rpm": state.n * 60.0,
            "rpm_order": rpm_order, "xte_m": xte_m, "wp_index": wp_index}
