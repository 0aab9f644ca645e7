"""The autopilot's operating modes, pure: `ModeMachine` decides which mode steers, from the operator's
requests and the fall-backs, and says every change as a `ModeEvent`; it has no I/O and no clock (time
comes in every call). `autopilot.core.Autopilot` owns one and runs it on every tick and on every
command, so the two-process autopilot, the in-process bench loop and the unit tests run the same
decisions.

Modes (IEC 62065's heading and track control, plus standby and a chart plotter's leg):

- STANDBY: no rudder and no RPM order; the pilot keeps reporting, the helm steers.
- HEADING: holds the set heading (`set_heading_rad`), changed by command. Entered from standby (or
  by a fall-back) with the present heading.
- TRACK: follows the active route with LOS + the configured controller.
- NAV: follows the leg a chart plotter gives (origin -> destination), with the same controller.

Requests (each answered with a `ModeEvent`, `accepted` False and the reason when refused):

- `engage(t, heading)`: from STANDBY to HEADING on the present heading; engaged already: no change.
- `standby(t)`: any mode to STANDBY.
- `request(t, mode, facts)`: a named mode. TRACK is refused with no route or no position, NAV with no
  leg or no position, HEADING with no heading; STANDBY always succeeds.
- `set_heading(t, heading)`: the set heading of HEADING mode; refused in the other modes.

Fall-backs (`supervise`, once per tick):

- heading lost: any engaged mode -> STANDBY, rudder midships (the core orders it on that tick).
- position lost beyond the position fall-back time: TRACK or NAV -> HEADING on the present heading.
- the chart plotter silent beyond the plotter fall-back time (its leg stale): NAV -> HEADING on the
  present heading.

Neither ever returns by itself: when the heading or the position is back, the operator re-engages
(no silent return to TRACK).

`ModeEvent.text` is at most 50 characters (MAVLink STATUSTEXT's limit); `detail` is the operator's
line on stderr.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

STANDBY, HEADING, TRACK, NAV = "standby", "heading", "track", "nav"
MODES = (STANDBY, HEADING, TRACK, NAV)
ENGAGED_MODES = (HEADING, TRACK, NAV)
OPERATOR, HEADING_LOST_CAUSE, POSITION_LOST_CAUSE = "operator", "heading_lost", "position_lost"
PLOTTER_LOST_CAUSE = "plotter_lost"


@dataclass(frozen=True)
class ModeEvent:
    """One answer of the machine at time `t`: a transition `previous` -> `mode` (the same when refused
    or when nothing changed), its cause (operator, heading_lost, position_lost, plotter_lost), whether the request
    was accepted, the short text (STATUSTEXT) and the operator's line."""

    t: float
    previous: str
    mode: str
    cause: str
    accepted: bool
    text: str
    detail: str

    @property
    def changed(self) -> bool:
        return self.accepted and self.previous != self.mode


@dataclass(frozen=True)
class Facts:
    """What a mode request depends on, as the core knows it at that instant."""

    has_route: bool = False
    has_position: bool = False
    has_leg: bool = False
    heading_rad: float | None = None  # the present heading (None: none yet, or lost)


def _short(text: str) -> str:
    return text if len(text) <= 50 else text[:49] + "~"


class ModeMachine:
    """The mode state machine (module doc). `mode` is the mode in force; `set_heading_rad` the heading
    HEADING holds; `events` the events since the caller last took them (`take_events`)."""

    def __init__(self, start_mode: str = TRACK):
        if start_mode not in MODES:
            raise ValueError(f"start_mode must be one of {MODES}, got {start_mode!r}")
        self.mode = start_mode
        self.set_heading_rad: float | None = None
        self.events: list[ModeEvent] = []

    @property
    def engaged(self) -> bool:
        return self.mode != STANDBY

    def take_events(self) -> tuple:
        events, self.events = tuple(self.events), []
        return events

    def _event(self, t, mode, cause, accepted, text, detail) -> ModeEvent:
        event = ModeEvent(t=t, previous=self.mode, mode=mode if accepted else self.mode, cause=cause,
                          accepted=accepted, text=_short(text), detail=detail)
        if accepted:
            self.mode = mode
        self.events.append(event)
        return event

    def _refuse(self, t, wanted: str, reason: str) -> ModeEvent:
        return self._event(t, self.mode, OPERATOR, False, f"{wanted.upper()} refused: {reason}",
                           f"{wanted} refused: {reason}; staying in {self.mode}")

    def _enter_heading(self, t, heading_rad, cause, text, detail) -> ModeEvent:
        self.set_heading_rad = float(heading_rad) % (2 * math.pi)
        return self._event(t, HEADING, cause, True, text, detail)

    def request(self, t: float, mode: str, facts: Facts) -> ModeEvent:
        """The operator asks for `mode` (module doc for the refusals)."""
        if mode not in MODES:
            return self._refuse(t, str(mode), f"unknown mode (one of {', '.join(MODES)})")
        if mode == STANDBY:
            return self.standby(t)
        if mode == self.mode:
            return self._event(t, mode, OPERATOR, True, f"{mode.upper()} already", f"already in {mode}")
        if mode == HEADING:
            if facts.heading_rad is None:
                return self._refuse(t, mode, "no heading")
            deg = math.degrees(facts.heading_rad) % 360.0
            return self._enter_heading(t, facts.heading_rad, OPERATOR, f"HEADING {deg:05.1f}",
                                       f"{self.mode} -> heading: holding the present heading {deg:.1f} deg")
        reasons = []
        if mode == TRACK and not facts.has_route:
            reasons.append("no route")
        if mode == NAV and not facts.has_leg:
            reasons.append("no leg")
        if not facts.has_position:
            reasons.append("no position")
        if facts.heading_rad is None:
            reasons.append("no heading")
        if reasons:
            return self._refuse(t, mode, ", ".join(reasons))
        what = "following the route" if mode == TRACK else "following the plotter's leg"
        return self._event(t, mode, OPERATOR, True, f"{mode.upper()} engaged", f"{self.mode} -> {mode}: {what}")

    def engage(self, t: float, facts: Facts) -> ModeEvent:
        """Engage: from STANDBY to HEADING on the present heading; engaged already, nothing changes."""
        if self.engaged:
            return self._event(t, self.mode, OPERATOR, True, f"{self.mode.upper()} engaged already",
                               f"engaged already in {self.mode}")
        return self.request(t, HEADING, facts)

    def standby(self, t: float) -> ModeEvent:
        if self.mode == STANDBY:
            return self._event(t, STANDBY, OPERATOR, True, "STANDBY already", "already in standby")
        return self._event(t, STANDBY, OPERATOR, True, "STANDBY: helm steers",
                           f"{self.mode} -> standby: no rudder or rpm order, the helm steers")

    def set_heading(self, t: float, heading_rad: float) -> ModeEvent:
        """The heading HEADING holds; refused outside HEADING or when not a finite angle."""
        if not (isinstance(heading_rad, (int, float)) and math.isfinite(heading_rad)):
            return self._refuse(t, "set heading", f"not a finite angle ({heading_rad!r})")
        if self.mode != HEADING:
            return self._refuse(t, "set heading", f"not in heading mode (in {self.mode})")
        self.set_heading_rad = float(heading_rad) % (2 * math.pi)
        deg = math.degrees(self.set_heading_rad)
        return self._event(t, HEADING, OPERATOR, True, f"Heading set {deg:05.1f}", f"set heading {deg:.1f} deg")

    def supervise(self, t: float, heading_lost: bool, position_fallback: bool,
                  heading_rad: float | None, leg_fallback: bool = False) -> tuple:
        """The fall-backs of one tick (module doc): the events they made (empty when none)."""
        before = len(self.events)
        if heading_lost and self.engaged:
            self._event(t, STANDBY, HEADING_LOST_CAUSE, True, "Heading lost: STANDBY, midships",
                        f"{self.mode} -> standby: heading lost, rudder midships; re-engage when it is back")
        elif position_fallback and self.mode in (TRACK, NAV) and heading_rad is not None:
            deg = math.degrees(heading_rad) % 360.0
            self._enter_heading(t, heading_rad, POSITION_LOST_CAUSE, f"Position lost: HEADING {deg:05.1f}",
                                f"{self.mode} -> heading: position lost, holding {deg:.1f} deg; "
                                "re-engage track when it is back")
        elif leg_fallback and self.mode == NAV and heading_rad is not None:
            deg = math.degrees(heading_rad) % 360.0
            self._enter_heading(t, heading_rad, PLOTTER_LOST_CAUSE, f"Plotter lost: HEADING {deg:05.1f}",
                                f"nav -> heading: no leg from the chart plotter, holding {deg:.1f} deg; "
                                "engage nav again when it is back")
        return tuple(self.events[before:])
