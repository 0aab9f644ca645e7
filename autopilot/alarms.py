"""The autopilot's alerts and the safety fall-backs they announce, pure: the alert set of a track
control system (IEC 62065, IMO MSC.74(69) Annex 2) with the IEC 62923 alert states, driven by the
timestamps of the measurements, with no I/O and no clock. `autopilot.core.Autopilot.step` runs it on
every tick (`Supervisor.update` before the control step: the fall-backs; `Supervisor.monitor` after
it: the track-control alerts), so the two-process autopilot, the in-process bench loop and the unit
tests all make the same decisions; the process shell only reports the events (stderr, STATUSTEXT,
NMEA 2000 126983/126985) and passes in the acknowledgements (`Autopilot.acknowledge`).

Alerts (`ALERTS`; limits in `AlertLimits`, autopilot parameters `ALRT_*`, docs/faults.md):

| id | severity | raised when |
|---|---|---|
| heading_lost | alarm | the last heading older than `heading_timeout_s` (fall-back: midships, standby) |
| position_lost | warning | the last fix older than `position_timeout_s` (dead reckoning, then HEADING) |
| heading_monitor | warning | two heading sources apart beyond `heading_monitor_deg` for the delay |
| off_track | alarm | TRACK/NAV: abs(XTE) over `off_track_m` |
| off_heading | alarm | engaged: heading away from the heading ordered beyond the limit for the delay |
| course_difference | alarm | TRACK/NAV: heading away from the track course beyond the limit for the delay |
| steering_failure | alarm | the rudder does not follow the order further than the gear's rate explains, or its feedback is lost |
| steering_degraded | warning | the gear answers, but slower than rated: watched at the rate it has (the steering monitor) |
| propulsion_failure | alarm | shaft speed away from the rpm order beyond the limit for the delay, or its feedback lost |
| low_speed | warning | TRACK/NAV: speed over ground under `low_speed_mps` for the delay |
| wheel_over | warning | the early course-change indication before a wheel-over (guidance) |
| end_of_track | warning | the last waypoint reached |
| plant_link_lost | alarm | nothing at all (heading, fix, rudder, shaft) for `plant_link_timeout_s` |
| plotter_lost | warning | a chart plotter's last leg older than `plotter_timeout_s` (then NAV -> HEADING) |
| backup_navigator | alarm | an alarm left unacknowledged for `backup_navigator_s` (escalation) |

`gnss_rejected` (a warning) is the navigation filter's condition, run through the same states.

IEC 62923 states (`AlertMachine`): a condition raised makes an alarm or warning
`active_unacknowledged`; an acknowledgement makes it `active_acknowledged`, and when the condition
goes it is `normal`; a condition gone before the acknowledgement leaves it `rectified_unacknowledged`
until acknowledged (then `normal`), or raised again (`active_unacknowledged`). A caution needs no
acknowledgement: `active` and `normal`. Each `AlertEvent` is one state change, never one per tick;
an alarm still `active_unacknowledged` is announced again every `alarm_repeat_s` (an event with
`repeat` True, the same state: not a state change), and an alarm unacknowledged for
`backup_navigator_s` raises `backup_navigator` (the back-up navigator alarm, MSC.74(69) Annex 2),
which goes when no alarm waits for an acknowledgement any longer. Silencing is not modelled: the
bench has no buzzer.

Fall-backs:

- heading lost: the last heading is older than `heading_timeout_s` (default 2 s). The core's mode
  machine (`autopilot.modes`) falls back to STANDBY, ordering rudder midships once with the last RPM
  held (steering on a stale heading would turn the ship blind). A fresh heading rectifies the alert;
  the pilot stays in standby until the operator engages again.
- position lost: the last GNSS fix is older than `position_timeout_s` (default 5 s). The navigation
  goes on carrying the last fix forward with the last ground velocity (dead reckoning), so steering
  goes on; a fresh fix rectifies it. Past the core's `position_fallback_s` the mode machine drops
  TRACK/NAV to HEADING on the present heading: heading control on the last course (`autopilot.modes`).
- steering failure: the alarm, and the pilot does not fight a jammed rudder into a larger order:
  while `steering_failure` is active the core holds its rudder order within the rudder's angle at
  the alarm plus `steering_limit_deg`, either side (`Supervisor.steering_hold_rad`; with the feedback
  lost, within the order at the alarm). The alarm is rectified when the gear answers again: the
  rudder has moved half the limit from where it stood towards the order (a runaway moving away does
  not answer), or stands within half the limit of the order; the gear is modelled afresh from
  there (at the rate it answered at, when slow: the steering monitor below); the order is free again
  from then on.
- plotter lost: a chart plotter has given a leg (`autopilot.plotter`), and its last leg message is
  older than `plotter_timeout_s` (default 5 s; OpenCPN sends its route sentences about once a
  second): alert `plotter_lost` (a warning). The pilot goes on steering the last leg meanwhile; past
  the core's `plotter_fallback_s` NAV drops to HEADING (`autopilot.modes`). A fresh leg message
  rectifies it; the pilot stays in HEADING until the operator engages NAV again.
- heading monitor: with a second heading source configured (a magnetic compass corrected to true,
  or a second gyro), the two headings differ by more than `heading_monitor_deg` (default 5 deg) for
  at least `heading_monitor_delay_s` (default 5 s), both fresh. Steering goes on on the first source:
  the monitor cannot tell which one is wrong, the navigator can. It is rectified when they agree
  again, or the second source goes quiet.

`off_track` is not watched through a turn: from the leg switch at the wheel-over point (where the
ship is off the new leg by design) until the ship is inside the limit of the new leg, at most
`TURN_GRACE_S` (300 s); nor is `off_heading` in TRACK/NAV meanwhile (the LOS heading leads the turn
by design). `course_difference` watches the turn, with its longer delay.

The steering monitor (`steering_failure`) runs a model of the gear: a rudder moving towards the
order at the gear's rated rate (`AutopilotConfig.rudder_rate_radps`; without one, SOLAS II-1/29's
least: 35 deg on one side to 30 deg on the other in 28 s, 2.32 deg/s). The
model starts from the feedback whenever the feedback is within `steering_limit_deg` of the order;
the alarm needs the order and the feedback apart by more than the limit while the feedback is also
more than the limit from where the rated gear would have brought it, for `steering_delay_s`. A gear
slewing at its rate towards a large order is never a failure; a jammed, slow, silent or runaway gear
is. Rudder feedback older than `rudder_feedback_timeout_s` (after it has been seen) is a failure too.

A slow gear (a pump lost: it answers, at half the rated rate) is raised once, then learned. When
`steering_failure` is rectified because the gear answered and closed on its order, the rate it moved
at is the least-squares slope (`slew_rate`) of the feedback kept since the rudder first lagged (the
delay and the raised time), from the last reading within a tenth of the limit of where it stood
then: a slow gear is timed over seconds of its slew, so noise averages out, and a gear freed after a
jam from when it moved again. A gear slower than rated by more than `GEAR_MARGIN` (seen x 1.25 under
rated) is kept as `gear_rate_radps`; the model then moves at it less the margin (x 0.75), never
under `GEAR_RATE_FLOOR` (a quarter) of rated nor over rated (`model_rate_radps`), and a rudder
between the model and the order takes the model with it (a gear ahead of its model is no failure).
So the slow gear is no longer raised, while a jam is, once the learned model has left the rudder by
the limit, after the delay (a floor keeps that within limit / (floor x rated) + delay: 8.6 s + 5 s at
2.32 deg/s). `steering_degraded` (a warning: no repeat, no back-up navigator) stays active while the
rate is learned; both details name it ("gear slow: 1.2 deg/s of 2.3 rated"). A gear seen slewing
faster than the learned rate x (1 + `GEAR_MARGIN`) over `GEAR_RESTORE_S` (2 s; the slope less three
standard errors, so that noise alone, checked every tick, does not) is rated again and the warning
rectified (a pump back); so is one that answers a later alarm at its rated rate. A feedback that
moves with the order as far from it as before (a bias) closes on nothing and teaches no rate. The
slope's scatter is never taken below the feedback's resolution (`RUDDER_RESOLUTION_RAD`, 0.1 deg:
the coarsest profile's). On a healthy gear nothing of this runs: the model is the rated one.

A timeout or limit of None (0 in the parameters and the file) means never. "Older than" is inclusive:
a heading exactly `heading_timeout_s` old is lost (with a nanosecond tolerance, so 14.9 - 9.9 counts
as 5.0 in floats). Every text is at most 50 characters (MAVLink STATUSTEXT's limit).
"""


from __future__ import annotations

import math
import zlib
from collections import deque
from dataclasses import dataclass, fields

import numpy as np

from hil.wire.angles import wrap_pi

ALARM, WARNING, CAUTION = "alarm", "warning", "caution"
SEVERITIES = (ALARM, WARNING, CAUTION)
CATEGORY_A, CATEGORY_B = "A", "B"  # IEC 62923: A needs the task station's display to decide, B does not
# IEC 62923 alert states; ACTIVE is a caution's (no acknowledgement) and a condition's, as the
# navigation filter reports one (`AlertMachine.set` takes it)
ACTIVE_UNACKNOWLEDGED, ACTIVE_ACKNOWLEDGED = "active_unacknowledged", "active_acknowledged"
RECTIFIED_UNACKNOWLEDGED, NORMAL, ACTIVE = "rectified_unacknowledged", "normal", "active"
STATES = (ACTIVE_UNACKNOWLEDGED, ACTIVE_ACKNOWLEDGED, RECTIFIED_UNACKNOWLEDGED, NORMAL, ACTIVE)
ACTIVE_STATES = (ACTIVE_UNACKNOWLEDGED, ACTIVE_ACKNOWLEDGED, ACTIVE)
_TOLERANCE_S = 1e-9  # ages computed as differences of float times: 14.9 - 9.9 < 5.0
SOLAS_RUDDER_RATE_RADPS = math.radians(65.0 / 28.0)  # SOLAS II-1/29: 35 deg one side to 30 deg the other in 28 s
TURN_GRACE_S = 300.0  # off_track is not watched in a turn longer than this (module doc)
_CLEAR = 0.9  # a limit alert is rectified once back inside 90 % of its limit (no chatter on noise)
# the steering monitor's slow gear (module doc, "The steering monitor")
GEAR_MARGIN = 0.25       # a learned gear modelled 25 % slower than seen; rated again once seen 25 % faster
GEAR_RATE_FLOOR = 0.25   # of the rated rate: the slowest a gear is ever modelled (a jam still caught)
GEAR_RESTORE_S = 2.0     # the slew a learned gear is timed over to see it back at speed (module doc)
RUDDER_RESOLUTION_RAD = math.radians(0.1)  # the coarsest rudder feedback the profiles carry (0.1 deg)
_LEFT_JAM = 0.1          # of the steering limit: the rudder has left where it stood (timed from there)


@dataclass(frozen=True)
class AlertSpec:
    """One kind of alert: its id, severity, the short texts for raised and rectified (<= 50 chars),
    and its IEC 62923 category."""

    id: str
    severity: str
    raised_text: str
    cleared_text: str
    category: str = CATEGORY_A

    def __post_init__(self):
        if self.severity not in SEVERITIES:
            raise ValueError(f"alert {self.id}: severity must be one of {SEVERITIES}, got {self.severity!r}")
        if self.category not in (CATEGORY_A, CATEGORY_B):
            raise ValueError(f"alert {self.id}: category must be A or B, got {self.category!r}")
        for text in (self.raised_text, self.cleared_text):
            if len(text) > 50:
                raise ValueError(f"alert {self.id}: text over 50 characters: {text!r}")


HEADING_LOST = AlertSpec("heading_lost", ALARM, "Heading lost: rudder midships", "Heading back: engage to steer")
POSITION_LOST = AlertSpec("position_lost", WARNING, "Position lost: dead reckoning", "Position back")
HEADING_MONITOR = AlertSpec("heading_monitor", WARNING, "Heading monitor: sources disagree", "Heading sources agree")
OFF_TRACK = AlertSpec("off_track", ALARM, "Off track: XTE over the limit", "Back on track")
OFF_HEADING = AlertSpec("off_heading", ALARM, "Off heading: heading away from order", "Heading on order again")
COURSE_DIFFERENCE = AlertSpec("course_difference", ALARM, "Course difference: heading off track",
                              "Heading along the track again")
STEERING_FAILURE = AlertSpec("steering_failure", ALARM, "Steering failure: rudder not following",
                             "Rudder follows the order again")
STEERING_DEGRADED = AlertSpec("steering_degraded", WARNING, "Steering gear slow: watched at its rate",
                              "Steering gear at its rated rate again")
PROPULSION_FAILURE = AlertSpec("propulsion_failure", ALARM, "Propulsion failure: rpm not following",
                               "Shaft speed follows the order again")
LOW_SPEED = AlertSpec("low_speed", WARNING, "Low speed for track control", "Speed enough for track control")
WHEEL_OVER = AlertSpec("wheel_over", WARNING, "Course change ahead: wheel over", "Course change under way",
                       CATEGORY_B)
END_OF_TRACK = AlertSpec("end_of_track", WARNING, "End of track: last waypoint", "Route active again", CATEGORY_B)
PLANT_LINK_LOST = AlertSpec("plant_link_lost", ALARM, "No data from sensors or steering gear",
                            "Sensor and steering data back")
BACKUP_NAVIGATOR = AlertSpec("backup_navigator", ALARM, "Alarm unacknowledged: back-up navigator",
                             "Alarms acknowledged", CATEGORY_B)
PLOTTER_LOST = AlertSpec("plotter_lost", WARNING, "Plotter lost: no leg from the plotter", "Plotter back: engage NAV to follow")
# raised by the navigation filter (autopilot.navigation.NavigationFilter), run through the Supervisor's states
GNSS_REJECTED = AlertSpec("gnss_rejected", WARNING, "GNSS jumps rejected: filtered position", "GNSS fixes accepted again")
ALERTS = {spec.id: spec for spec in (HEADING_LOST, POSITION_LOST, HEADING_MONITOR, OFF_TRACK, OFF_HEADING,
                                     COURSE_DIFFERENCE, STEERING_FAILURE, STEERING_DEGRADED, PROPULSION_FAILURE,
                                     LOW_SPEED, WHEEL_OVER, END_OF_TRACK, PLANT_LINK_LOST, BACKUP_NAVIGATOR,
                                     PLOTTER_LOST, GNSS_REJECTED)}


def alert_number(alert_id: str) -> int:
    """The alert's number on the wire (NMEA 2000 126983's Alert ID, the ground station's
    acknowledgement): a 16-bit CRC of the id, so every program computes the same without a table."""
    return (zlib.crc32(alert_id.encode("ascii")) & 0xFFFF) or 1


def alert_of_number(number) -> str | None:
    """The alert id a wire number names (None: none of ours)."""
    return next((aid for aid in ALERTS if alert_number(aid) == number), None)


def register(spec: AlertSpec) -> AlertSpec:
    """Add an alert kind raised outside this module (another monitor's); the same spec twice is fine."""
    known = ALERTS.setdefault(spec.id, spec)
    if known != spec:
        raise ValueError(f"alert {spec.id} registered twice with different specs")
    return spec


@dataclass(frozen=True)
class AlertLimits:
    """The limits of the track-control alerts (module doc); None: that alert never. The autopilot
    parameters `ALRT_*` (`autopilot.params`) and the configuration's [alarms] table set them."""

    off_track_m: float | None = 100.0            # abs(XTE) over this in TRACK/NAV
    off_heading_deg: float | None = 20.0         # heading away from the heading ordered beyond this ...
    off_heading_delay_s: float = 60.0            # ... for this long
    course_difference_deg: float | None = 45.0   # heading away from the track course beyond this ...
    course_difference_delay_s: float = 120.0     # ... for this long
    steering_limit_deg: float | None = 5.0       # the rudder further than this from the order (and the model) ...
    steering_delay_s: float = 5.0                # ... for this long
    rudder_feedback_timeout_s: float | None = 2.0  # rudder feedback older than this
    propulsion_limit_rpm: float | None = 10.0    # shaft speed further than this from the order ...
    propulsion_delay_s: float = 30.0             # ... for this long
    shaft_feedback_timeout_s: float | None = 2.0  # shaft speed feedback older than this
    low_speed_mps: float | None = 1.0            # speed over ground under this in TRACK/NAV ...
    low_speed_delay_s: float = 10.0              # ... for this long
    plant_link_timeout_s: float | None = 3.0     # nothing at all from the plant for this long
    alarm_repeat_s: float | None = 30.0          # an unacknowledged alarm announced again this often
    backup_navigator_s: float | None = 60.0      # an alarm unacknowledged this long: back-up navigator alarm

    def __post_init__(self):
        for f in fields(self):
            value = getattr(self, f.name)
            if value is None and "None" in str(f.type):
                continue
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or value < 0:
                raise ValueError(f"alert limit {f.name} must be a number >= 0, got {value!r}")
            if value == 0 and "None" in str(f.type):
                object.__setattr__(self, f.name, None)  # 0 in a file or a parameter: never
            else:
                object.__setattr__(self, f.name, float(value))


@dataclass(frozen=True)
class AlertEvent:
    """One alert state change at time `t` (or, `repeat` True, an unacknowledged alarm announced
    again): `text` is the short text (STATUSTEXT, 126985), `detail` the operator's line (what
    happened and what the autopilot does about it)."""

    t: float
    id: str
    severity: str
    state: str
    text: str
    detail: str
    category: str = CATEGORY_A
    repeat: bool = False

    @property
    def active(self) -> bool:
        """The condition is present (raised, acknowledged or not)."""
        return self.state in ACTIVE_STATES

    def as_record(self) -> dict:
        """The metrics.json `alerts` entry: {t_s, id, severity, state, text}."""
        return {"t_s": round(float(self.t), 3), "id": self.id, "severity": self.severity, "state": self.state,
                "text": self.text}


def alert_records(events) -> list:
    """metrics.json's `alerts`: every state change (repeats left out), in order."""
    return [e.as_record() for e in events if not e.repeat]


class AlertMachine:
    """The IEC 62923 states of every alert (module doc). `set` says a condition, `acknowledge` an
    operator's acknowledgement, `escalate` the repeats and the back-up navigator alarm; each returns
    the events it made."""

    def __init__(self, repeat_s: float | None = 30.0, backup_s: float | None = 60.0):
        self.repeat_s, self.backup_s = repeat_s, backup_s
        self.state: dict[str, str] = {}          # id -> state (absent: normal)
        self.condition: dict[str, bool] = {}
        self.since: dict[str, float] = {}        # id -> when it last became active_unacknowledged
        self.announced: dict[str, float] = {}    # id -> when it was last announced
        self.text: dict[str, tuple] = {}         # id -> (text, detail) last said

    def state_of(self, alert_id: str) -> str:
        return self.state.get(alert_id, NORMAL)

    def _event(self, t, spec: AlertSpec, state: str, text: str, detail: str, repeat=False) -> AlertEvent:
        if not repeat:
            self.state[spec.id] = state
            if state == ACTIVE_UNACKNOWLEDGED:
                self.since[spec.id] = t
        self.announced[spec.id] = t
        self.text[spec.id] = (text, detail)
        return AlertEvent(t=t, id=spec.id, severity=spec.severity, state=state, text=text, detail=detail,
                          category=spec.category, repeat=repeat)

    def set(self, t: float, spec: AlertSpec, condition: bool, detail: str) -> AlertEvent | None:
        """The condition of `spec` at `t`: the event when its state changes, else None."""
        if self.condition.get(spec.id, False) == condition:
            return None
        self.condition[spec.id] = condition
        state = self.state_of(spec.id)
        text = spec.raised_text if condition else spec.cleared_text
        if spec.severity == CAUTION:
            return self._event(t, spec, ACTIVE if condition else NORMAL, text, detail)
        if condition:
            new = ACTIVE_UNACKNOWLEDGED
        else:
            new = NORMAL if state == ACTIVE_ACKNOWLEDGED else RECTIFIED_UNACKNOWLEDGED
        return self._event(t, spec, new, text, detail)

    def acknowledge(self, t: float, alert_id: str | None = None) -> list:
        """Acknowledge `alert_id` (None: every alert waiting for one): the events it made (none when
        nothing waited, or an unknown id)."""
        out = []
        ids = [alert_id] if alert_id is not None else list(self.state)
        for aid in ids:
            spec = ALERTS.get(aid)
            state = self.state_of(aid)
            if spec is None or state not in (ACTIVE_UNACKNOWLEDGED, RECTIFIED_UNACKNOWLEDGED):
                continue
            text, _ = self.text.get(aid, (spec.raised_text, ""))
            if state == ACTIVE_UNACKNOWLEDGED:
                out.append(self._event(t, spec, ACTIVE_ACKNOWLEDGED, text, f"{aid} acknowledged, still active"))
            else:
                out.append(self._event(t, spec, NORMAL, spec.cleared_text, f"{aid} acknowledged, rectified"))
        return out

    def waiting(self) -> list:
        """Alarms waiting for an acknowledgement (active or rectified), the back-up alarm left out."""
        return [aid for aid, state in self.state.items()
                if state in (ACTIVE_UNACKNOWLEDGED, RECTIFIED_UNACKNOWLEDGED)
                and ALERTS[aid].severity == ALARM and aid != BACKUP_NAVIGATOR.id]

    def escalate(self, t: float, repeats: bool = True) -> list:
        """The repeats due at `t` (with `repeats`) and the back-up navigator alarm (module doc)."""
        out = []
        if repeats and self.repeat_s is not None:
            for aid, state in self.state.items():
                if (state == ACTIVE_UNACKNOWLEDGED and ALERTS[aid].severity == ALARM
                        and t - self.announced[aid] >= self.repeat_s - _TOLERANCE_S):
                    text, detail = self.text[aid]
                    out.append(self._event(t, ALERTS[aid], state, text, detail, repeat=True))
        if self.backup_s is not None:
            waiting = self.waiting()
            late = [aid for aid in waiting
                    if self.state[aid] == ACTIVE_UNACKNOWLEDGED
                    and t - self.since[aid] >= self.backup_s - _TOLERANCE_S]
            if late and not self.condition.get(BACKUP_NAVIGATOR.id):
                out.append(self.set(t, BACKUP_NAVIGATOR, True,
                                    f"{', '.join(late)} unacknowledged for {self.backup_s:.0f} s: "
                                    "calling the back-up navigator"))
            elif not waiting and self.condition.get(BACKUP_NAVIGATOR.id):
                out.append(self.set(t, BACKUP_NAVIGATOR, False, "no alarm waits for an acknowledgement"))
        return out


@dataclass(frozen=True)
class Supervision:
    """What the supervisor decided for one tick: the fall-backs in force and the alert events."""

    heading_lost: bool = False   # rudder midships, RPM held
    position_lost: bool = False  # dead reckoning from the last fix
    plotter_lost: bool = False   # the plotter's leg is stale
    events: tuple = ()           # AlertEvent, in the order they happened


_new = object.__new__


def frozen_record(cls, values: dict):
    """An instance of the frozen dataclass `cls` with every field in `values` (a class without
    `__post_init__` or default factories): the fields written at once rather than by the generated
    `__init__`'s one `object.__setattr__` per field, an instance equal to `cls(**values)`. The tick
    builds its records so (`TrackFacts`, `autopilot.core.Setpoints`, `autopilot.navigation.NavState`,
    `autopilot.guidance.GuidanceOutput`, about a dozen to twenty fields each), and the in-process
    bench its `Measurements`."""
    obj = _new(cls)
    obj.__dict__.update(values)
    return obj


@dataclass(frozen=True)
class TrackFacts:
    """What the track-control alerts watch at one tick, after the control step (`Supervisor.monitor`)."""

    t: float
    mode: str                       # autopilot.modes: standby, heading, track, nav
    orders: bool                    # an order given this tick (False: the helm steers)
    heading_rad: float
    heading_order_rad: float | None = None  # the heading the pilot steers to (set heading, LOS heading)
    xte_m: float | None = None
    track_course_rad: float | None = None
    sog_mps: float | None = None
    rudder_order_rad: float | None = None
    rudder_rad: float | None = None
    rudder_t: float | None = None   # when the rudder feedback was measured (None: at t)
    rpm_order: float | None = None
    rpm: float | None = None
    rpm_t: float | None = None      # when the shaft speed was measured (None: at t)
    wheel_over: bool = False        # guidance's early course-change indication
    leg_switched: bool = False      # the active leg changed at this tick (a turn begins)
    end_of_track: bool = False      # the last waypoint reached
    last_input_t: float | None = None  # the newest of every plant input's time (None: at t)


def validate_timeout(name: str, value) -> float | None:
    """A timeout in seconds: None (never) or a positive finite number."""
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not (math.isfinite(value) and value > 0):
        raise ValueError(f"{name} must be None (never) or a positive number of seconds, got {value!r}")
    return float(value)


def timed_out(age_s: float, timeout_s: float | None) -> bool:
    """True when something `age_s` old has passed `timeout_s` (inclusive; None: never)."""
    return timeout_s is not None and age_s >= timeout_s - _TOLERANCE_S


def slew_rate(samples) -> tuple[float, float]:
    """The least-squares slope (rad/s) of rudder feedback `samples` [(t, angle), ...] (at least three
    times, not all the same) and its standard error; the scatter about the line is never taken
    below the feedback's resolution (`RUDDER_RESOLUTION_RAD`: a quantised reading is that
    uncertain even when it does not scatter)."""
    t, x = np.asarray(samples, dtype=float).T
    t = t - t.mean()
    x = x - x.mean()
    sxx = float(t @ t)
    slope = float(t @ x) / sxx
    resid = x - slope * t
    sigma = max(math.sqrt(float(resid @ resid) / (len(t) - 2)), RUDDER_RESOLUTION_RAD / math.sqrt(12.0))
    return slope, sigma / math.sqrt(sxx)


class _Delay:
    """A condition that must hold for a delay: `hold(t, cond, delay)` True once it has held `delay`."""

    def __init__(self):
        self.since: float | None = None

    def hold(self, t: float, cond: bool, delay_s: float) -> bool:
        if not cond:
            self.since = None
            return False
        if self.since is None:
            self.since = t
        return t - self.since >= delay_s - _TOLERANCE_S


class Supervisor:
    """The fall-back and alert machine (module doc): `update` before the control step, `monitor`
    after it, `acknowledge` from the operator; `take_events` the events not yet returned by either
    (acknowledgements between ticks)."""

    def __init__(self, heading_timeout_s: float | None = 2.0, position_timeout_s: float | None = 5.0, *,
                 heading_monitor_deg: float | None = 5.0, heading_monitor_delay_s: float = 5.0,
                 plotter_timeout_s: float | None = 5.0, limits: AlertLimits | None = None,
                 rudder_rate_radps: float | None = None):
        self.heading_timeout_s = validate_timeout("heading_timeout_s", heading_timeout_s)
        self.position_timeout_s = validate_timeout("position_timeout_s", position_timeout_s)
        self.plotter_timeout_s = validate_timeout("plotter_timeout_s", plotter_timeout_s)
        self.heading_monitor_rad = (None if heading_monitor_deg is None
                                    else math.radians(validate_timeout("heading_monitor_deg", heading_monitor_deg)))
        if not (math.isfinite(heading_monitor_delay_s) and heading_monitor_delay_s >= 0):
            raise ValueError(f"heading_monitor_delay_s must be >= 0, got {heading_monitor_delay_s!r}")
        self.heading_monitor_delay_s = float(heading_monitor_delay_s)
        self.rudder_rate_radps = rudder_rate_radps
        self.machine = AlertMachine()
        self.limits = limits if limits is not None else AlertLimits()
        self.active: dict[str, bool] = {alert_id: False for alert_id in ALERTS}  # the conditions
        self._disagree_since: float | None = None  # when the two headings last began to differ
        self._pending: list = []  # events made between ticks (acknowledgements)
        self._delays = {name: _Delay() for name in ("off_heading", "course_difference", "steering",
                                                    "propulsion", "low_speed")}
        self._gear_model: float | None = None  # where the rated gear would have the rudder (module doc)
        self._monitor_t: float | None = None
        self._track_armed_t: float | None = None  # off_track watched again after a turn (None: armed)
        self.steering_hold_rad: float | None = None  # the order's bound while steering_failure is active
        self._jam_rad: float | None = None  # where the rudder stood when steering_failure was raised
        self._gap_rad = 0.0  # how far it was from the order then
        self.gear_rate_radps: float | None = None  # a slow gear's rate as seen (None: the rated rate)
        self._answer: list = []  # (t, rudder) feedback since the rudder lagged, while raised (the rate it answers at)
        self._slew: deque = deque()  # (t, rudder) feedback of the last GEAR_RESTORE_S while learned slow

    @property
    def limits(self) -> AlertLimits:
        return self._limits

    @limits.setter
    def limits(self, limits: AlertLimits) -> None:
        self._limits = limits
        self.machine.repeat_s, self.machine.backup_s = limits.alarm_repeat_s, limits.backup_navigator_s

    def state_of(self, alert_id: str) -> str:
        """The IEC 62923 state of an alert now."""
        return self.machine.state_of(alert_id)

    def _change(self, spec: AlertSpec, active: bool, t: float, detail, events: list) -> None:
        """The condition of `spec` now; `detail` a text or a function making it (called only on a
        change: the monitor runs every tick)."""
        self.active[spec.id] = active
        if self.machine.condition.get(spec.id, False) == active:
            return
        event = self.machine.set(t, spec, active, detail() if callable(detail) else detail)
        if event is not None:
            events.append(event)

    def condition(self, t: float, spec: AlertSpec, active: bool, detail: str) -> tuple:
        """A condition another monitor found (the navigation filter's gnss_rejected, a chart
        plotter's): the events it made, through the same states."""
        register(spec)
        events: list = []
        self._change(spec, active, t, detail, events)
        return tuple(events)

    def acknowledge(self, t: float, alert_id: str | None = None) -> tuple:
        """The operator acknowledges `alert_id` (None: all): the events, also kept for `take_events`."""
        events = self.machine.acknowledge(t, alert_id)
        events += [e for e in self.machine.escalate(t, repeats=False) if e is not None]
        self._pending += events
        return tuple(events)

    def take_events(self) -> tuple:
        events, self._pending = tuple(self._pending), []
        return events

    def update(self, t: float, heading_t: float | None = None, fix_t: float | None = None, *,
               heading: float | None = None, heading_secondary: float | None = None,
               heading_secondary_t: float | None = None, leg_t: float | None = None) -> Supervision:
        """The decision at time `t` for a heading measured at `heading_t` and a fix from `fix_t`
        (None: measured at `t`); with `heading` and a second source's `heading_secondary` (measured
        at `heading_secondary_t`), the heading monitor too; with `leg_t` (the last leg message of a
        chart plotter; None: no plotter has given one), the plotter watch."""
        events: list = []
        self._monitor(t, heading_t, heading, heading_secondary, heading_secondary_t, events)
        heading_age = t - (t if heading_t is None else heading_t)
        # the raised texts are made only when the alert is raised (`_change`), not every tick
        self._watch(HEADING_LOST, t, heading_age, self.heading_timeout_s,
                    lambda: f"no heading for {heading_age:.1f} s: rudder midships, rpm held, standby",
                    "heading back: in standby until engaged again", events)
        fix_age = t - (t if fix_t is None else fix_t)
        self._watch(POSITION_LOST, t, fix_age, self.position_timeout_s,
                    lambda: f"no position fix for {fix_age:.1f} s: dead reckoning from the last one "
                    "with the last speed and course over ground",
                    "position back: steering on the fixes again", events)
        if leg_t is not None:
            self._watch(PLOTTER_LOST, t, t - leg_t, self.plotter_timeout_s,
                        lambda: f"no leg from the chart plotter for {t - leg_t:.1f} s: steering the last leg, "
                        "then heading hold", "chart plotter back: engage NAV to follow its leg", events)
        return Supervision(heading_lost=self.active[HEADING_LOST.id], position_lost=self.active[POSITION_LOST.id],
                           plotter_lost=self.active[PLOTTER_LOST.id], events=tuple(events))

    def _watch(self, spec: AlertSpec, t: float, age_s: float, timeout_s: float | None, raised, cleared: str,
               events: list) -> None:
        """`spec` active while something `age_s` old has passed `timeout_s`, with the detail said
        (`raised` a text or a function making it, as `_change` takes)."""
        lost = timed_out(age_s, timeout_s)
        self._change(spec, lost, t, raised if lost else cleared, events)

    def _monitor(self, t, heading_t, heading, second, second_t, events: list) -> None:
        """The heading monitor (module doc): both readings fresh (within the heading timeout) and
        apart by more than the limit for the delay."""
        if self.heading_monitor_rad is None:
            return
        fresh = (heading is not None and second is not None
                 and not timed_out(t - (t if heading_t is None else heading_t), self.heading_timeout_s)
                 and not timed_out(t - (t if second_t is None else second_t), self.heading_timeout_s))
        apart = None
        if fresh:
            apart = abs(wrap_pi(heading - second))
        if apart is None or apart <= self.heading_monitor_rad:
            self._disagree_since = None
            self._change(HEADING_MONITOR, False, t, "heading sources agree again"
                         if apart is not None else "second heading source quiet: heading monitor idle", events)
            return
        if self._disagree_since is None:
            self._disagree_since = t
        if t - self._disagree_since >= self.heading_monitor_delay_s - _TOLERANCE_S:
            self._change(HEADING_MONITOR, True, t,
                         f"heading sources {math.degrees(apart):.1f} deg apart for "
                         f"{t - self._disagree_since:.1f} s: check the compasses (steering on the first)", events)

    # ---------------------------------------------------------------- the track-control alerts
    def limit_rudder(self, order_rad: float) -> float:
        """The steering-failure fall-back (module doc): the order held within the magnitude it had
        when the alarm was raised."""
        hold = self.steering_hold_rad
        if hold is None or not self.active[STEERING_FAILURE.id]:
            return order_rad
        return max(-hold, min(hold, order_rad))

    def _limit(self, spec, t, value, limit, events, detail_on, detail_off, above=True) -> None:
        """A limit alert with 10 % hysteresis: `value` over `limit` (under, with `above` False)."""
        if limit is None or value is None:
            self._change(spec, False, t, detail_off, events)
            return
        was = self.active[spec.id]
        if above:
            cond = value > limit or (was and value > _CLEAR * limit)
        else:
            cond = value < limit or (was and value < limit / _CLEAR)
        self._change(spec, cond, t, detail_on if cond else detail_off, events)

    def monitor(self, f: TrackFacts) -> tuple:
        """The track-control alerts of one tick (module doc), and the escalation: the events."""
        L = self.limits
        t = f.t
        events: list = list(self.take_events())
        dt = 0.0 if self._monitor_t is None or not t > self._monitor_t else t - self._monitor_t
        self._monitor_t = t
        tracking = f.mode in ("track", "nav")
        engaged = f.mode != "standby"
        # off track: abs(XTE) over the limit, TRACK/NAV only; from a leg switch (a turn begins at
        # the wheel-over point, off the new leg) until the ship is inside the limit of the new leg
        # or TURN_GRACE_S have passed, not watched
        xte = abs(f.xte_m) if (tracking and f.xte_m is not None) else None
        if f.leg_switched and not self.active[OFF_TRACK.id]:
            self._track_armed_t = t + TURN_GRACE_S
        if self._track_armed_t is not None and (t >= self._track_armed_t or xte is None
                                                or L.off_track_m is None or xte <= L.off_track_m):
            self._track_armed_t = None
        if self._track_armed_t is not None and tracking:
            xte = None
        self._limit(OFF_TRACK, t, xte, L.off_track_m, events,
                    lambda: f"cross-track error {xte or 0.0:.0f} m over the limit {L.off_track_m or 0.0:.0f} m",
                    "cross-track error back inside the limit")
        # off heading: engaged, away from the heading ordered for the delay
        in_turn = tracking and self._track_armed_t is not None
        off = (abs(math.degrees(wrap_pi(f.heading_rad - f.heading_order_rad)))
               if engaged and f.heading_order_rad is not None and not in_turn else None)
        cond = (L.off_heading_deg is not None and off is not None
                and (off > L.off_heading_deg or (self.active[OFF_HEADING.id] and off > _CLEAR * L.off_heading_deg)))
        self._change(OFF_HEADING, self._delays["off_heading"].hold(t, cond, L.off_heading_delay_s), t,
                     lambda: f"heading {off or 0.0:.0f} deg from the heading ordered for "
                     f"{L.off_heading_delay_s:.0f} s" if cond else "heading on the order again", events)
        # course difference: TRACK/NAV, heading away from the track course for the delay
        diff = (abs(math.degrees(wrap_pi(f.heading_rad - f.track_course_rad)))
                if tracking and f.track_course_rad is not None else None)
        cond = (L.course_difference_deg is not None and diff is not None
                and (diff > L.course_difference_deg
                     or (self.active[COURSE_DIFFERENCE.id] and diff > _CLEAR * L.course_difference_deg)))
        self._change(COURSE_DIFFERENCE, self._delays["course_difference"].hold(t, cond, L.course_difference_delay_s),
                     t, lambda: f"heading {diff or 0.0:.0f} deg from the track course" if cond
                     else "heading along the track course again", events)
        self._steering(f, dt, events)
        # propulsion: shaft speed away from the order for the delay; or, once seen, no shaft speed
        # feedback for its timeout (the last reading repeated would hide a stopped engine)
        shaft_age = t - (t if f.rpm_t is None else f.rpm_t)
        silent = f.rpm is not None and f.rpm_order is not None and timed_out(shaft_age, L.shaft_feedback_timeout_s)
        apart = abs(f.rpm_order - f.rpm) if (f.rpm_order is not None and f.rpm is not None) else None
        cond = L.propulsion_limit_rpm is not None and apart is not None and apart > L.propulsion_limit_rpm
        held = self._delays["propulsion"].hold(t, cond, L.propulsion_delay_s)
        self._change(PROPULSION_FAILURE, held or silent, t,
                     lambda: f"no shaft speed feedback for {shaft_age:.1f} s" if silent
                     else f"shaft {f.rpm or 0.0:.0f} rpm, ordered {f.rpm_order or 0.0:.0f} rpm" if cond
                     else "shaft speed follows the order again", events)
        # low speed: TRACK/NAV, under the minimum for the delay
        cond = (tracking and L.low_speed_mps is not None and f.sog_mps is not None
                and (f.sog_mps < L.low_speed_mps or (self.active[LOW_SPEED.id] and f.sog_mps < L.low_speed_mps / _CLEAR)))
        self._change(LOW_SPEED, self._delays["low_speed"].hold(t, cond, L.low_speed_delay_s), t,
                     lambda: f"speed {f.sog_mps or 0.0:.1f} m/s under {L.low_speed_mps or 0.0:.1f} m/s: track control "
                     "needs steerage way" if cond else "speed enough for track control", events)
        self._change(WHEEL_OVER, bool(tracking and f.wheel_over), t,
                     "course change ahead: the turn starts at the wheel-over point" if f.wheel_over
                     else "course change under way", events)
        self._change(END_OF_TRACK, bool(f.end_of_track), t,
                     "last waypoint reached: end of track, steering on" if f.end_of_track
                     else "a route is active again", events)
        link_age = t - (t if f.last_input_t is None else f.last_input_t)
        lost = timed_out(link_age, L.plant_link_timeout_s)
        self._change(PLANT_LINK_LOST, lost, t,
                     lambda: f"nothing from the sensors or the steering gear for {link_age:.1f} s" if lost
                     else "sensor and steering gear data back", events)
        events += [e for e in self.machine.escalate(t) if e is not None]
        return tuple(events)

    def _steering(self, f: TrackFacts, dt: float, events: list) -> None:
        """The steering monitor and its fall-back (module doc)."""
        L = self.limits
        t = f.t
        if not f.orders or f.mode == "standby" or f.rudder_order_rad is None:
            self._gear_model = None
            self._slew.clear()
            self._delays["steering"].hold(t, False, 0.0)
            self._change(STEERING_FAILURE, False, t, "no rudder order: steering monitor idle", events)
            return
        if f.rudder_rad is None:  # never any feedback: nothing to compare with
            return
        feedback_age = t - (t if f.rudder_t is None else f.rudder_t)
        if timed_out(feedback_age, L.rudder_feedback_timeout_s):
            if not self.active[STEERING_FAILURE.id]:
                self.steering_hold_rad, self._jam_rad = abs(f.rudder_order_rad), None
                self._answer = []
            self._change(STEERING_FAILURE, True, t,
                         f"no rudder feedback for {feedback_age:.1f} s: rudder order held", events)
            return
        if L.steering_limit_deg is None:
            self._change(STEERING_FAILURE, False, t, "steering monitor off", events)
            return
        limit = math.radians(L.steering_limit_deg)
        order, rudder = f.rudder_order_rad, f.rudder_rad
        rated = self.rudder_rate_radps or SOLAS_RUDDER_RATE_RADPS
        sample = (t if f.rudder_t is None else f.rudder_t, rudder)
        if self._gear_model is None or abs(order - rudder) <= limit:
            self._gear_model = rudder
        else:
            step = self.model_rate_radps * dt
            self._gear_model += max(-step, min(step, order - self._gear_model))
            if self.gear_rate_radps is not None and (self._gear_model - rudder) * (order - rudder) < 0:
                # the rudder between the model and the order: a gear modelled slower than it moves
                # (the margin) is never a failure for being ahead of its model
                self._gear_model = rudder
        if self.active[STEERING_FAILURE.id]:
            # raised: rectified once the gear answers again (the rudder has moved half the limit from
            # where it stood towards the order, or stands where it is ordered: a runaway moving away
            # does not answer), the order held meanwhile
            jam = self._jam_rad if self._jam_rad is not None else rudder
            self._keep(sample)
            moved = abs(order - rudder) < abs(order - jam) - 0.5 * limit
            if moved or abs(order - rudder) <= 0.5 * limit:
                self._delays["steering"].hold(t, False, 0.0)
                self._gear_model = rudder  # it answers: the gear is modelled afresh from here
                # a rate is learned only from a gear that closed on its order: a feedback that moves
                # with the order, as far from it as before (a bias), says nothing of the gear's rate
                closed = moved and self._jam_rad is not None and abs(order - rudder) < self._gap_rad - 0.5 * limit
                seen = self._answer_rate(order, limit) if closed else None
                self._answer = []
                if seen is None:
                    self._change(STEERING_FAILURE, False, t, "rudder follows the order again", events)
                    return
                slow = seen * (1.0 + GEAR_MARGIN) < rated
                seen = max(GEAR_RATE_FLOOR * rated, seen)  # noise on a short answer: never absurdly slow
                self._change(STEERING_FAILURE, False, t,
                             f"rudder follows the order again; {self._gear_text(seen, rated)}" if slow
                             else "rudder follows the order again", events)
                self._learn(t, seen if slow else None, rated, events)
            return
        if self.gear_rate_radps is not None:
            self._watch_slew(t, sample, rated, events)
        cond = abs(order - rudder) > limit and abs(self._gear_model - rudder) > limit
        if cond:
            self._keep(sample)
        elif self._answer:
            self._answer = []
        if self._delays["steering"].hold(t, cond, L.steering_delay_s):
            self._jam_rad, self._gap_rad = rudder, abs(order - rudder)
            self.steering_hold_rad = abs(rudder) + limit
            self._change(STEERING_FAILURE, True, t,
                         f"rudder {math.degrees(rudder):.1f} deg, ordered {math.degrees(order):.1f} deg, for "
                         f"{L.steering_delay_s:.0f} s beyond what the gear's rate explains: order held within "
                         f"{math.degrees(self.steering_hold_rad):.1f} deg", events)

    @property
    def model_rate_radps(self) -> float:
        """The rate the steering monitor's gear model moves at: the rated rate, or a slow gear's rate
        as seen less `GEAR_MARGIN`, never under `GEAR_RATE_FLOOR` of the rated (module doc)."""
        rated = self.rudder_rate_radps or SOLAS_RUDDER_RATE_RADPS
        if self.gear_rate_radps is None:
            return rated
        return max(GEAR_RATE_FLOOR * rated, min(rated, (1.0 - GEAR_MARGIN) * self.gear_rate_radps))

    def _keep(self, sample: tuple) -> None:
        """A rudder reading for `_answer_rate` (a reading repeated with its time is one reading)."""
        if not self._answer or sample[0] > self._answer[-1][0]:
            self._answer.append(sample)

    def _answer_rate(self, order: float, limit: float) -> float | None:
        """The rate the gear answered at (rad/s, towards the order): the slope of the feedback kept
        since it lagged (the delay, then raised), from the last reading within `_LEFT_JAM` of the limit
        of where it stood then: a slow gear is timed over the whole lag (seconds: noise averages
        out), a gear freed after a jam from when it moved again; None with under three readings."""
        first = self._answer[0][1]
        toward = 1.0 if order >= first else -1.0
        band = _LEFT_JAM * limit
        start = 0
        for k, (_t, x) in enumerate(self._answer):
            if toward * (x - first) <= band:
                start = k
        samples = self._answer[start:]
        if len(samples) < 3 or not samples[-1][0] > samples[0][0]:
            return None
        slope, _se = slew_rate(samples)
        return toward * slope

    @staticmethod
    def _gear_text(seen: float, rated: float) -> str:
        return f"gear slow: {math.degrees(seen):.1f} deg/s of {math.degrees(rated):.1f} rated"

    def _learn(self, t: float, seen: float | None, rated: float, events: list) -> None:
        """The gear's rate from now on (module doc): `seen` (a slow gear's; None: the rated rate),
        with `steering_degraded` raised while it is slower than rated."""
        self.gear_rate_radps = seen
        self._slew.clear()
        if seen is None:
            self._change(STEERING_DEGRADED, False, t, "steering gear answers at its rated rate again", events)
            return
        self._change(STEERING_DEGRADED, True, t,
                     lambda: f"{self._gear_text(seen, rated)}: steering failure watched at "
                     f"{math.degrees(self.model_rate_radps):.1f} deg/s", events)

    def _watch_slew(self, t: float, sample: tuple, rated: float, events: list) -> None:
        """A gear learned slow seen slewing faster than its rate and the margin over `GEAR_RESTORE_S`
        is rated again (a pump back): the slope less three standard errors, so that noise alone
        (checked every tick, a scatter estimated from some twenty readings) does not restore it."""
        slew = self._slew
        if slew and not sample[0] > slew[-1][0]:
            return
        slew.append(sample)
        while slew and sample[0] - slew[0][0] > GEAR_RESTORE_S + _TOLERANCE_S:
            slew.popleft()
        if len(slew) < 3 or sample[0] - slew[0][0] < GEAR_RESTORE_S - _TOLERANCE_S:
            return
        slope, se = slew_rate(slew)
        if abs(slope) - 3.0 * se > (1.0 + GEAR_MARGIN) * self.gear_rate_radps:
            self.gear_rate_radps = None
            self._slew.clear()
            self._change(STEERING_DEGRADED, False, t,
                         f"steering gear slewing at {math.degrees(abs(slope)):.1f} deg/s: watched at its "
                         f"rated {math.degrees(rated):.1f} deg/s again", events)
