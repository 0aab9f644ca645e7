"""The autopilot as one pure object: `Autopilot(config).step(measurements) -> Setpoints`.

One tick: Measurements -> `NavigationFilter` (Kalman filter; local NED state) -> `LosGuidance` (active leg, XTE,
LOS heading, wheel-over) -> rudder controller (SMC, LOS + PID or ILOS + PID, all with the interface
`step(nav, guidance, dt) -> rudder order rad`) and `SpeedController` -> Setpoints. No I/O and no clock:
time comes in `Measurements.t`. The in-process bench loop and the autopilot process call the same
`step`.

Modes (`autopilot.modes.ModeMachine`): STANDBY gives no order (`Setpoints.orders` False: the
rudder field says midships and the RPM field the last order, for reporting only); HEADING holds the
set heading with the PID heading loop (`HeadingPid`, the [controller.pid] gains, whatever the track
controller); TRACK steers the active route with the configured controller; NAV steers the leg set by
`set_leg` with the same controller. The operator's requests are methods (`engage`, `standby`,
`set_mode`, `set_heading`, `activate_route`, `clear_route`, `set_leg`, `set_speed`,
`set_parameter`), each answering a `ModeEvent`; the configuration's operator timeline
(`AutopilotConfig.operator`, a scenario's `[[operator]]`) is applied by `step` at the first tick at or
after each action's time, so every clock mode runs it the same way. The events of a tick (requests
since the last tick, timeline, fall-backs) are in `Setpoints.mode_events`.

Each tick first asks `autopilot.alarms.Supervisor` about the measurements' age (`heading_t`,
`fix_t`): with the heading lost the machine falls back to STANDBY and that tick orders rudder midships
with the last RPM order held (`orders` True once, then nothing: the helm holds the rudder); with the
position lost the navigation dead-reckons (it always carries the last fix forward), and once the fix
is `position_fallback_s` old TRACK and NAV fall back to HEADING on the present heading. A chart
plotter's leg (`set_leg`, from `autopilot.plotter`) is stamped with the time it was last given: older
than `plotter_timeout_s` the supervisor alerts ``plotter_lost`` and NAV is refused, older than
`plotter_fallback_s` NAV falls back to HEADING. None returns by itself. After the control step the
supervisor's `monitor` watches the track-control alerts (off track, steering failure, ...;
`autopilot.alarms`), and while `steering_failure` is active the rudder order is held within the jam
(`Supervisor.limit_rudder`). The alert events of the tick (state changes, repeats, and the
acknowledgements since the last tick: `acknowledge`) are in `Setpoints.alerts`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from hil.wire.geodesy import GeoOrigin

from autopilot.alarms import (ALERTS, AlertLimits, AlertSpec, Supervisor, TrackFacts, frozen_record, timed_out,
                              validate_timeout)
from autopilot.guidance import GuidanceConfig, GuidanceOutput, LosGuidance, validate_route
from autopilot.ilos import IlosController, IlosGains
from autopilot.navigation import Measurements, NavigationConfig, NavState, Plausibility, make_navigation
from autopilot.modes import HEADING, MODES, NAV, OPERATOR, STANDBY, TRACK, Facts, ModeEvent, ModeMachine
from autopilot.pid import HeadingPid, LosPidController, PidGains
from autopilot.sources import SourcePolicy
from autopilot.smc import SlidingModeController, SmcGains
from autopilot.speed import SpeedController, SpeedOrder
from autopilot.weather import RudderWeather

CONTROLLER_KINDS = ("smc", "pid", "ilos")
# the last waypoint is reached this many declared fix sigmas inside its circle (0 on ideal sensors)
ARRIVAL_MARGIN_SIGMAS = 3.0


@dataclass(frozen=True)
class AutopilotConfig:
    waypoints_ne_m: tuple  # ((north, east), ...): point 0 starts the first leg
    origin: GeoOrigin
    lpp_m: float
    rudder_limit_rad: float
    rpm_max: float
    speed: SpeedOrder
    controller: str = "smc"
    smc: SmcGains = field(default_factory=SmcGains)
    pid: PidGains = field(default_factory=PidGains)
    ilos: IlosGains = field(default_factory=IlosGains)
    switch_radius_lpp: float = 1.0  # eq. 19, n = 1
    los_radius_lpp: float = 1.0  # eq. 19, same n in the paper
    wheel_over: bool = False
    turn_radius_m: float | None = None
    wheel_over_lag_s: float = 0.0
    course_change_indication_s: float = 60.0
    control_period_s: float = 0.1
    velocity_tau_s: float = 2.0
    yaw_rate_tau_s: float = 1.0
    heading_timeout_s: float | None = 2.0  # heading older than this: rudder midships (None: never)
    position_timeout_s: float | None = 5.0  # fix older than this: dead reckoning alert (None: never)
    heading_monitor_deg: float | None = 5.0  # two heading sources further apart than this: alert (None: never)
    heading_monitor_delay_s: float = 5.0  # ... for at least this long
    alerts: AlertLimits = field(default_factory=AlertLimits)  # the track-control alerts' limits (autopilot.alarms)
    rudder_rate_radps: float | None = None  # the steering gear's rated rate (the steering monitor's model)
    sources: SourcePolicy = field(default_factory=SourcePolicy)  # whom the process believes (autopilot.sources)
    navigation: NavigationConfig = field(default_factory=NavigationConfig)
    position_fallback_s: float | None = 30.0  # fix older than this: TRACK/NAV -> HEADING (None: never)
    plotter_timeout_s: float | None = 5.0  # plotter's leg older than this: alert, NAV refused (None: never)
    plotter_fallback_s: float | None = 10.0  # ... older than this: NAV -> HEADING (None: never)
    start_mode: str = TRACK  # autopilot.modes.MODES
    operator: tuple = ()  # hil.wire.scenario.OperatorAction, by time: the operator timeline

    def __post_init__(self):
        object.__setattr__(self, "waypoints_ne_m", validate_route(self.waypoints_ne_m))
        for name in ("heading_timeout_s", "position_timeout_s", "position_fallback_s", "plotter_timeout_s",
                     "plotter_fallback_s"):
            object.__setattr__(self, name, validate_timeout(name, getattr(self, name)))
        if self.start_mode not in MODES:
            raise ValueError(f"start_mode must be one of {MODES}, got {self.start_mode!r}")
        object.__setattr__(self, "operator", tuple(sorted(self.operator, key=lambda a: a.t_s)))
        if self.controller not in CONTROLLER_KINDS:
            raise ValueError(f"controller must be one of {CONTROLLER_KINDS}, got {self.controller!r}")
        for name in ("lpp_m", "rudder_limit_rad", "rpm_max", "switch_radius_lpp", "los_radius_lpp",
                     "control_period_s"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be a positive number, got {value!r}")

    def guidance_config(self) -> GuidanceConfig:
        return GuidanceConfig(switch_radius_m=self.switch_radius_lpp * self.lpp_m,
                              los_radius_m=self.los_radius_lpp * self.lpp_m, wheel_over=self.wheel_over,
                              turn_radius_m=self.turn_radius_m, wheel_over_lag_s=self.wheel_over_lag_s,
                              course_change_indication_s=self.course_change_indication_s,
                              arrival_margin_m=ARRIVAL_MARGIN_SIGMAS * self.navigation.gnss_position_noise_m)


@dataclass(frozen=True)
class Setpoints:
    t: float
    rudder_order_rad: float
    rpm_order: float
    xte_m: float
    wp_index: int
    reached: bool
    psi_d_rad: float  # the controller's heading order (LOS, ILOS) or the LOS heading (SMC)
    track_course_rad: float
    along_track_m: float = 0.0
    distance_to_wp_m: float = 0.0
    course_change_warning: bool = False
    time_to_wheel_over_s: float = math.inf
    heading_lost: bool = False  # fall-back in force: rudder midships, RPM held
    position_lost: bool = False  # fall-back in force: dead reckoning
    plotter_lost: bool = False  # the chart plotter's leg is stale (alert plotter_lost)
    alerts: tuple = ()  # autopilot.alarms.AlertEvent raised or cleared at this tick
    mode: str = TRACK  # autopilot.modes: the mode in force after this tick
    orders: bool = True  # False: no rudder or RPM order (STANDBY: the helm steers)
    mode_events: tuple = ()  # autopilot.modes.ModeEvent since the last tick (requests, timeline, fall-backs)
    set_heading_rad: float | None = None  # HEADING mode's set heading
    route_len: int = 0  # waypoints in the active route (0: none)


def last_input_t(meas: Measurements) -> float:
    """The newest time anything came from the plant (heading, fix, rudder, shaft): the heading or the
    fix stamped None count as measured now."""
    t = meas.t
    times = [t if meas.heading_t is None else meas.heading_t, t if meas.fix_t is None else meas.fix_t]
    if meas.rudder_t is not None:
        times.append(meas.rudder_t)
    if meas.rpm_t is not None:
        times.append(meas.rpm_t)
    return max(times)


def make_controller(config: AutopilotConfig):
    if config.controller == "smc":
        return SlidingModeController(config.smc, config.rudder_limit_rad)
    if config.controller == "pid":
        return LosPidController(config.pid, config.rudder_limit_rad)
    return IlosController(config.ilos, config.rudder_limit_rad, config.lpp_m)


def make_weather(config: AutopilotConfig) -> RudderWeather | None:
    """The rudder order's weather adjustment (`autopilot.weather`): only when the `[navigation]` table
    declares sensor noise and its dead band is on (None: the controller's order passes unchanged)."""
    n = config.navigation
    if not (n.declared and n.weather_deadband_sigmas > 0 and n.weather_deadband_max_deg > 0):
        return None
    return RudderWeather(n.weather_deadband_sigmas, n.weather_deadband_max_deg, config.rudder_limit_rad)


class Autopilot:
    def __init__(self, config: AutopilotConfig):
        self.config = config
        self.navigation = make_navigation(config.origin, config.navigation, config.velocity_tau_s, config.yaw_rate_tau_s)
        self.plausibility = Plausibility(config.origin, config.navigation)  # before the estimator: what no ship can do
        self.route: tuple | None = config.waypoints_ne_m
        self.guidance: LosGuidance | None = LosGuidance(config.waypoints_ne_m, config.guidance_config())
        self.leg: tuple | None = None  # NAV: ((north, east) origin, (north, east) destination)
        self.leg_guidance: LosGuidance | None = None
        self.controller = make_controller(config)
        self.weather = make_weather(config)
        self.heading_pid = HeadingPid(config.pid, config.rudder_limit_rad)
        self.speed = SpeedController(config.speed, config.rpm_max)
        self.supervisor = Supervisor(config.heading_timeout_s, config.position_timeout_s,
                                     heading_monitor_deg=config.heading_monitor_deg,
                                     heading_monitor_delay_s=config.heading_monitor_delay_s,
                                     plotter_timeout_s=config.plotter_timeout_s,
                                     limits=config.alerts, rudder_rate_radps=config.rudder_rate_radps)
        self.leg_t: float | None = None  # when the plotter last gave (or repeated) the leg
        self.modes = ModeMachine(config.start_mode)
        self._timeline = list(config.operator)
        self._t_last = None
        self._rpm_order: float | None = None
        self._heading_lost = False
        self._fix_age = 0.0
        self.nav: NavState | None = None
        self.controller_order_rad = 0.0
        self.guidance_output: GuidanceOutput | None = None

    # ------------------------------------------------------------------ the operator's requests
    @property
    def mode(self) -> str:
        return self.modes.mode

    def _now(self, t: float | None) -> float:
        return t if t is not None else (self._t_last if self._t_last is not None else 0.0)

    def facts(self) -> Facts:
        """What a mode request depends on, from the last tick."""
        nav = self.nav
        position = (nav is not None and not timed_out(self._fix_age, self.config.position_timeout_s))
        heading = None if nav is None or self._heading_lost else nav.heading_rad
        leg = self.leg is not None and not (self.leg_t is not None and self._t_last is not None and timed_out(
            self._t_last - self.leg_t, self.config.plotter_timeout_s))
        return Facts(has_route=self.route is not None, has_position=position, has_leg=leg, heading_rad=heading)

    def _entered(self, event: ModeEvent) -> ModeEvent:
        """A controller starts afresh in the mode it is entered into (nothing carried from before)."""
        if event.changed:
            if event.mode == HEADING:
                self.heading_pid.reset()
            elif event.mode in (TRACK, NAV):
                self.controller.reset()
        return event

    def engage(self, t: float | None = None) -> ModeEvent:
        return self._entered(self.modes.engage(self._now(t), self.facts()))

    def standby(self, t: float | None = None) -> ModeEvent:
        return self.modes.standby(self._now(t))

    def set_mode(self, mode: str, t: float | None = None) -> ModeEvent:
        return self._entered(self.modes.request(self._now(t), mode, self.facts()))

    def set_heading(self, heading_rad: float, t: float | None = None) -> ModeEvent:
        return self.modes.set_heading(self._now(t), heading_rad)

    def _note(self, t, accepted: bool, text: str, detail: str) -> ModeEvent:
        m = self.modes
        event = ModeEvent(t=self._now(t), previous=m.mode, mode=m.mode, cause=OPERATOR, accepted=accepted,
                          text=text[:50], detail=detail)
        m.events.append(event)
        return event

    def activate_route(self, waypoints_ne_m, current: int = 1, t: float | None = None) -> ModeEvent:
        """A new active route (point 0 starts the first leg), steered from waypoint `current` (the leg
        current-1 -> current); in TRACK at once, the controller started afresh. A bad route is refused
        and the old one stays."""
        try:
            route = validate_route(waypoints_ne_m)
            current = int(current)
            if not 1 <= current <= len(route) - 1:
                raise ValueError(f"current waypoint {current} not in 1..{len(route) - 1}")
        except (ValueError, TypeError) as exc:
            return self._note(t, False, "Route refused", f"route refused ({exc}); the old route stays active")
        guidance = LosGuidance(route, self.config.guidance_config())
        guidance.wp_index = current
        self.route, self.guidance = route, guidance
        if self.mode == TRACK:
            self.controller.reset()
        return self._note(t, True, f"Route: {len(route)} waypoints, to {current}",
                          f"route of {len(route)} waypoints active, steering to waypoint {current}")

    def set_current(self, current: int, t: float | None = None) -> ModeEvent:
        """Steer the active route from waypoint `current` (the leg current-1 -> current)."""
        if self.route is None:
            return self._note(t, False, "Waypoint refused: no route", "set current waypoint refused: no route")
        return self.activate_route(self.route, current, t)

    def clear_route(self, t: float | None = None) -> ModeEvent:
        """No route: TRACK falls back to HEADING on the present heading first (nothing to follow)."""
        if self.mode == TRACK:
            facts = self.facts()
            if facts.heading_rad is None:
                self.modes.standby(self._now(t))
            else:
                self._entered(self.modes.request(self._now(t), HEADING, facts))
        self.route = self.guidance = None
        return self._note(t, True, "Route cleared", "route cleared")

    def set_leg(self, origin_ne_m, destination_ne_m, t: float | None = None) -> ModeEvent:
        """The leg NAV steers (a chart plotter's origin and destination waypoints, NED metres), stamped
        `t`. A plotter repeats its leg about once a second: the same leg again only refreshes the
        stamp, and its event is not recorded (no STATUSTEXT a second)."""
        try:
            leg = validate_route((origin_ne_m, destination_ne_m))
        except (ValueError, TypeError) as exc:
            return self._note(t, False, "Leg refused", f"leg refused ({exc})")
        self.leg_t = self._now(t)
        if leg == self.leg:
            m = self.modes
            return ModeEvent(t=self.leg_t, previous=m.mode, mode=m.mode, cause=OPERATOR, accepted=True,
                             text="Leg refreshed", detail="leg refreshed")
        self.leg, self.leg_guidance = leg, LosGuidance(leg, self.config.guidance_config())
        if self.mode == NAV:
            self.controller.reset()
        return self._note(t, True, "Leg set", f"leg ({leg[0][0]:.0f}, {leg[0][1]:.0f}) -> "
                                              f"({leg[1][0]:.0f}, {leg[1][1]:.0f}) m north, east")

    def set_speed(self, speed_mps: float, t: float | None = None) -> ModeEvent:
        """A new speed over ground to hold (MAV_CMD_DO_CHANGE_SPEED). A fixed-RPM order becomes a speed
        order whose feedforward is the present RPM order scaled by new speed / present SOG."""
        o = self.speed.order
        if not (isinstance(speed_mps, (int, float)) and math.isfinite(speed_mps) and 0 < speed_mps <= 30.0):
            return self._note(t, False, "Speed refused", f"speed {speed_mps!r} m/s refused: expected 0 < v <= 30")
        if o.mode == "speed":
            ff = o.feedforward_rpm * speed_mps / o.setpoint_mps
        else:
            sog = self.nav.sog_mps if self.nav is not None else 0.0
            if sog < 0.5:
                return self._note(t, False, "Speed refused: ship not moving",
                                  "speed refused: a fixed rpm order and no way on to scale it by")
            ff = (self._rpm_order if self._rpm_order is not None else o.rpm) * speed_mps / sog
        if not ff <= self.config.rpm_max:
            return self._note(t, False, "Speed refused: over the shaft limit",
                              f"speed {speed_mps:.1f} m/s refused: it needs {ff:.0f} rpm, over the shaft limit")
        self.speed.order = SpeedOrder(mode="speed", setpoint_mps=float(speed_mps), feedforward_rpm=ff,
                                      kp_rpm_per_mps=o.kp_rpm_per_mps, ki_rpm_per_m=o.ki_rpm_per_m)
        return self._note(t, True, f"Speed {speed_mps:.1f} m/s", f"speed order {speed_mps:.2f} m/s")

    def set_parameter(self, name: str, value: float, t: float | None = None) -> ModeEvent:
        """A tuning parameter of `autopilot.params.PARAMS`; the next tick uses it. Unknown names and
        values out of range are refused, the value in force stays."""
        from autopilot import params

        reason = params.apply(self, name, value)
        if reason:
            return self._note(t, False, f"Param {name} refused"[:50], f"parameter {name} = {value!r} refused: {reason}")
        return self._note(t, True, f"Param {name} = {value:g}"[:50], f"parameter {name} = {value:g}")

    def reconfigure(self, config: AutopilotConfig) -> None:
        """A new configuration in force from the next tick (a parameter changed): gains, radii and
        timeouts reach the running controllers, guidance and supervisor; their state stays."""
        self.config = config
        c = self.controller
        if isinstance(c, SlidingModeController):
            c.gains = config.smc
        elif isinstance(c, LosPidController):
            c.pid.gains = config.pid
        else:
            c.gains, c.pid.gains, c.lookahead = config.ilos, config.ilos.pid, config.ilos.lookahead_lpp * config.lpp_m
        self.heading_pid.gains = config.pid
        for guidance in (self.guidance, self.leg_guidance):
            if guidance is not None:
                guidance.config = config.guidance_config()
        self.supervisor.heading_timeout_s = config.heading_timeout_s
        self.supervisor.position_timeout_s = config.position_timeout_s
        self.supervisor.plotter_timeout_s = config.plotter_timeout_s
        self.supervisor.limits = config.alerts

    def acknowledge(self, alert_id: str | None = None, t: float | None = None) -> tuple:
        """The operator acknowledges an alert (None: every alert waiting for one; an id not waiting:
        nothing): the IEC 62923 state changes, also in the next tick's `Setpoints.alerts`."""
        return self.supervisor.acknowledge(self._now(t), alert_id)

    def apply(self, action, t: float | None = None) -> ModeEvent:
        """One operator action (`hil.wire.scenario.OperatorAction`)."""
        kind = action.action
        if kind == "engage":
            return self.engage(t)
        if kind == "standby":
            return self.standby(t)
        if kind == "mode":
            return self.set_mode(action.mode, t)
        if kind == "set_heading":
            return self.set_heading(math.radians(action.heading_deg), t)
        if kind == "activate_route":
            return self.activate_route(action.waypoints_ne_m, action.current, t)
        if kind == "set_speed":
            return self.set_speed(action.speed_mps, t)
        if kind == "set_parameter":
            return self.set_parameter(action.name, action.value, t)
        return self._note(t, False, f"Action refused: {kind}"[:50], f"operator action {kind!r} refused: unknown")

    # ------------------------------------------------------------------ the tick
    def _navigation_alerts(self) -> tuple:
        """The navigation filter's conditions (gnss_rejected), through the supervisor's states."""
        events: tuple = ()
        for e in self.navigation.take_alerts():
            spec = ALERTS.get(e.id) or AlertSpec(e.id, e.severity, e.text[:50], e.text[:50])
            events += self.supervisor.condition(e.t, spec, e.active, e.detail)
        return events

    def step(self, meas: Measurements) -> Setpoints:
        meas = self.plausibility.screen(meas)  # implausible values out, counted; a refused fix ages
        nav = self.navigation.update(meas)
        sup = self.supervisor.update(nav.t, meas.heading_t, meas.fix_t, heading=meas.heading_rad,
                                     heading_secondary=meas.heading_secondary_rad,
                                     heading_secondary_t=meas.heading_secondary_t, leg_t=self.leg_t)
        self.nav, self._heading_lost = nav, sup.heading_lost
        self._fix_age = nav.t - (nav.t if meas.fix_t is None else meas.fix_t)
        if self._t_last is None or not nav.t > self._t_last:
            dt = self.config.control_period_s
        else:
            dt = nav.t - self._t_last
        self._t_last = nav.t
        while self._timeline and self._timeline[0].t_s <= nav.t + 1e-9:
            self.apply(self._timeline.pop(0), nav.t)
        was = self.modes.mode
        fallback = timed_out(self._fix_age, self.config.position_fallback_s)
        leg_fallback = self.leg_t is not None and timed_out(nav.t - self.leg_t, self.config.plotter_fallback_s)
        for event in self.modes.supervise(nav.t, sup.heading_lost, fallback,
                                          None if sup.heading_lost else nav.heading_rad, leg_fallback):
            self._entered(event)
        mode = self.modes.mode
        sog = nav.sog_mps  # a property (a hypot): asked once
        g = self.guidance.update(nav.north_m, nav.east_m, sog) if self.guidance is not None else None
        orders = True
        psi_d = None
        if mode == STANDBY:
            # no order: the helm steers; the tick the heading is lost takes the gear midships once
            # (steering on a stale heading would turn the ship blind), the engine as it was
            orders = was != STANDBY
            rudder = 0.0
            rpm = self._rpm_order if self._rpm_order is not None else self.speed.step(sog, dt, nav.yaw_rate_radps)
        elif mode == HEADING:
            psi_d = self.modes.set_heading_rad
            rudder = self.supervisor.limit_rudder(self.heading_pid.update(psi_d, nav.heading_rad, nav.yaw_rate_radps, dt))
            rpm = self.speed.step(sog, dt, nav.yaw_rate_radps)
        else:
            steer = g if mode == TRACK else self.leg_guidance.update(nav.north_m, nav.east_m, sog)
            rudder = self.supervisor.limit_rudder(self.controller.step(nav, steer, dt))
            rpm = self.speed.step(sog, dt, nav.yaw_rate_radps)
            psi_d = getattr(self.controller, "psi_d", None)
            if psi_d is None:
                psi_d = steer.psi_d_rad
            if mode == NAV:
                g = steer
        self.controller_order_rad = rudder  # before the weather adjustment, for logs and tests
        if self.weather is not None:
            if mode == STANDBY:
                self.weather.reset()
            else:
                rudder = self.weather.step(rudder, dt, nav.yaw_rate_radps)
        self._rpm_order = rpm
        self.nav, self.guidance_output = nav, g
        heading_order = psi_d
        if psi_d is None:
            psi_d = g.psi_d_rad if g is not None else nav.heading_rad
        alerts = sup.events + self._navigation_alerts() + self.supervisor.monitor(frozen_record(TrackFacts, dict(
            t=nav.t, mode=mode, orders=orders and mode != STANDBY, heading_rad=nav.heading_rad,
            heading_order_rad=heading_order, xte_m=g.xte_m if g is not None else None,
            track_course_rad=g.track_course_rad if g is not None else None, sog_mps=sog,
            rudder_order_rad=rudder, rudder_rad=meas.rudder_rad, rudder_t=meas.rudder_t, rpm_order=rpm,
            rpm=meas.rpm, rpm_t=meas.rpm_t, wheel_over=g is not None and g.course_change_warning,
            leg_switched=g is not None and g.switched,
            end_of_track=g is not None and g.reached, last_input_t=last_input_t(meas))))
        return frozen_record(Setpoints, dict(t=nav.t, rudder_order_rad=rudder, rpm_order=rpm,
                                             xte_m=g.xte_m if g is not None else 0.0,
                                             wp_index=g.wp_index if g is not None else 0,
                                             reached=g.reached if g is not None else False, psi_d_rad=psi_d,
                                             track_course_rad=g.track_course_rad if g is not None else nav.heading_rad,
                                             along_track_m=g.along_track_m if g is not None else 0.0,
                                             distance_to_wp_m=g.distance_to_wp_m if g is not None else 0.0,
                                             course_change_warning=g.course_change_warning if g is not None else False,
                                             time_to_wheel_over_s=g.time_to_wheel_over_s if g is not None else math.inf,
                                             heading_lost=sup.heading_lost, position_lost=sup.position_lost,
                                             plotter_lost=sup.plotter_lost,
                                             alerts=alerts,
                                             mode=mode, orders=orders, mode_events=self.modes.take_events(),
                                             set_heading_rad=self.modes.set_heading_rad if mode == HEADING else None,
                                             route_len=len(self.route) if self.route is not None else 0))
