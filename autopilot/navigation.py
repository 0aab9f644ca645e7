"""Navigation input of the autopilot: what arrives from the sensors (`Measurements`), the state the
guidance and control laws consume (`NavState`), and the two estimators between them.

`NavigationFilter` (`[navigation] filter = "kalman"`, chosen with declared sensor noise) is a linear Kalman filter
(filterpy's `KalmanFilter`, numpy/scipy for the discretisation) on the local NED frame
(`hil.wire.geodesy.to_local` about the route's geodetic origin). State:

    north, east (m); ground velocity along the heading u_g and across it v_g (m/s, + starboard);
    heading psi (rad); yaw rate r (rad/s) [+ the wave-frequency heading psi_w and its rate r_w with
    `wave_filter`] [+ a rudder offset b with the rudder model]

- Prediction every tick: p += R(psi) (u_g, v_g) dt; u_g, v_g random walks (a turning ship's ground
  velocity turns with its heading, so the gyro, not the COG, gives its direction; their process
  noise grows with the turn rate, when sideslip builds up and the speed drops); psi += r dt; r a
  random walk, or, with the rudder model (`nomoto_k_per_s`, `nomoto_t_s` declared), Nomoto's
  first-order model r' = (K (delta + b) - r) / T driven by the measured rudder angle, b a slow
  random walk (`rudder_offset_noise_deg`): the rudder's own turn is predicted, so the wave part
  cannot take it. The wave part is Fossen's linear wave-response model (Handbook of Marine Craft
  Hydrodynamics and Motion Control, 2011, sec. 8.2.5 and 11.3.6) as a damped oscillator at the
  encounter frequency w0: psi_w' = r_w, r_w' = -w0^2 psi_w - 2 lambda w0 r_w + Kw w (the heading
  a second-order resonance of white noise, so the wave yaw rate r_w is a smooth state the rate
  sensor measures), discretised by van Loan's method.
- Updates, each sensor at its own rate: heading (psi + psi_w) and rate of turn (r + r_w) every
  tick; GNSS position and SOG/COG when a new fix arrives (`fix_t` advances, or every tick when
  `fix_t` is None). A fix is `age = t - fix_t + gnss_latency_s` old when used: its measurement
  model is p(t - age) = p(t) - v age (and the velocity rotated back by r age), so latency costs no
  bias and missing fixes are pure prediction (dead reckoning on the filtered velocity and yaw rate).
- Tuning: the measurement covariances are the autopilot's own declared sensor noise
  (`NavigationConfig`, the `[navigation]` table), never the plant's; the process noise is the
  ship's unexplained acceleration and yaw acceleration. With no declared noise (ideal sensors) tiny
  floors make the gains ~1: the filter passes the measurements through.
- Innovation gating (chi-square on the fix's Mahalanobis distance, `gate_probability`): a rejected
  fix is counted (`stats["gnss_rejected"]`); rejections that persist `gate_alert_s` raise an alert
  (`alerts`), and after `gate_reset_s` the filter re-initialises its position on the fixes (said
  in a second alert): a receiver that has really moved must not be ignored for ever. Only fixes
  with a declared noise are gated (an ideal receiver has no jumps to reject).
- Wave filtering: the controller gets the low-frequency psi and r (psi_w excluded); the encounter
  frequency is tracked from the up-crossing period of the wave state (bounded, starting from
  `wave_period_s`), and `sea_state()` gives the wave part's RMS for schedules downstream.
- The drift the SMC needs (current and leeway across the heading) is the state v_g
  (`NavState.drift_mps`), not one noisy COG sample.
- `position_smoothing_s` (3 s; 0: off; only with a declared position noise) spreads each fix's correction over that time constant for what is
  handed on (the velocity through a low-pass in the heading frame, the position complementary to
  it), so 1 Hz fixes do not step the cross-track error the controller differentiates.
- Alerts are `autopilot.alarms.AlertEvent`s (`gnss_rejected`), taken by `Autopilot.step` into
  `Setpoints.alerts` with the supervisor's.

`NavigationEstimator` (`filter = "lowpass"`, the default, for ideal sensors) is the pass-through:

- position: the last fix, carried forward to the tick time with the ground velocity over one fix
  interval (1.5 times the interval between the last two fixes). Past that the fixes are missing
  (`autopilot.alarms` raises position lost at its timeout) and the position is dead-reckoned tick by
  tick: the last ground velocity turned with the heading since that fix, so a ship that turns
  while its receiver is silent is carried round the turn, not straight on along its old course.
- ground velocity: from SOG/COG when given, otherwise the backward difference of successive fixes,
  low-passed with time constant `velocity_tau_s` (a fix only counts when its time advances).
- yaw rate: the rate-of-turn sensor when given, otherwise the backward difference of successive
  headings (wrapped, at their measurement times `heading_t`: a stale heading repeated adds nothing),
  low-passed with time constant `yaw_rate_tau_s`.

Both hold only the memory their estimates need; no I/O, no clocks: time is `Measurements.t`. The
two-process autopilot feeds the same classes with decoded wire messages.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace

import numpy as np

from hil.wire.angles import wrap_2pi, wrap_pi
from hil.wire.errors import UserError
from hil.wire.geodesy import GeoOrigin, to_local

from autopilot.alarms import ACTIVE, GNSS_REJECTED, NORMAL, AlertEvent, frozen_record


@dataclass(frozen=True)
class Measurements:
    """One control tick's sensor values (SI, radians). Optional fields are None when not available.

    `fix_t` is the time of the GNSS fix carried in `lat_deg/lon_deg` (None: the fix is from `t`);
    `heading_t` the time `heading_rad` was measured (None: at `t`). Their ages drive the fall-backs
    (`autopilot.alarms`). `heading_secondary_rad` is a second heading source's reading, compared
    with the first by the heading monitor, never steered on.
    """

    t: float
    lat_deg: float
    lon_deg: float
    heading_rad: float
    yaw_rate_radps: float | None = None
    sog_mps: float | None = None
    cog_rad: float | None = None
    rudder_rad: float | None = None
    rpm: float | None = None
    fix_t: float | None = None
    heading_t: float | None = None
    heading_secondary_rad: float | None = None  # a second heading source (the heading monitor's), true
    heading_secondary_t: float | None = None    # when it was measured (None: at `t`)
    rudder_t: float | None = None  # when `rudder_rad` was measured (None: at `t`; the steering monitor's)
    rpm_t: float | None = None     # when `rpm` was measured (None: at `t`)


@dataclass(frozen=True)
class NavState:
    """Local navigation state: NED position (m), heading psi in [0, 2 pi), yaw rate (rad/s), ground
    velocity north/east (m/s); rudder (rad) and shaft speed (rpm) passed through (None if unknown)."""

    t: float
    north_m: float
    east_m: float
    heading_rad: float
    yaw_rate_radps: float
    vn_mps: float
    ve_mps: float
    rudder_rad: float | None = None
    rpm: float | None = None
    velocity_measured: bool = False
    yaw_rate_measured: bool = False
    heading_wave_rad: float = 0.0  # the wave-frequency heading the filter took out (0 without it)

    @property
    def sog_mps(self) -> float:
        return math.hypot(self.vn_mps, self.ve_mps)

    @property
    def drift_mps(self) -> float:
        """Ground velocity across the heading (+ to starboard): current, leeway and sideslip."""
        return -self.vn_mps * math.sin(self.heading_rad) + self.ve_mps * math.cos(self.heading_rad)

    @property
    def cog_rad(self) -> float:
        return wrap_2pi(math.atan2(self.ve_mps, self.vn_mps))


def _finite_or_none(x):
    """Optional sensor values: NaN/inf (a sensor's "not available") count as missing."""
    if x is None:
        return None
    x = float(x)
    return x if math.isfinite(x) else None


def validate_measurements(meas: Measurements) -> None:
    """Reject measurements the autopilot cannot use (non-finite time, position or heading, latitude
    out of range), naming the field."""
    isfinite = math.isfinite
    t, lat, lon, psi = meas.t, meas.lat_deg, meas.lon_deg, meas.heading_rad
    fix_t, heading_t = meas.fix_t, meas.heading_t
    if (type(t) is float and type(lat) is float and type(lon) is float and type(psi) is float
            and isfinite(t) and isfinite(lat) and isfinite(lon) and isfinite(psi) and -90.0 <= lat <= 90.0
            and (fix_t is None or (type(fix_t) is float and isfinite(fix_t)))
            and (heading_t is None or (type(heading_t) is float and isfinite(heading_t)))):
        return  # the usual tick: plain finite floats; anything else is judged field by field below
    for name in ("t", "lat_deg", "lon_deg", "heading_rad"):
        value = getattr(meas, name)
        if value is None or not math.isfinite(float(value)):
            raise UserError(f"Measurements.{name}: expected a finite number, got {value!r}")
    for name in ("fix_t", "heading_t"):
        value = getattr(meas, name)
        if value is not None and not math.isfinite(float(value)):
            raise UserError(f"Measurements.{name}: expected a finite number or None, got {value!r}")
    if not -90.0 <= meas.lat_deg <= 90.0:
        raise UserError(f"Measurements.lat_deg: expected -90..90 deg, got {meas.lat_deg}")


# SOG below this: COG is not compared with the heading (a slow ship's drift angle can be anything)
_DRIFT_CHECK_SOG_MPS = 2.0


class Plausibility:
    """The plausibility check of what the sensors deliver, before the estimator (pure, no clock): a
    value no ship can produce is refused and counted, so a corrupted frame that decoded into a wrong
    but valid-looking number (a bit flip past the bus's CRC) reaches neither the controller nor the
    mission's waypoint switching. `screen(meas)` returns the measurements with the refused values
    taken out:

    - position: a new fix (its `fix_t` advanced, or every call when `fix_t` is None) further from the
      last accepted fix than `max_speed_mps` x the time between them + `position_jump_margin_m` is
      refused: the last accepted fix is handed on with its own time, so the fix ages and the position
      fall-back (`autopilot.alarms`, position_lost after its timeout) acts as for a lost receiver.
      Refusals that persist `position_reanchor_s` mean the receiver really is elsewhere (an antenna
      moved, a jump that stays): the next fix is accepted and counted (``position_reanchored``);
    - a frozen receiver: fixes bit for bit the same position while the speed over ground (the fix's
      SOG, else the last accepted) says the ship has moved more than `position_jump_margin_m` since
      the first of them. A moving receiver never repeats a position (129025 resolves 1 cm; noise
      alone moves it), so the repeats are refused and counted (``frozen_position``) and the first of
      them, the last real fix, is handed on with its own time: it ages, and position_lost follows at
      its timeout as for a silent receiver. A frozen position is never re-anchored on; the first fix
      that moves again is judged as usual;
    - SOG/COG: SOG over `max_speed_mps`, or changed from the last accepted by more than
      `max_accel_mps2` x the time between them + 0.5 m/s, or COG over `max_drift_angle_deg` from the
      heading while SOG is over 2 m/s, refuses the pair (the estimator then takes the velocity from
      the fixes);
    - rate of turn over `max_yaw_rate_degps`, or changed from the last accepted by more than
      `max_yaw_accel_degps2` x the time between them + `yaw_rate_margin_degps`, is refused (the
      estimator differentiates the heading).

    The allowances grow with the time since the last accepted value, so a real change is accepted
    once it is no longer faster than a ship can make it.

    `stats` counts ``implausible_position``, ``implausible_velocity``, ``implausible_yaw_rate`` and
    ``position_reanchored``. A flip that moves a value less than its limit passes: a fix at most
    max_speed x dt + margin away (35 m for 1 Hz fixes by default), which no switching circle notices.
    """

    def __init__(self, origin: GeoOrigin, config: NavigationConfig | None = None):
        self.origin = origin  # the route's: positions compared in its tangent plane
        self.config = config if config is not None else NavigationConfig()
        self._accepted = None   # (fix time, lat_deg, lon_deg, north_m, east_m) of the last accepted fix
        self._last_fix_t = None  # the time of the last fix judged (a repeated fix is not judged again)
        self._refused_since = None
        self._sog = None   # (time, SOG) last accepted
        self._rate = None  # (time, rate of turn) last accepted
        self._same = None  # (fix time, lat_deg, lon_deg) of the first fix of the present run of one position
        self._frozen = False  # that run is a frozen receiver's (class doc)
        self.stats = {"implausible_position": 0, "implausible_velocity": 0, "implausible_yaw_rate": 0,
                      "position_reanchored": 0, "frozen_position": 0}

    def screen(self, meas: Measurements) -> Measurements:
        c = self.config
        changes = {}
        fix_t = meas.t if meas.fix_t is None else float(meas.fix_t)
        new_fix = meas.fix_t is None or self._last_fix_t is None or fix_t > self._last_fix_t
        if new_fix:
            self._last_fix_t = fix_t
            self._judge_fix(meas, fix_t)
        if self._accepted is not None and (self._refused_since is not None or self._frozen):
            t0, lat0, lon0, _n0, _e0 = self._accepted
            changes.update(lat_deg=lat0, lon_deg=lon0, fix_t=t0)
        sog, cog = _finite_or_none(meas.sog_mps), _finite_or_none(meas.cog_rad)
        if sog is not None:
            last = self._sog
            if (sog > c.max_speed_mps
                    or (last is not None and abs(sog - last[1]) > c.max_accel_mps2 * max(fix_t - last[0], 0.0) + 0.5)
                    or (cog is not None and sog > _DRIFT_CHECK_SOG_MPS and meas.heading_rad is not None
                        and abs(wrap_pi(cog - meas.heading_rad)) > math.radians(c.max_drift_angle_deg))):
                if new_fix:
                    self.stats["implausible_velocity"] += 1
                changes.update(sog_mps=None, cog_rad=None)
            elif new_fix:
                self._sog = (fix_t, sog)
        rate = _finite_or_none(meas.yaw_rate_radps)
        if rate is not None:
            last = self._rate
            heading_t = meas.t if meas.heading_t is None else float(meas.heading_t)
            if abs(rate) > math.radians(c.max_yaw_rate_degps) or (last is not None and abs(rate - last[1]) > math.radians(
                    c.max_yaw_accel_degps2 * max(heading_t - last[0], 0.0) + c.yaw_rate_margin_degps)):
                self.stats["implausible_yaw_rate"] += 1
                changes["yaw_rate_radps"] = None
            else:
                self._rate = (heading_t, rate)
        return replace(meas, **changes) if changes else meas

    def _judge_fix(self, meas: Measurements, fix_t: float) -> None:
        c = self.config
        lat, lon = meas.lat_deg, meas.lon_deg
        try:
            north, east = to_local(lat, lon, self.origin)
        except (TypeError, ValueError, ArithmeticError):
            north = east = math.nan
        if self._same is not None and lat == self._same[1] and lon == self._same[2]:
            sog = _finite_or_none(meas.sog_mps)
            if sog is None and self._sog is not None:
                sog = self._sog[1]
            if self._frozen or (sog is not None and sog * (fix_t - self._same[0]) > c.position_jump_margin_m):
                self.stats["frozen_position"] += 1
                if not self._frozen and math.isfinite(north) and math.isfinite(east):
                    self._accepted = (self._same[0], lat, lon, north, east)  # the last real fix
                self._frozen = True
                return
        else:
            self._same, self._frozen = (fix_t, lat, lon), False
        if self._accepted is not None:
            t0, _lat0, _lon0, n0, e0 = self._accepted
            jump = math.hypot(north - n0, east - e0)
            allowed = c.max_speed_mps * max(fix_t - t0, 0.0) + c.position_jump_margin_m
            if not jump <= allowed:
                self.stats["implausible_position"] += 1
                if self._refused_since is None:
                    self._refused_since = fix_t
                if fix_t - self._refused_since < c.position_reanchor_s - 1e-9:
                    return
                self.stats["position_reanchored"] += 1
        if not (math.isfinite(north) and math.isfinite(east)):
            return  # nothing to anchor on (validate_measurements refuses it downstream)
        self._refused_since = None
        self._accepted = (fix_t, lat, lon, north, east)


def velocity_from_sog_cog(sog_mps: float, cog_rad: float) -> tuple[float, float]:
    """Ground velocity (north, east) from speed and course over ground."""
    return sog_mps * math.cos(cog_rad), sog_mps * math.sin(cog_rad)


def velocity_from_fixes(n0: float, e0: float, t0: float, n1: float, e1: float, t1: float) -> tuple[float, float]:
    """Backward-difference ground velocity between two fixes (t1 > t0)."""
    dt = t1 - t0
    if not dt > 0:
        raise ValueError(f"fix times must increase, got {t0} then {t1}")
    return (n1 - n0) / dt, (e1 - e0) / dt


def yaw_rate_from_headings(psi0: float, t0: float, psi1: float, t1: float) -> float:
    """Backward-difference yaw rate between two headings, across the 0/2 pi wrap."""
    dt = t1 - t0
    if not dt > 0:
        raise ValueError(f"heading times must increase, got {t0} then {t1}")
    return wrap_pi(psi1 - psi0) / dt


def low_pass(previous: float | None, sample: float, dt: float, tau: float) -> float:
    """First-order low-pass step y += dt/(tau+dt) (x - y); the first sample passes through."""
    if previous is None or tau <= 0:
        return sample
    return previous + dt / (tau + dt) * (sample - previous)


class NavigationEstimator:
    """Measurements -> NavState, with the memory the estimated quantities need (see module doc)."""

    def __init__(self, origin: GeoOrigin, velocity_tau_s: float = 2.0, yaw_rate_tau_s: float = 1.0):
        self.origin = origin
        self.velocity_tau_s = velocity_tau_s
        self.yaw_rate_tau_s = yaw_rate_tau_s
        self.reset()

    def reset(self) -> None:
        self._fix = None  # (t, north, east) of the last fix
        self._fix_interval = None  # between the last two fixes
        self._fix_psi = None  # the heading when the last fix came
        self._dr = None  # (t, north, east, fix time) carried forward at the last tick, from that fix
        self._vel = None  # filtered (vn, ve) estimated from fixes
        self._heading = None  # (t, psi) of the last heading
        self._rate = None  # filtered yaw rate estimated from headings
        self.stats = {}  # no gating here: nothing to count
        self.alerts = []

    def take_alerts(self) -> list:
        return []

    def update(self, meas: Measurements) -> NavState:
        validate_measurements(meas)
        fix_t = meas.t if meas.fix_t is None else float(meas.fix_t)
        heading_t = meas.t if meas.heading_t is None else float(meas.heading_t)
        north, east = to_local(meas.lat_deg, meas.lon_deg, self.origin)
        psi = wrap_2pi(meas.heading_rad)

        # ground velocity: measured SOG/COG first, else successive fixes
        sog, cog = _finite_or_none(meas.sog_mps), _finite_or_none(meas.cog_rad)
        if self._fix is not None and fix_t > self._fix[0]:
            t0, n0, e0 = self._fix
            vn_raw, ve_raw = velocity_from_fixes(n0, e0, t0, north, east, fix_t)
            dt = fix_t - t0
            if self._vel is None:
                self._vel = (vn_raw, ve_raw)
            else:
                self._vel = (low_pass(self._vel[0], vn_raw, dt, self.velocity_tau_s),
                             low_pass(self._vel[1], ve_raw, dt, self.velocity_tau_s))
        if self._fix is None or fix_t > self._fix[0]:
            if self._fix is not None:
                self._fix_interval = fix_t - self._fix[0]
            self._fix, self._fix_psi, self._dr = (fix_t, north, east), psi, None
        if sog is not None and cog is not None:
            vn, ve = velocity_from_sog_cog(sog, cog)
            velocity_measured = True
        else:
            vn, ve = self._vel if self._vel is not None else (0.0, 0.0)
            velocity_measured = False

        # yaw rate: rate-of-turn sensor first, else successive headings
        if self._heading is not None and heading_t > self._heading[0]:
            raw = yaw_rate_from_headings(self._heading[1], self._heading[0], psi, heading_t)
            self._rate = low_pass(self._rate, raw, heading_t - self._heading[0], self.yaw_rate_tau_s)
        if self._heading is None or heading_t > self._heading[0]:
            self._heading = (heading_t, psi)
        rot = _finite_or_none(meas.yaw_rate_radps)
        if rot is not None:
            r, yaw_rate_measured = rot, True
        else:
            r, yaw_rate_measured = (self._rate if self._rate is not None else 0.0), False

        # carry the fix forward to the tick time: a fix interval normally; past it the fixes are
        # missing, and the position is dead-reckoned on the velocity turned with the heading
        age = meas.t - fix_t
        dr = self._dr
        if (dr is not None and dr[3] == fix_t and self._fix_psi is not None and meas.t > dr[0]
                and self._fix_interval is not None and age > 1.5 * self._fix_interval):
            turn = wrap_pi(psi - self._fix_psi)
            c, s_ = math.cos(turn), math.sin(turn)
            dt = meas.t - dr[0]
            north, east = dr[1] + (c * vn - s_ * ve) * dt, dr[2] + (s_ * vn + c * ve) * dt
        elif age > 0:
            north += vn * age
            east += ve * age
        if age > 0 and (dr is None or meas.t > dr[0] or dr[3] != fix_t):
            self._dr = (float(meas.t), north, east, fix_t)  # dead-reckoned from the fix of fix_t

        return frozen_record(NavState, dict(t=float(meas.t), north_m=north, east_m=east, heading_rad=psi,
                                            yaw_rate_radps=r, vn_mps=vn, ve_mps=ve,
                                            rudder_rad=_finite_or_none(meas.rudder_rad),
                                            rpm=_finite_or_none(meas.rpm), velocity_measured=velocity_measured,
                                            yaw_rate_measured=yaw_rate_measured, heading_wave_rad=0.0))


FILTER_KINDS = ("kalman", "lowpass")


@dataclass(frozen=True)
class NavigationConfig:
    """The autopilot's declared sensor noise (1 sigma, the units in the names) and filter settings:
    the `[navigation]` table of the autopilot's TOML and of a scenario. Zero noise means ideal."""

    # the low-pass stays the default so that undeclared (ideal) runs are unchanged to the bit; a
    # file that declares its sensors' noise chooses filter = "kalman" (docs/control.md)
    filter: str = "lowpass"  # "kalman" (NavigationFilter) or "lowpass" (NavigationEstimator)
    gnss_position_noise_m: float = 0.0
    gnss_sog_noise_mps: float = 0.0
    gnss_cog_noise_deg: float = 0.0
    gnss_latency_s: float = 0.0  # the receiver's fix age when it arrives (its datasheet's latency)
    heading_noise_deg: float = 0.0
    yaw_rate_noise_degps: float = 0.0
    accel_noise_mps2: float = 0.005  # along-heading ground acceleration the model does not explain (process noise)
    drift_noise_mps2: float = 0.005  # across-heading, likewise: how fast drift (current, leeway) may change
    yaw_accel_noise_degps2: float = 0.005  # yaw acceleration, likewise (a 0.5 deg/s turn builds in ~100 s)
    wave_filter: bool = False  # a wave-frequency heading state (Fossen's 2nd-order wave model)
    wave_period_s: float = 10.0  # starting encounter period; tracked from the wave state
    wave_damping: float = 0.1  # relative damping lambda of the wave model
    wave_heading_sigma_deg: float = 0.3  # expected RMS of the wave-frequency heading
    nomoto_k_per_s: float = 0.0  # the ship's Nomoto gain K (r = K delta in a steady turn); 0: no rudder model
    nomoto_t_s: float = 0.0  # ... and time constant T (both from a turning test); 0: no rudder model
    rudder_offset_noise_deg: float = 0.01  # with the rudder model: random walk of the rudder offset b, deg per sqrt(s)
    yaw_model_uncertainty: float = 0.0  # with the rudder model: yaw acceleration noise + this multiple of the model's own (0: off)
    position_smoothing_s: float = 3.0  # a fix's correction spread over this (only with a declared position noise)
    gate_probability: float = 0.9999  # chi-square gate on a fix's innovation (2 dof)
    gate_alert_s: float = 5.0  # rejections persisting this long raise an alert
    gate_reset_s: float = 30.0  # ... and this long re-initialise the position on the fixes
    # plausibility of what arrives, before either estimator (`Plausibility`): what no ship can do
    max_speed_mps: float = 25.0  # a fix further from the last accepted one than this speed allows ...
    position_jump_margin_m: float = 10.0  # ... plus this (receiver noise, a fix's rounding) is refused
    position_reanchor_s: float = 20.0  # refusals persisting this long: the receiver has moved, accept it
    max_drift_angle_deg: float = 60.0  # COG this far from the heading (with SOG over 2 m/s) is refused
    max_yaw_rate_degps: float = 30.0  # a rate of turn beyond this is refused, and one changing faster ...
    max_yaw_accel_degps2: float = 5.0  # ... than this from the last accepted rate (plus the margin below)
    yaw_rate_margin_degps: float = 0.5
    max_accel_mps2: float = 1.0  # SOG changing faster than this from the last accepted (plus 0.5 m/s) is refused
    # the rudder order's weather adjustment (autopilot.weather), run only with a declared noise:
    weather_deadband_sigmas: float = 2.5  # dead band half-width in RMS of the order's high-frequency part (0: off)
    weather_deadband_max_deg: float = 2.0  # ... at most this

    def __post_init__(self):
        if self.filter not in FILTER_KINDS:
            raise ValueError(f"navigation.filter must be one of {FILTER_KINDS}, got {self.filter!r}")
        for f in fields(self):
            value = getattr(self, f.name)
            if f.name in ("filter", "wave_filter"):
                continue
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or value < 0:
                raise ValueError(f"navigation.{f.name} must be a finite number >= 0, got {value!r}")
        for name in ("wave_period_s", "wave_damping", "wave_heading_sigma_deg", "gate_alert_s", "gate_reset_s",
                     "max_speed_mps", "position_reanchor_s", "max_drift_angle_deg", "max_yaw_rate_degps",
                     "max_yaw_accel_degps2", "max_accel_mps2"):
            if not getattr(self, name) > 0:
                raise ValueError(f"navigation.{name} must be positive, got {getattr(self, name)!r}")
        if not 0.0 < self.gate_probability < 1.0:
            raise ValueError(f"navigation.gate_probability must lie in (0, 1), got {self.gate_probability!r}")

    @property
    def declared(self) -> bool:
        """Whether any sensor noise is declared (False: ideal sensors)."""
        return any(getattr(self, n) > 0 for n in ("gnss_position_noise_m", "gnss_sog_noise_mps", "gnss_cog_noise_deg",
                                                   "heading_noise_deg", "yaw_rate_noise_degps"))


# Noise floors for ideal (undeclared) sensors: above the wire's resolution (1e-7 deg of latitude is
# 1 cm, a heading LSB 1e-4 rad) so that an ideal fix passes the gate, small enough that the gains stay
# ~1 and the measurements pass through.
_FLOOR = {"position_m": 0.01, "sog_mps": 0.002, "cog_rad": math.radians(0.005), "heading_rad": math.radians(0.001),
          "yaw_rate_radps": math.radians(0.0001)}
_WAVE_PERIOD_BOUNDS_S = (3.0, 30.0)  # encounter periods the tracker may settle on
_TURN_ACCEL_FACTOR = 1.0
_EYE2 = np.eye(2)
_EYE2.flags.writeable = False
_N = 0, 1  # state indices: north, east
_U, _VG = 2, 3  # ground velocity along and across (+ starboard) the heading
_PSI, _R, _PSIW, _RW = 4, 5, 6, 7  # + the wave-frequency heading and its rate


def _rotation(angle: float) -> np.ndarray:
    """Heading-frame (along, across to starboard) -> NED (north, east): a turn clockwise by `angle`."""
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, -s], [s, c]])


class NavigationFilter:
    """Measurements -> NavState by the Kalman filter of the module doc. `alerts` collects
    alert events (the caller takes them with `take_alerts`), `stats` counts fixes and rejections."""

    def __init__(self, origin: GeoOrigin, config: NavigationConfig | None = None):
        self.origin = origin
        self.config = config if config is not None else NavigationConfig()
        c = self.config
        self._nomoto = c.nomoto_k_per_s > 0 and c.nomoto_t_s > 0
        self.dim = (8 if c.wave_filter else 6) + (1 if self._nomoto else 0)
        self._b = self.dim - 1  # the rudder offset's index (with the rudder model)
        self._eye = np.eye(self.dim)  # copied for each prediction's transition matrix, not built again
        self._eye.flags.writeable = False
        self._sig = {"position_m": max(c.gnss_position_noise_m, _FLOOR["position_m"]),
                     "sog_mps": max(c.gnss_sog_noise_mps, _FLOOR["sog_mps"]),
                     "cog_rad": max(math.radians(c.gnss_cog_noise_deg), _FLOOR["cog_rad"]),
                     "heading_rad": max(math.radians(c.heading_noise_deg), _FLOOR["heading_rad"]),
                     "yaw_rate_radps": max(math.radians(c.yaw_rate_noise_degps), _FLOOR["yaw_rate_radps"])}
        # filterpy and scipy load with the Kalman filter only (it is opt-in): the default low-pass
        # estimator starts the autopilot without them (about 1.5 s of imports)
        from scipy.stats import chi2

        self._gate = float(chi2.ppf(c.gate_probability, 2))
        self.reset()

    def reset(self) -> None:
        self.kf = None
        self._t = None
        self._fix_t = None
        self._heading_t = None
        self._reject_since = None
        self._alerted = False
        self._wave_cache = {}
        self._yaw_cache = {}
        self._out = None  # (t, north, east) handed on last
        self.wave_period_s = self.config.wave_period_s
        self._wave_ms = 0.0
        self._wave_sign = 0.0
        self._wave_upcross = None
        self.stats = {"gnss_fixes": 0, "gnss_rejected": 0, "gnss_resets": 0, "gnss_alerts": 0}
        self.alerts: list = []

    def take_alerts(self) -> list:
        """The alert events since the last call (`autopilot.alarms.AlertEvent`)."""
        out, self.alerts = self.alerts, []
        return out

    def _alert(self, t: float, active: bool, detail: str) -> None:
        """One `gnss_rejected` state change (never one per tick)."""
        if self._alerted == active:
            return
        self._alerted = active
        spec = GNSS_REJECTED
        self.alerts.append(AlertEvent(t=t, id=spec.id, severity=spec.severity, state=ACTIVE if active else NORMAL,
                                      text=spec.raised_text if active else spec.cleared_text, detail=detail))

    # -- model
    def _wave_block(self, dt: float):
        """Discrete wave block (transition, process noise) at the tracked encounter frequency."""
        key = (round(dt, 9), round(self.wave_period_s, 3))
        block = self._wave_cache.get(key)
        if block is None:
            c = self.config
            w0 = 2.0 * math.pi / self.wave_period_s
            a = np.array([[0.0, 1.0], [-w0 * w0, -2.0 * c.wave_damping * w0]])
            # var(psi_w) = Kw^2 / (4 lambda w0^3) for unit white noise: Kw from the expected wave heading RMS
            kw = math.radians(c.wave_heading_sigma_deg) * math.sqrt(4.0 * c.wave_damping * w0 ** 3)
            if len(self._wave_cache) > 256:
                self._wave_cache.clear()
            from filterpy.common import van_loan_discretization

            block = self._wave_cache[key] = van_loan_discretization(a, np.array([[0.0], [kw]]), dt)
        return block

    def _yaw_noise(self, dt: float) -> np.ndarray:
        """Discrete process noise of (psi, r) for a white yaw acceleration, cached per dt."""
        key = round(dt, 9)
        q = self._yaw_cache.get(key)
        if q is None:
            if len(self._yaw_cache) > 256:
                self._yaw_cache.clear()
            from filterpy.common import Q_discrete_white_noise

            q = self._yaw_cache[key] = Q_discrete_white_noise(2, dt, 1.0)
        return q

    def _predict(self, dt: float, rudder_rad: float | None = None) -> None:
        c, x = self.config, self.kf.x
        r = float(x[_R])
        speed = math.hypot(float(x[_U]), float(x[_VG]))
        rot = _rotation(float(x[_PSI]) + 0.5 * r * dt)  # mid-interval heading
        f = self._eye.copy()
        f[0:2, 2:4] = rot * dt
        f[_PSI, _R] = dt
        # the ground velocity in the heading frame changes slowly on a straight run; in a turn the
        # sideslip builds up and the speed drops, so its noise grows with the turn rate
        # (manoeuvre-scaled process noise)
        turning = _TURN_ACCEL_FACTOR * speed * abs(r)
        sa_along, sa_across = c.accel_noise_mps2 + turning, c.drift_noise_mps2 + turning
        g = np.zeros((4, 2))
        g[0:2, :] = rot * (0.5 * dt * dt)
        g[2:4, :] = _EYE2 * dt
        q = np.zeros((self.dim, self.dim))
        q[0:4, 0:4] = g @ np.array([[sa_along ** 2, 0.0], [0.0, sa_across ** 2]]) @ g.T  # np.diag's matrix
        sigma_yaw = math.radians(c.yaw_accel_noise_degps2)
        u = None
        if self._nomoto:
            # Nomoto's first-order yaw model: r' = (K (delta + b) - r) / T, b a slowly varying rudder
            # offset (a steady yaw moment: wind, current, trim); the rudder's turn is predicted, not
            # left to the random walk, so a wave filter does not take it for waves
            k, tn = c.nomoto_k_per_s, c.nomoto_t_s
            if c.yaw_model_uncertainty > 0:
                delta = rudder_rad if rudder_rad is not None else 0.0
                # the linear model over-predicts a hard-over turn (K falls with the rudder angle): its
                # yaw acceleration is uncertain in proportion to itself, so the error goes to r, not
                # to the wave states
                sigma_yaw += c.yaw_model_uncertainty * abs(k * (delta + float(x[self._b])) - r) / tn
            f[_R, _R] = 1.0 - dt / tn
            f[_R, self._b] = k * dt / tn
            q[self._b, self._b] = math.radians(c.rudder_offset_noise_deg) ** 2 * dt
            if rudder_rad is not None:
                u = np.zeros(self.dim)
                u[_R] = k * dt / tn * rudder_rad
        q[_PSI:_R + 1, _PSI:_R + 1] = self._yaw_noise(dt) * sigma_yaw ** 2
        if c.wave_filter:
            fw, qw = self._wave_block(dt)
            f[_PSIW:_RW + 1, _PSIW:_RW + 1] = fw
            q[_PSIW:_RW + 1, _PSIW:_RW + 1] = qw
        self.kf.predict(F=f, Q=q)
        if u is not None:
            self.kf.x = self.kf.x + u

    def _start(self, t, north, east, psi, r, vel) -> None:
        s = self._sig
        from filterpy.kalman import KalmanFilter

        kf = KalmanFilter(dim_x=self.dim, dim_z=2)
        x = np.zeros(self.dim)
        x[_N[0]], x[_N[1]], x[_PSI], x[_R] = north, east, psi, (r if r is not None else 0.0)
        p = np.zeros((self.dim, self.dim))
        p[_N[0], _N[0]] = p[_N[1], _N[1]] = s["position_m"] ** 2
        if vel is not None:
            x[_U:_VG + 1] = _rotation(psi).T @ np.asarray(vel, dtype=float)
            p[_U, _U] = s["sog_mps"] ** 2
            p[_VG, _VG] = (s["cog_rad"] * math.hypot(*vel)) ** 2 + s["sog_mps"] ** 2
        else:
            p[_U, _U] = p[_VG, _VG] = 10.0 ** 2
        p[_PSI, _PSI] = s["heading_rad"] ** 2
        p[_R, _R] = s["yaw_rate_radps"] ** 2 if r is not None else math.radians(1.0) ** 2
        if self._nomoto:
            p[self._b, self._b] = math.radians(2.0) ** 2
        if self.config.wave_filter:
            sw = math.radians(self.config.wave_heading_sigma_deg)
            p[_PSIW, _PSIW] = sw ** 2
            p[_RW, _RW] = (sw * 2 * math.pi / self.wave_period_s) ** 2
        kf.x, kf.P = x, p
        self.kf, self._t = kf, t

    def set_state(self, t: float, north_m: float, east_m: float, vn_mps: float, ve_mps: float, heading_rad: float,
                  yaw_rate_radps: float, position_sigma_m: float = 100.0, velocity_sigma_mps: float = 2.0,
                  heading_sigma_rad: float = 0.2, yaw_rate_sigma_radps: float = 0.005) -> None:
        """Start from a given (possibly wrong) state with the given uncertainty: what a filter
        restarted from an old estimate does; the measurements then pull it in."""
        self._start(t, north_m, east_m, heading_rad, yaw_rate_radps, (vn_mps, ve_mps))
        self._fix_t = self._heading_t = t
        p = self.kf.P
        p[_N[0], _N[0]] = p[_N[1], _N[1]] = position_sigma_m ** 2
        p[_U, _U] = p[_VG, _VG] = velocity_sigma_mps ** 2
        p[_PSI, _PSI] = heading_sigma_rad ** 2
        p[_R, _R] = yaw_rate_sigma_radps ** 2

    # -- updates
    def _heading_rows(self, psi_meas: float, rot, age: float):
        x = self.kf.x
        h = np.zeros(self.dim)
        h[_PSI], h[_R] = 1.0, -age
        if self.config.wave_filter:
            h[_PSIW] = 1.0
        rows = [h]
        pred = float(h @ x)
        z = [pred + wrap_pi(psi_meas - pred)]  # the measurement unwrapped near the state
        var = [self._sig["heading_rad"] ** 2]
        if rot is not None:
            h = np.zeros(self.dim)
            h[_R] = 1.0
            if self.config.wave_filter:
                h[_RW] = 1.0
            rows.append(h)
            z.append(rot)
            var.append(self._sig["yaw_rate_radps"] ** 2)
        return rows, z, var

    def _fix_rows(self, t: float, north: float, east: float, vel, age: float):
        """Rows of the fix's update (empty when its position fails the gate), and the gate's bookkeeping."""
        kf, s, c = self.kf, self._sig, self.config
        x = kf.x
        self.stats["gnss_fixes"] += 1
        rot_then = _rotation(float(x[_PSI]) - float(x[_R]) * age)
        h = np.zeros((2, self.dim))
        h[0, _N[0]] = h[1, _N[1]] = 1.0
        h[:, _U:_VG + 1] = -age * _rotation(float(x[_PSI]) - 0.5 * float(x[_R]) * age)  # where the ship was `age` ago
        z = np.array([north, east])
        var_p = s["position_m"] ** 2
        y = z - h @ x
        d2 = float(y @ np.linalg.solve(h @ kf.P @ h.T + np.eye(2) * var_p, y))
        rows, zs, var = [], [], []
        if d2 <= self._gate or not c.gnss_position_noise_m > 0:  # ideal (undeclared) fixes are not gated
            rows += [h[0], h[1]]
            zs += [north, east]
            var += [var_p, var_p]
            self._reject_since = None
            self._alert(t, False, "GNSS fixes agree with the estimate again: steering on them")
        else:
            self.stats["gnss_rejected"] += 1
            if self._reject_since is None:
                self._reject_since = t
            held = t - self._reject_since
            if held >= c.gate_reset_s - 1e-9:
                # the receiver has really moved (or the estimate has): take its position again
                back = rot_then @ x[_U:_VG + 1] * age
                kf.x[_N[0]], kf.x[_N[1]] = north + back[0], east + back[1]
                kf.P[0:2, :] = 0.0
                kf.P[:, 0:2] = 0.0
                kf.P[_N[0], _N[0]] = kf.P[_N[1], _N[1]] = var_p
                self.stats["gnss_resets"] += 1
                self._alert(t, True, f"GNSS fixes disagreed with the estimate for {held:.0f} s: position "
                                     "re-initialised on the fixes")
                self._reject_since = None
                self._alert(t, False, "GNSS position re-initialised on the fixes: steering on them again")
            elif held >= c.gate_alert_s - 1e-9 and not self._alerted:
                self.stats["gnss_alerts"] += 1
                self._alert(t, True, f"GNSS position jumps rejected for {held:.0f} s (innovation gate): steering "
                                     "on the filtered estimate")
        if vel is not None:
            sog, cog = math.hypot(*vel), math.atan2(vel[1], vel[0])
            hv = np.zeros((2, self.dim))
            hv[:, _U:_VG + 1] = rot_then
            # SOG noise along the course, COG noise times SOG across it
            rc = _rotation(cog)
            rv = rc @ np.diag([s["sog_mps"] ** 2, (s["cog_rad"] * sog) ** 2 + s["sog_mps"] ** 2]) @ rc.T
            rows += [hv[0], hv[1]]
            zs += [float(vel[0]), float(vel[1])]
            return rows, zs, var, rv
        return rows, zs, var, None

    def _track_wave(self, dt: float) -> None:
        """Encounter period from the up-crossings of the wave state (with a hysteresis of 0.3 RMS,
        so noise about zero is not a crossing); its RMS for `sea_state`."""
        psiw = float(self.kf.x[_PSIW])
        a = dt / (60.0 + dt)
        self._wave_ms += a * (psiw * psiw - self._wave_ms)
        h = 0.3 * math.sqrt(self._wave_ms)
        if psiw < -h:
            self._wave_sign = -1.0  # armed: below the band
        elif psiw > h and self._wave_sign < 0:
            self._wave_sign = 1.0
            if self._wave_upcross is not None:
                period = self._t - self._wave_upcross
                lo, hi = _WAVE_PERIOD_BOUNDS_S
                if lo <= period <= hi:
                    self.wave_period_s += 0.05 * (period - self.wave_period_s)
            self._wave_upcross = self._t

    def sea_state(self) -> dict:
        """The wave part as estimated: heading RMS (rad) and encounter period (s); zeros without it."""
        if not self.config.wave_filter:
            return {"wave_heading_rms_rad": 0.0, "wave_period_s": 0.0}
        return {"wave_heading_rms_rad": math.sqrt(self._wave_ms), "wave_period_s": self.wave_period_s}

    def update(self, meas: Measurements) -> NavState:
        validate_measurements(meas)
        t = float(meas.t)
        fix_t = t if meas.fix_t is None else float(meas.fix_t)
        sog, cog = _finite_or_none(meas.sog_mps), _finite_or_none(meas.cog_rad)
        vel = velocity_from_sog_cog(sog, cog) if sog is not None and cog is not None else None
        rot = _finite_or_none(meas.yaw_rate_radps)
        heading_t = t if meas.heading_t is None else float(meas.heading_t)
        heading_age = max(0.0, t - heading_t)
        age = max(0.0, t - fix_t) + self.config.gnss_latency_s
        psi = wrap_2pi(meas.heading_rad)
        if self.kf is None:
            north, east = to_local(meas.lat_deg, meas.lon_deg, self.origin)
            back = np.array(vel) * age if vel is not None else np.zeros(2)
            self._start(t, north + back[0], east + back[1], psi, rot, vel)
            self._fix_t, self._heading_t = fix_t, heading_t
            self.stats["gnss_fixes"] += 1
        else:
            dt = t - self._t
            if dt > 0:
                self._predict(dt, _finite_or_none(meas.rudder_rad))
                self._t = t
            rows, z, var = [], [], []
            if heading_t > self._heading_t:  # a stale heading repeated adds nothing
                self._heading_t = heading_t
                rows, z, var = self._heading_rows(psi, rot, heading_age)
            rv = None
            if fix_t > self._fix_t:
                self._fix_t = fix_t
                north, east = to_local(meas.lat_deg, meas.lon_deg, self.origin)
                fr, fz, fvar, rv = self._fix_rows(t, north, east, vel, age)
                rows, z, var = rows + fr, z + fz, var + fvar
            if rows:
                r = np.diag(var + ([0.0, 0.0] if rv is not None else []))
                if rv is not None:
                    r[-2:, -2:] = rv
                self.kf.update(np.array(z), R=r, H=np.array(rows))
            if self.config.wave_filter and dt > 0:
                self._track_wave(dt)
        x = self.kf.x
        psi_lf = float(x[_PSI])
        north, east = float(x[_N[0]]), float(x[_N[1]])
        tau = self.config.position_smoothing_s if self.config.gnss_position_noise_m > 0 else 0.0
        if not (tau > 0 and self._out is not None and t > self._out[0]):
            vn, ve = _rotation(psi_lf) @ x[_U:_VG + 1]
            uv = x[_U:_VG + 1].copy()
        else:
            # a fix's correction spread over tau instead of stepping the cross-track error and its rate
            # at the fix rate: the ground velocity in the heading frame through a low-pass (a turn
            # rotates it with the heading, no lag), the position complementary (the smoothed velocity
            # carries the motion, the filter's position trims it)
            dt = t - self._out[0]
            a = dt / (tau + dt)
            uv = self._out[3] + a * (x[_U:_VG + 1] - self._out[3])
            vn, ve = _rotation(psi_lf) @ uv
            on, oe = self._out[1] + vn * dt, self._out[2] + ve * dt
            north, east = on + a * (north - on), oe + a * (east - oe)
        self._out = (t, north, east, uv)
        return frozen_record(NavState, dict(t=t, north_m=north, east_m=east, heading_rad=wrap_2pi(psi_lf),
                                            yaw_rate_radps=float(x[_R]), vn_mps=float(vn), ve_mps=float(ve),
                                            rudder_rad=_finite_or_none(meas.rudder_rad),
                                            rpm=_finite_or_none(meas.rpm), velocity_measured=vel is not None,
                                            yaw_rate_measured=rot is not None,
                                            heading_wave_rad=float(x[_PSIW]) if self.config.wave_filter else 0.0))


def make_navigation(origin: GeoOrigin, config: NavigationConfig | None = None, velocity_tau_s: float = 2.0,
                    yaw_rate_tau_s: float = 1.0):
    """The estimator `config.filter` names: NavigationFilter ("kalman") or NavigationEstimator ("lowpass")."""
    config = config if config is not None else NavigationConfig()
    if config.filter == "lowpass":
        return NavigationEstimator(origin, velocity_tau_s, yaw_rate_tau_s)
    return NavigationFilter(origin, config)
