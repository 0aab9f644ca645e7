"""The autopilot's safety fall-backs and the alerts that announce them, pure: `Supervisor.update(t,
heading_t, fix_t) -> Supervision`, driven by the timestamps of the measurements, with no I/O and no
clock. `autopilot.core.Autopilot.step` calls it on every tick, so the two-process autopilot, the
in-process bench loop and the unit tests all run the same decisions; the process shell only reports
the events (stderr, STATUSTEXT) and sends the orders the core decided.

Fall-backs:

- heading lost: the last heading is older than `heading_timeout_s` (default 2 s). The core's mode
  machine (`autopilot.modes`) falls back to STANDBY, ordering rudder midships once with the last RPM
  held (steering on a stale heading would turn the ship blind); alert `heading_lost` (an alarm). A
  fresh heading clears the alert; the pilot stays in standby until the operator engages again.
- position lost: the last GNSS fix is older than `position_timeout_s` (default 5 s). The navigation
  goes on carrying the last fix forward with the last ground velocity (dead reckoning), so steering
  goes on; alert `position_lost` (a warning). A fresh fix clears it. Past the core's
  `position_fallback_s` the mode machine drops TRACK/NAV to HEADING (`autopilot.modes`).

- plotter lost: a chart plotter has given a leg (`autopilot.plotter`), and its last leg message is
  older than `plotter_timeout_s` (default 5 s; OpenCPN sends its route sentences about once a
  second): alert `plotter_lost` (a warning). The pilot goes on steering the last leg meanwhile; past
  the core's `plotter_fallback_s` NAV drops to HEADING (`autopilot.modes`). A fresh leg message
  clears it; the pilot stays in HEADING until the operator engages NAV again.

- heading monitor: with a second heading source configured (a magnetic compass corrected to true,
  or a second gyro), the two headings differ by more than `heading_monitor_deg` (default 5 deg) for
  at least `heading_monitor_delay_s` (default 5 s), both fresh: alert `heading_monitor` (a warning,
  IEC 62065's heading monitor). Steering goes on on the first source: the monitor cannot tell which
  one is wrong, the navigator can. It clears when they agree again, or the second source goes quiet.

A timeout of None means never. "Older than" is inclusive: a heading exactly `heading_timeout_s` old is
lost (with a nanosecond tolerance, so 14.9 - 9.9 counts as 5.0 in floats).

Alerts: each has an id, a severity (IEC 62923 priorities: alarm, warning, caution), a short text (at
most 50 characters, MAVLink STATUSTEXT's limit) and a state. An `AlertEvent` is one state change:
`active` when raised, `normal` when the condition is gone: one event per change, never one per
tick. (The full IEC 62923 states, acknowledgement and the other alert ids of a
track control system extend this module.)
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from hil.wire.angles import wrap_pi

ALARM, WARNING, CAUTION = "alarm", "warning", "caution"
SEVERITIES = (ALARM, WARNING, CAUTION)
ACTIVE, NORMAL = "active", "normal"
_TOLERANCE_S = 1e-9  # ages computed as differences of float times: 14.9 - 9.9 < 5.0


@dataclass(frozen=True)
class AlertSpec:
    """One kind of alert: its id, severity, and the short texts for raised and cleared (<= 50 chars)."""

    id: str
    severity: str
    raised_text: str
    cleared_text: str

    def __post_init__(self):
        if self.severity not in SEVERITIES:
            raise ValueError(f"alert {self.id}: severity must be one of {SEVERITIES}, got {self.severity!r}")
        for text in (self.raised_text, self.cleared_text):
            if len(text) > 50:
                raise ValueError(f"alert {self.id}: text over 50 characters: {text!r}")


HEADING_LOST = AlertSpec("heading_lost", ALARM, "Heading lost: rudder midships", "Heading back: engage to steer")
POSITION_LOST = AlertSpec("position_lost", WARNING, "Position lost: dead reckoning", "Position back")
HEADING_MONITOR = AlertSpec("heading_monitor", WARNING, "Heading monitor: sources disagree", "Heading sources agree")
PLOTTER_LOST = AlertSpec("plotter_lost", WARNING, "Plotter lost: no leg from the plotter", "Plotter back: engage NAV to follow")
# raised by the navigation filter (autopilot.navigation.NavigationFilter), not by the Supervisor
GNSS_REJECTED = AlertSpec("gnss_rejected", WARNING, "GNSS jumps rejected: filtered position", "GNSS fixes accepted again")
ALERTS = {spec.id: spec for spec in (HEADING_LOST, POSITION_LOST, HEADING_MONITOR, PLOTTER_LOST)}


@dataclass(frozen=True)
class AlertEvent:
    """One alert state change at time `t`: `text` is the short text (STATUSTEXT), `detail` the
    operator's line (what happened and what the autopilot does about it)."""

    t: float
    id: str
    severity: str
    state: str
    text: str
    detail: str

    @property
    def active(self) -> bool:
        return self.state == ACTIVE


@dataclass(frozen=True)
class Supervision:
    """What the supervisor decided for one tick: the fall-backs in force and the alert events."""

    heading_lost: bool = False   # rudder midships, RPM held
    position_lost: bool = False  # dead reckoning from the last fix
    plotter_lost: bool = False   # the plotter's leg is stale
    events: tuple = ()           # AlertEvent, in the order they happened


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


class Supervisor:
    """The fall-back machine (module doc). Its only memory is which alerts are active."""

    def __init__(self, heading_timeout_s: float | None = 2.0, position_timeout_s: float | None = 5.0, *,
                 heading_monitor_deg: float | None = 5.0, heading_monitor_delay_s: float = 5.0,
                 plotter_timeout_s: float | None = 5.0):
        self.heading_timeout_s = validate_timeout("heading_timeout_s", heading_timeout_s)
        self.position_timeout_s = validate_timeout("position_timeout_s", position_timeout_s)
        self.plotter_timeout_s = validate_timeout("plotter_timeout_s", plotter_timeout_s)
        self.heading_monitor_rad = (None if heading_monitor_deg is None
                                    else math.radians(validate_timeout("heading_monitor_deg", heading_monitor_deg)))
        if not (math.isfinite(heading_monitor_delay_s) and heading_monitor_delay_s >= 0):
            raise ValueError(f"heading_monitor_delay_s must be >= 0, got {heading_monitor_delay_s!r}")
        self.heading_monitor_delay_s = float(heading_monitor_delay_s)
        self.active: dict[str, bool] = {alert_id: False for alert_id in ALERTS}
        self._disagree_since: float | None = None  # when the two headings last began to differ

    def _change(self, spec: AlertSpec, active: bool, t: float, detail: str, events: list) -> None:
        if self.active[spec.id] == active:
            return
        self.active[spec.id] = active
        events.append(AlertEvent(t=t, id=spec.id, severity=spec.severity, state=ACTIVE if active else NORMAL,
                                 text=spec.raised_text if active else spec.cleared_text, detail=detail))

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
        self._watch(HEADING_LOST, t, heading_age, self.heading_timeout_s,
                    f"no heading for {heading_age:.1f} s: rudder midships, rpm held, standby",
                    "heading back: in standby until engaged again", events)
        fix_age = t - (t if fix_t is None else fix_t)
        self._watch(POSITION_LOST, t, fix_age, self.position_timeout_s,
                    f"no position fix for {fix_age:.1f} s: dead reckoning from the last one "
                    "with the last speed and course over ground",
                    "position back: steering on the fixes again", events)
        if leg_t is not None:
            self._watch(PLOTTER_LOST, t, t - leg_t, self.plotter_timeout_s,
                        f"no leg from the chart plotter for {t - leg_t:.1f} s: steering the last leg, "
                        "then heading hold", "chart plotter back: engage NAV to follow its leg", events)
        return Supervision(heading_lost=self.active[HEADING_LOST.id], position_lost=self.active[POSITION_LOST.id],
                           plotter_lost=self.active[PLOTTER_LOST.id], events=tuple(events))

    def _watch(self, spec: AlertSpec, t: float, age_s: float, timeout_s: float | None, raised: str, cleared: str,
               events: list) -> None:
        """`spec` active while something `age_s` old has passed `timeout_s`, with the detail said."""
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
