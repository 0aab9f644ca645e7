"""The plant's sensors as pure objects: which readings are published at which simulated instant, with
what noise and what latency. No I/O and no clock: time is the plant's step index.

Four sensors, and an optional fifth, configured by the scenario's optional `[sensors]` table:

| sensor | reading | on the wire (see docs/protocol.md) | noise keys (1 sigma) |
|---|---|---|---|
| `gnss` | lat/lon, SOG, COG, ground velocity | HIL_GPS; 129025 + 129026 | `position_noise_m`, `sog_noise_mps`, `cog_noise_deg` |
| `heading` | heading, yaw rate | HIL_STATE_QUATERNION; 127250 + 127251 | `heading_noise_deg`, `yaw_rate_noise_degps` |
| `rudder` | rudder angle | 127245 position | `rudder_noise_deg` |
| `shaft` | shaft speed | RAW_RPM; EEC1 (127488 where the CAN profile maps it) | `rpm_noise` |
| `compass` (only when its table is given) | magnetic heading, with its deviation and variation | 127250 with Reference magnetic, from the compass device | `heading_noise_deg` |

The magnetic compass is the second heading source of a track pilot (the heading monitor compares
it with the gyro). It reads the true heading less the local magnetic variation `variation_deg`
(positive east) and less its own deviation `deviation_deg` (positive east: a compass needle pulled
east reads low), plus its noise; it sends both figures beside the reading, so that a receiver gets
the true heading back as reading + deviation + variation. Its rate is free (default the control
rate); the sensor faults of the gyro (`heading_*`) leave it alone, which is what the heading monitor
is for. Example: ``compass = { variation_deg = -3.5, deviation_deg = 1.0, heading_noise_deg = 0.5 }``.

Each sensor table takes `rate_hz` (default: the control rate), `latency_s` (default 0), its noise
keys (default 0) and `outages` (default none), the fault a HIL test injects most: a list of
`[start_s, end_s]` windows of simulated time in which the sensor publishes nothing (a receiver that
loses its fix, a gyro whose bus drops); it samples on meanwhile, so the noise after an outage is the
same as without it; `[sensors] seed` (default 1) seeds the noise, one independent generator per sensor so
a run is reproducible whatever the order of calls. Example::

    [sensors]
    seed = 7
    gnss = { rate_hz = 5, latency_s = 0.1, position_noise_m = 1.5, outages = [[300.0, 330.0]] }  # 30 s without a fix
    heading = { heading_noise_deg = 0.1 }

Presets (`[sensors] preset = "ideal" | "typical" | "poor"`, default "ideal"): a preset fills each
sensor's fields, and any field given in the file overrides the preset's value of that field alone
(`gnss = { latency_s = 0.5 }` with `preset = "typical"` keeps the preset's 1 Hz and 1.5 m). The figures
and their sources are in docs/model.md ("Sensor presets"); `PRESETS` holds them.

Two slow error processes, beyond white noise, each seeded with its own generator:

- GNSS multipath jumps (`multipath_rate_per_h`, `multipath_jump_m`, `multipath_duration_s`): jump
  events arrive as a Poisson process of the given rate; each shifts the reported position by
  `multipath_jump_m` in a random horizontal direction for `multipath_duration_s`, then the fix is
  clean again (a reflected signal tracked for a while, then lost);
- heading drift (`drift_deg`, `drift_tau_s`): a bias that is a first-order Gauss-Markov process of
  stationary standard deviation `drift_deg` and correlation time `drift_tau_s` (the slow wander of a
  gyro's settle point), drawn from its stationary law at the first sample.

Rules, checked with a `ConfigError` naming the field: every period (1 / rate_hz) and latency is a
whole number of plant steps; the heading sensor's rate is the control rate (the default),
because the autopilot's control tick is slaved to the heading sensor (gyro-synchronous control, and
the lockstep tick marker). Readings are published on their rate grid (step % every == 0), stamped
with the publish time; latency is the age of the value when published (a pipeline delay): the value
published at step p was sampled at step p - latency / dt.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field

import numpy as np

from hil.wire.angles import wrap_2pi
from hil.wire.errors import ConfigError
from hil.wire.schema import Table, is_number

SENSORS = {
    "gnss": ("position_noise_m", "sog_noise_mps", "cog_noise_deg",
             "multipath_rate_per_h", "multipath_jump_m", "multipath_duration_s"),
    "heading": ("heading_noise_deg", "yaw_rate_noise_degps", "drift_deg", "drift_tau_s"),
    "rudder": ("rudder_noise_deg",),
    "shaft": ("rpm_noise",),
    "compass": ("heading_noise_deg",),
}
_COMMON = ("rate_hz", "latency_s", "outages")
# sensors the plant has only when the scenario declares them, and their signed fields (deg, |x| <= 180)
OPTIONAL_SENSORS = {"compass": ("deviation_deg", "variation_deg")}

#: The presets' fields (docs/model.md, "Sensor presets", gives the source of each figure). The
#: heading sensor keeps the control rate (the rule below); rudder and shaft sensors run at it too.
PRESETS = {
    "ideal": {},
    "typical": {
        "gnss": {"rate_hz": 1.0, "latency_s": 0.2, "position_noise_m": 1.5, "sog_noise_mps": 0.05,
                 "cog_noise_deg": 0.5},
        "heading": {"heading_noise_deg": 0.1, "yaw_rate_noise_degps": 0.02},
        "rudder": {"rudder_noise_deg": 0.1},
        "shaft": {"rpm_noise": 0.5},
    },
    "poor": {
        "gnss": {"rate_hz": 1.0, "latency_s": 0.2, "position_noise_m": 3.0, "sog_noise_mps": 0.1,
                 "cog_noise_deg": 1.0, "multipath_rate_per_h": 4.0, "multipath_jump_m": 10.0,
                 "multipath_duration_s": 20.0},
        "heading": {"heading_noise_deg": 0.5, "yaw_rate_noise_degps": 0.05, "drift_deg": 0.5, "drift_tau_s": 600.0},
        "rudder": {"rudder_noise_deg": 0.3},
        "shaft": {"rpm_noise": 1.0},
    },
}
# a process parameter that needs its partner: (key, partner)
_NEEDS = (("multipath_rate_per_h", "multipath_jump_m"), ("multipath_rate_per_h", "multipath_duration_s"),
          ("drift_deg", "drift_tau_s"))


@dataclass(frozen=True)
class SensorSpec:
    name: str
    every_steps: int          # published every this many plant steps
    latency_steps: int        # transport delay in plant steps
    noise: dict = field(default_factory=dict)   # key -> 1 sigma, in the key's unit
    outages: tuple = ()       # ((start_s, end_s), ...): publishes nothing at start_s <= t < end_s
    fields: dict = field(default_factory=dict)  # an optional sensor's signed fields (deg)

    def out_at(self, t: float) -> bool:
        # a hair's tolerance: t is step * dt, and an outage from 20.0 s must cover the step at 20 s
        return any(start - 1e-9 <= t < end - 1e-9 for start, end in self.outages)

    def rate_hz(self, dt: float) -> float:
        return 1.0 / (self.every_steps * dt)


@dataclass(frozen=True)
class SensorsConfig:
    seed: int
    dt: float
    sensors: dict            # name -> SensorSpec (an optional sensor only when declared)
    preset: str = "ideal"


def _whole_steps(value: float, dt: float, source, key: str, what: str) -> int:
    steps = value / dt
    k = round(steps)
    if abs(steps - k) > 1e-6 * max(1.0, steps):
        raise ConfigError(source, key, f"{what} {value:g} s is not a whole number of plant steps (dt = {dt:g} s)")
    return int(k)


def sensor_config(table: dict | None, dt: float, control_period_s: float, source="scenario",
                  mode: str | None = None) -> SensorsConfig:
    """Validate a `[sensors]` table (None or {} gives every sensor at the control rate, exact); with
    the clock `mode` of the run, also what only that mode forbids: a heading outage in lockstep would
    stop the run, since the heading reading is the lockstep tick marker the autopilot answers
    (realtime and accelerated are fine: there the autopilot's heading time-out takes over)."""
    root = Table(source, "sensors", dict(table or {}))
    seed = root.integer("seed", 1, min_value=0, expected="a non-negative integer")
    preset = root.string("preset", "ideal", choices=tuple(PRESETS))
    control_steps = _whole_steps(control_period_s, dt, source, "controller period", "control period")
    specs = {}
    for name, noise_keys in SENSORS.items():
        if name in OPTIONAL_SENSORS and root.raw(name, None) is None:
            continue  # not fitted
        sub = root.table(name, {})
        signed = {k: sub.number(k, 0.0, min_value=-180.0, max_value=180.0) for k in OPTIONAL_SENSORS.get(name, ())}
        given = PRESETS[preset].get(name, {})  # the file's fields override the preset's
        outages = _outages(sub.raw("outages", []), source, sub.key("outages"))
        values = {"rate_hz": sub.number("rate_hz", given.get("rate_hz"), positive=True),
                  "latency_s": sub.number("latency_s", given.get("latency_s", 0.0), min_value=0.0)}
        values.update({k: sub.number(k, given.get(k, 0.0), min_value=0.0) for k in noise_keys})
        sub.finish(known=_COMMON + noise_keys + OPTIONAL_SENSORS.get(name, ()), what="key")
        for key, partner in _NEEDS:
            if values.get(key, 0.0) > 0 and not values.get(partner, 0.0) > 0:
                raise sub.error(partner, f"expected a positive number with {key} > 0")
        period = 1.0 / values["rate_hz"] if values["rate_hz"] is not None else control_period_s
        every = _whole_steps(period, dt, source, sub.key("rate_hz"), "period")
        if every < 1:
            raise ConfigError(source, f"sensors.{name}.rate_hz", f"faster than the plant step (dt = {dt:g} s)")
        if name == "heading" and every != control_steps:
            raise ConfigError(source, "sensors.heading.rate_hz",
                              f"expected the control rate {1 / control_period_s:g} Hz: the autopilot's control "
                              f"tick is slaved to the heading sensor (and it is the lockstep tick marker)")
        latency = _whole_steps(values["latency_s"], dt, source, sub.key("latency_s"), "latency")
        specs[name] = SensorSpec(name, every, latency, {k: values[k] for k in noise_keys}, outages, signed)
    root.finish(known=("seed", "preset") + tuple(SENSORS), what="sensor")
    if mode == "lockstep" and specs["heading"].outages:
        raise ConfigError(source, "sensors.heading.outages",
                          "a heading outage stops a lockstep run (the heading is its tick marker); "
                          "use --mode realtime or accelerated, or an outage of another sensor")
    return SensorsConfig(seed=seed, dt=dt, sensors=specs, preset=preset)


def _outages(value, source, key: str) -> tuple:
    """`outages`: a list of [start_s, end_s] with 0 <= start_s < end_s, finite."""
    if not isinstance(value, list):
        raise ConfigError(source, key, f"expected a list of [start_s, end_s] windows, got {value!r}")
    windows = []
    for i, window in enumerate(value):
        ok = (isinstance(window, list) and len(window) == 2
              and all(is_number(x) for x in window))
        if not ok or not 0 <= window[0] < window[1]:
            raise ConfigError(source, f"{key}[{i}]",
                              f"expected [start_s, end_s] with 0 <= start_s < end_s (simulated seconds), got {window!r}")
        windows.append((float(window[0]), float(window[1])))
    return tuple(sorted(windows))


@dataclass(frozen=True)
class Truth:
    """The plant's true values at one step (SI; angles in rad, shaft speed in rpm)."""

    north_m: float
    east_m: float
    heading_rad: float
    yaw_rate_radps: float
    vn_mps: float
    ve_mps: float
    rudder_rad: float
    rpm: float


@dataclass(frozen=True)
class Reading:
    """One published reading: `sensor` name, `t` publish time (s), `values` in SI (see `SensorSuite`)."""

    sensor: str
    t: float
    values: dict


class MultipathJumps:
    """GNSS multipath: events of a Poisson process of `rate_per_h`; each offsets the position by
    `jump_m` in a uniformly random direction for `duration_s`. `offset_at(t)` for increasing t."""

    def __init__(self, rng, rate_per_h: float, jump_m: float, duration_s: float):
        self._rng, self.mean_gap_s, self.jump_m, self.duration_s = rng, 3600.0 / rate_per_h, jump_m, duration_s
        self.start, self.end, self.offset = -math.inf, -math.inf, (0.0, 0.0)
        self.next_start = float(rng.exponential(self.mean_gap_s))
        self.events = 0

    def offset_at(self, t: float) -> tuple[float, float]:
        while t >= self.next_start:
            angle = float(self._rng.uniform(0.0, 2.0 * math.pi))
            self.start, self.end = self.next_start, self.next_start + self.duration_s
            self.offset = (self.jump_m * math.cos(angle), self.jump_m * math.sin(angle))
            self.next_start = self.end + float(self._rng.exponential(self.mean_gap_s))
            self.events += 1
        return self.offset if self.start <= t < self.end else (0.0, 0.0)


class GaussMarkovBias:
    """A first-order Gauss-Markov bias: stationary standard deviation `sigma`, correlation time
    `tau_s`; exact discretisation between samples, b' = phi b + sigma sqrt(1 - phi^2) w,
    phi = exp(-(t' - t) / tau_s); the first value is drawn from the stationary law."""

    def __init__(self, rng, sigma: float, tau_s: float):
        self._rng, self.sigma, self.tau_s = rng, sigma, tau_s
        self.value, self._t = None, None

    def at(self, t: float) -> float:
        if self.value is None:
            self.value = float(self._rng.normal(0.0, self.sigma))
        elif t > self._t:
            phi = math.exp(-(t - self._t) / self.tau_s)
            self.value = phi * self.value + self.sigma * math.sqrt(1.0 - phi * phi) * float(self._rng.normal())
        self._t = t
        return self.value


class SensorSuite:
    """Due readings for each plant step: `readings(step, t, truth) -> [Reading]`.

    Reading values: gnss -> north_m, east_m, sog_mps, cog_rad, vn_mps, ve_mps (noisy position in the
    local frame; the emulator converts to geodetic); heading -> heading_rad, yaw_rate_radps;
    rudder -> rudder_rad; shaft -> rpm; compass -> heading_rad (magnetic), deviation_rad,
    variation_rad. Call once per step with consecutive step numbers.
    """

    def __init__(self, config: SensorsConfig, faults=None):
        self.config = config
        self.faults = faults  # plant_emulator.faults.FaultSet: sensor faults applied to what is published
        self._rng = {name: np.random.default_rng([config.seed, i]) for i, name in enumerate(SENSORS)}
        # the slow processes draw from generators of their own, so switching one on leaves the
        # white noise of every sensor as it was
        gnss, heading = config.sensors["gnss"].noise, config.sensors["heading"].noise
        self.multipath = (MultipathJumps(np.random.default_rng([config.seed, 0, 1]), gnss["multipath_rate_per_h"],
                                         gnss["multipath_jump_m"], gnss["multipath_duration_s"])
                          if gnss.get("multipath_rate_per_h", 0.0) > 0 else None)
        self.drift = (GaussMarkovBias(np.random.default_rng([config.seed, 1, 1]), math.radians(heading["drift_deg"]),
                                      heading["drift_tau_s"])
                      if heading.get("drift_deg", 0.0) > 0 else None)
        self._pending = {name: deque() for name in SENSORS}

    def _sample(self, name: str, t: float, truth: Truth) -> dict:
        spec = self.config.sensors[name]
        rng = self._rng[name]
        noise = spec.noise

        def gauss(key: str, scale: float = 1.0) -> float:
            sigma = noise.get(key, 0.0)
            return float(rng.normal(0.0, sigma)) * scale if sigma > 0 else 0.0

        if name == "gnss":
            sog = math.hypot(truth.vn_mps, truth.ve_mps) + gauss("sog_noise_mps")
            cog = math.atan2(truth.ve_mps, truth.vn_mps) + gauss("cog_noise_deg", math.pi / 180)
            sog = max(sog, 0.0)
            jump_n, jump_e = self.multipath.offset_at(t) if self.multipath is not None else (0.0, 0.0)
            return {"north_m": truth.north_m + gauss("position_noise_m") + jump_n,
                    "east_m": truth.east_m + gauss("position_noise_m") + jump_e,
                    "sog_mps": sog, "cog_rad": wrap_2pi(cog),
                    "vn_mps": sog * math.cos(cog), "ve_mps": sog * math.sin(cog)}
        if name == "heading":
            bias = self.drift.at(t) if self.drift is not None else 0.0
            return {"heading_rad": wrap_2pi(truth.heading_rad + gauss("heading_noise_deg", math.pi / 180) + bias),
                    "yaw_rate_radps": truth.yaw_rate_radps + gauss("yaw_rate_noise_degps", math.pi / 180)}
        if name == "rudder":
            return {"rudder_rad": truth.rudder_rad + gauss("rudder_noise_deg", math.pi / 180)}
        if name == "compass":
            deviation, variation = (math.radians(spec.fields[k]) for k in ("deviation_deg", "variation_deg"))
            return {"heading_rad": wrap_2pi(truth.heading_rad - variation - deviation
                                            + gauss("heading_noise_deg", math.pi / 180)),
                    "deviation_rad": deviation, "variation_rad": variation}
        return {"rpm": truth.rpm + gauss("rpm_noise")}

    def readings(self, step: int, t: float, truth: Truth) -> list:
        out = []
        for name in SENSORS:
            spec = self.config.sensors.get(name)
            if spec is None:  # an optional sensor not fitted
                continue
            every, lat = spec.every_steps, spec.latency_steps
            queue = self._pending[name]
            # sample where a publish instant lies `lat` steps ahead; before the first such sample
            # exists (step < lat) publish the current value, as a sensor already running would
            if (step + lat) % every == 0 and lat > 0:
                queue.append((step + lat, self._sample(name, t, truth)))
            if step % every == 0:
                if lat == 0 or step < lat:
                    out.append(Reading(name, t, self._sample(name, t, truth)))
                else:
                    while queue and queue[0][0] < step:
                        queue.popleft()
                    if queue and queue[0][0] == step:
                        out.append(Reading(name, t, queue.popleft()[1]))
            if out and out[-1].sensor == name and spec.outages and spec.out_at(t):
                out.pop()  # sampled (the noise stays in step), not published
        return self.faults.readings(t, out) if self.faults else out
