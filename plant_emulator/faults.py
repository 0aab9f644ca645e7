"""Faults of the plant's own devices, declared in the scenario's ``[[faults]]`` list: sensors that
freeze, drift or jump, steering gear that jams, loses a pump or runs away, an engine that stops or is
limited. Pure: a `FaultSet` is asked, per plant step, what the sensors report (`readings`) and what
the actuators do with their orders (`actuators`); no I/O, no clock (time is the plant's simulated
time), seeded where it draws random numbers. The emulator process and the in-process loop run the
same `FaultSet` (built by `plant_emulator.scenario_plant`, inside the `SensorSuite` and the
`Simulator`), so a fault acts the same in every mode.

    [[faults]]
    kind = "rudder_stuck"   # a kind below
    start_s = 300.0
    end_s = 360.0           # optional: to the end of the run
    # kind-specific fields

| kind | fields | what the plant does in the window |
|---|---|---|
| `sensor_outage` | `sensor` (gnss, heading, rudder, shaft) | that sensor publishes nothing |
| `heading_frozen` | | the gyro repeats its last heading and rate of turn |
| `heading_bias` | `value` (deg) | heading + value |
| `heading_drift` | `rate_per_s` (deg/s) | heading + rate x time since onset |
| `gnss_frozen` | | the receiver repeats its last fix (position, SOG, COG) |
| `gnss_jump` | `value` (m), `direction_deg` (default 90) | position offset by value towards direction |
| `gnss_noise_burst` | `value` (m, 1 sigma) | extra white noise on the position |
| `rudder_feedback_frozen` | | the rudder angle indicator repeats its last reading |
| `rudder_feedback_bias` | `value` (deg) | rudder angle reading + value |
| `rudder_stuck` | | the rudder stays at its angle at onset, whatever the order |
| `steering_pump_lost` | | the gear's rate is halved (one of two pumps) |
| `rudder_no_response` | | the gear holds the order it had at onset |
| `rudder_runaway` | `direction` (starboard, port; default starboard) | the gear drives to hard-over |
| `engine_shutdown` | | the shaft order is 0: the shaft runs down at its rate |
| `rpm_limited` | `value` (rpm) | the shaft order is at most value |

The wire faults (`can_loss` probability, `can_delay` delay_ms, `can_duplicate` probability default 1,
`can_corrupt` probability, `bus_flood` frames_per_s, `mavlink_loss` probability, `mavlink_delay`
delay_ms) are parsed and validated here and done by `plant_emulator.wire_faults` on what the plant
sends; a `FaultSet` leaves them alone, and the in-process loop refuses them
(`plant_emulator.scenario_plant.faults_of`). The process faults (`kill_plant`, `kill_autopilot`, with
`restart_after_s`) are parsed here and done by the two-process bench (`hil.bench.runner`: SIGKILL at
start_s, the same program started again restart_after_s later); lockstep and the in-process loop
refuse them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from hil.wire.angles import wrap_2pi
from hil.wire.errors import ConfigError

SENSOR_KINDS = {"sensor_outage": {"sensor": str}, "heading_frozen": {}, "heading_bias": {"value": float},
                "heading_drift": {"rate_per_s": float}, "gnss_frozen": {}, "gnss_jump": {"value": float,
                                                                                         "direction_deg": float},
                "gnss_noise_burst": {"value": float}, "rudder_feedback_frozen": {},
                "rudder_feedback_bias": {"value": float}}
GEAR_KINDS = {"rudder_stuck": {}, "steering_pump_lost": {}, "rudder_no_response": {},
              "rudder_runaway": {"direction": str}, "engine_shutdown": {}, "rpm_limited": {"value": float}}
# the wire kinds: done by the plant's side of the wire (`plant_emulator.wire_faults`), wire modes only
WIRE_KINDS = {"can_loss": {"probability": float}, "can_delay": {"delay_ms": float},
              "can_duplicate": {"probability": float}, "can_corrupt": {"probability": float},
              "bus_flood": {"frames_per_s": float}, "mavlink_loss": {"probability": float},
              "mavlink_delay": {"delay_ms": float}}
# the process kinds: done by the two-process bench (`hil.bench.runner`), realtime and accelerated only
PROCESS_KINDS = {"kill_plant": {"restart_after_s": float}, "kill_autopilot": {"restart_after_s": float}}
KINDS = {**SENSOR_KINDS, **GEAR_KINDS, **WIRE_KINDS, **PROCESS_KINDS}
REQUIRED = {"can_loss": ("probability",), "can_delay": ("delay_ms",), "can_corrupt": ("probability",),
            "bus_flood": ("frames_per_s",), "mavlink_loss": ("probability",), "mavlink_delay": ("delay_ms",),
            "sensor_outage": ("sensor",), "heading_bias": ("value",), "heading_drift": ("rate_per_s",),
            "gnss_jump": ("value",), "gnss_noise_burst": ("value",), "rudder_feedback_bias": ("value",),
            "rpm_limited": ("value",), "kill_plant": ("restart_after_s",), "kill_autopilot": ("restart_after_s",)}
SENSORS = ("gnss", "heading", "rudder", "shaft")


@dataclass(frozen=True)
class Fault:
    """One declared fault: its kind, window [start_s, end_s) of simulated time, kind-specific fields."""

    kind: str
    start_s: float
    end_s: float | None = None
    params: dict = field(default_factory=dict)
    index: int = 0  # its place in [[faults]], which seeds its random numbers

    def active(self, t: float) -> bool:
        return self.start_s <= t and (self.end_s is None or t < self.end_s)

    def as_record(self) -> dict:
        """The fault as the run's records list it (faults.csv, metrics.json ``faults``); a process
        fault's window ends restart_after_s after its start (the bench records when it really did)."""
        end = self.end_s
        if self.kind in PROCESS_KINDS:
            end = self.start_s + self.params["restart_after_s"]
        return {"kind": self.kind, "start_s": self.start_s, "end_s": end, **self.params}


def parse_faults(entries, source="scenario") -> tuple[Fault, ...]:
    """The ``[[faults]]`` list, validated: ConfigError naming ``faults[i].field`` for an unknown kind,
    a missing or mistyped field, or a window that ends before it starts."""
    if entries is None:
        return ()
    if not isinstance(entries, (list, tuple)):
        raise ConfigError(source, "faults", "expected an array of tables [[faults]]")
    out = []
    for i, entry in enumerate(entries):
        where = f"faults[{i}]"
        if not isinstance(entry, dict):
            raise ConfigError(source, where, "expected a table")
        kind = entry.get("kind")
        if kind not in KINDS:
            raise ConfigError(source, f"{where}.kind", f"expected one of {', '.join(KINDS)}, got {kind!r}")
        allowed = {"kind", "start_s", "end_s", *KINDS[kind]}
        unknown = sorted(set(entry) - allowed)
        if unknown:
            raise ConfigError(source, f"{where}.{unknown[0]}", f"not a field of {kind} (fields: "
                              f"{', '.join(sorted(allowed - {'kind'})) or 'start_s, end_s'})")
        start = _number(entry.get("start_s"), source, f"{where}.start_s", minimum=0.0)
        end = entry.get("end_s")
        if kind in PROCESS_KINDS and end is not None:
            raise ConfigError(source, f"{where}.end_s", f"not a field of {kind}: its window ends when the "
                              "program is back, restart_after_s after start_s")
        if end is not None:
            end = _number(end, source, f"{where}.end_s", minimum=0.0)
            if not end > start:
                raise ConfigError(source, f"{where}.end_s", f"expected after start_s = {start}, got {end}")
        params = {}
        for name in REQUIRED.get(kind, ()):
            if name not in entry:
                raise ConfigError(source, f"{where}.{name}", f"required for {kind}")
        for name, typ in KINDS[kind].items():
            if name not in entry:
                continue
            value = entry[name]
            if typ is float:
                params[name] = _number(value, source, f"{where}.{name}")
            elif not isinstance(value, str):
                raise ConfigError(source, f"{where}.{name}", f"expected a string, got {value!r}")
            else:
                params[name] = value
        if kind == "sensor_outage" and params["sensor"] not in SENSORS:
            raise ConfigError(source, f"{where}.sensor", f"expected one of {', '.join(SENSORS)}, got {params['sensor']!r}")
        if kind == "rudder_runaway" and params.get("direction", "starboard") not in ("starboard", "port"):
            raise ConfigError(source, f"{where}.direction", f"expected starboard or port, got {params['direction']!r}")
        if kind in ("gnss_noise_burst", "rpm_limited") and params["value"] < 0:
            raise ConfigError(source, f"{where}.value", f"expected >= 0, got {params['value']}")
        if kind in PROCESS_KINDS and not params["restart_after_s"] > 0:
            raise ConfigError(source, f"{where}.restart_after_s", f"expected a positive number of seconds, "
                              f"got {params['restart_after_s']}")
        if kind in WIRE_KINDS:
            from plant_emulator.wire_faults import check_fields

            check_fields(kind, params, where, source)
        out.append(Fault(kind, start, end, params, i))
    return tuple(out)


def _number(value, source, key: str, minimum: float | None = None) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ConfigError(source, key, f"expected a finite number, got {value!r}")
    if minimum is not None and value < minimum:
        raise ConfigError(source, key, f"expected >= {minimum}, got {value}")
    return float(value)


class FaultSet:
    """The faults of one run, applied step by step (module doc). Its memory is what a frozen sensor
    repeats and what the gear held at a fault's onset; `seed` seeds the noise bursts."""

    def __init__(self, faults: tuple[Fault, ...] = (), seed: int = 1):
        self.faults = tuple(faults)
        self.seed = seed
        self._sensor = [f for f in self.faults if f.kind in SENSOR_KINDS]
        self._gear = [f for f in self.faults if f.kind in GEAR_KINDS]
        self._rng = {f.index: np.random.default_rng([seed, 7, f.index]) for f in self.faults
                     if f.kind == "gnss_noise_burst"}
        self._held: dict[int, object] = {}  # fault index -> what it holds (a reading's values, an angle)

    def __bool__(self) -> bool:
        return bool(self.faults)

    # ------------------------------------------------------------------ sensors
    def readings(self, t: float, readings: list) -> list:
        """The readings the sensors publish at `t` with the sensor faults in force applied."""
        if not self._sensor:
            return readings
        out = []
        for reading in readings:
            values = dict(reading.values)
            dropped = False
            for f in self._sensor:
                if not f.active(t):
                    self._held.pop(f.index, None)
                    continue
                if f.kind == "sensor_outage":
                    dropped = dropped or f.params["sensor"] == reading.sensor
                elif reading.sensor == "heading" and f.kind.startswith("heading_"):
                    values = self._heading(f, t, values)
                elif reading.sensor == "gnss" and f.kind.startswith("gnss_"):
                    values = self._gnss(f, values)
                elif reading.sensor == "rudder" and f.kind.startswith("rudder_feedback_"):
                    values = self._frozen(f, values) if f.kind == "rudder_feedback_frozen" else \
                        {**values, "rudder_rad": values["rudder_rad"] + math.radians(f.params["value"])}
            if not dropped:
                out.append(type(reading)(reading.sensor, reading.t, values))
        return out

    def _frozen(self, f: Fault, values: dict) -> dict:
        return dict(self._held.setdefault(f.index, values))

    def _heading(self, f: Fault, t: float, values: dict) -> dict:
        if f.kind == "heading_frozen":
            return self._frozen(f, values)
        offset = (math.radians(f.params["value"]) if f.kind == "heading_bias"
                  else math.radians(f.params["rate_per_s"]) * (t - f.start_s))
        return {**values, "heading_rad": wrap_2pi(values["heading_rad"] + offset)}

    def _gnss(self, f: Fault, values: dict) -> dict:
        if f.kind == "gnss_frozen":
            return self._frozen(f, values)
        if f.kind == "gnss_jump":
            d = math.radians(f.params.get("direction_deg", 90.0))
            return {**values, "north_m": values["north_m"] + f.params["value"] * math.cos(d),
                    "east_m": values["east_m"] + f.params["value"] * math.sin(d)}
        rng, sigma = self._rng[f.index], f.params["value"]
        return {**values, "north_m": values["north_m"] + float(rng.normal(0.0, sigma)),
                "east_m": values["east_m"] + float(rng.normal(0.0, sigma))}

    # ------------------------------------------------------------------ actuators
    def actuators(self, t: float, rudder_order: float, n_order: float, delta: float, rudder_limit: float
                  ) -> tuple[float, float, float]:
        """(rudder order, shaft order rps, rudder rate factor) the gear and engine act on at `t`,
        given the orders received and the rudder angle `delta` now."""
        rate = 1.0
        for f in self._gear:
            if not f.active(t):
                self._held.pop(f.index, None)
                continue
            if f.kind == "rudder_stuck":
                rudder_order = self._held.setdefault(f.index, delta)
            elif f.kind == "rudder_no_response":
                rudder_order = self._held.setdefault(f.index, rudder_order)
            elif f.kind == "rudder_runaway":
                rudder_order = rudder_limit if f.params.get("direction", "starboard") == "starboard" else -rudder_limit
            elif f.kind == "steering_pump_lost":
                rate = 0.5
            elif f.kind == "engine_shutdown":
                n_order = 0.0
            elif f.kind == "rpm_limited":
                n_order = min(n_order, f.params["value"] / 60.0)
        return rudder_order, n_order, rate

    def stuck(self, t: float) -> bool:
        """A jammed rudder: the gear cannot move at all (the simulator holds the angle exactly)."""
        return any(f.kind == "rudder_stuck" and f.active(t) for f in self._gear)
