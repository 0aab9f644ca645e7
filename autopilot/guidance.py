"""Waypoint guidance: leg geometry (cross-track / along-track error, track course), the seed paper's
line-of-sight heading (eq. 18) with the LOS point on a circle of n Lpp about the ship (eq. 19),
waypoint switching on a circle of n Lpp about the next waypoint, an optional wheel-over point from the
ship's turning radius, and the IMO MSC.74(69) early course-change indication (>= 60 s before the
wheel-over line).

Route points are NED (north, east) metres. Point 0 is the start of the first leg; `wp_index` is the
waypoint being steered to (1..N-1). Cross-track error is positive with the ship to starboard of the
track. Pure: `LosGuidance` keeps only the active waypoint index.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from hil.wire.angles import wrap_2pi, wrap_pi

from autopilot.alarms import frozen_record


@dataclass(frozen=True)
class LegErrors:
    along_m: float  # distance along the leg from its start point
    xte_m: float  # cross-track error, + to starboard of the track
    track_course_rad: float  # bearing of the leg, [0, 2 pi)
    length_m: float


def leg_geometry(start: tuple[float, float], end: tuple[float, float]) -> tuple[float, float, float, float]:
    """What does not change along the leg start -> end: (length, cos and sin of its bearing, the
    bearing in [0, 2 pi)); `LosGuidance` keeps it per leg."""
    dn, de = end[0] - start[0], end[1] - start[1]
    length = math.hypot(dn, de)
    if length == 0.0:
        raise ValueError(f"leg from {start} to {end} has zero length")
    chi = math.atan2(de, dn)
    return length, math.cos(chi), math.sin(chi), wrap_2pi(chi)


def _along_and_xte(north: float, east: float, start: tuple[float, float], cos_chi: float,
                   sin_chi: float) -> tuple[float, float]:
    pn, pe = north - start[0], east - start[1]
    return pn * cos_chi + pe * sin_chi, -pn * sin_chi + pe * cos_chi


def leg_errors(north: float, east: float, start: tuple[float, float], end: tuple[float, float]) -> LegErrors:
    """Along-track and cross-track position of (north, east) relative to the leg start -> end."""
    length, cos_chi, sin_chi, course = leg_geometry(start, end)
    along, xte = _along_and_xte(north, east, start, cos_chi, sin_chi)
    return LegErrors(along, xte, course, length)


def los_lookahead(xte_m: float, radius_m: float) -> float:
    """Along-track distance from the ship's foot point to the LOS point: the circle of `radius_m` about
    the ship cuts the track line at sqrt(R^2 - y^2) ahead (eq. 19); 0 when the circle misses the line."""
    return math.sqrt(radius_m * radius_m - xte_m * xte_m) if abs(xte_m) < radius_m else 0.0


def los_heading(xte_m: float, track_course_rad: float, radius_m: float, lookahead_m: float | None = None) -> float:
    """Desired heading towards the LOS point (eq. 18): track course + atan2(-y, lookahead)
    (`lookahead_m`: `los_lookahead(xte_m, radius_m)` when the caller has it already).

    If the circle does not reach the track (|y| >= R) the ship is sent straight back to it (90 deg).
    """
    if lookahead_m is None:
        lookahead_m = los_lookahead(xte_m, radius_m)
    return wrap_2pi(track_course_rad + math.atan2(-xte_m, lookahead_m))


def course_change(route: tuple, wp_index: int) -> float:
    """Signed course change at waypoint `wp_index` (+ to starboard); 0 at the last waypoint."""
    if wp_index >= len(route) - 1:
        return 0.0
    a, b, c = route[wp_index - 1], route[wp_index], route[wp_index + 1]
    chi1 = math.atan2(b[1] - a[1], b[0] - a[0])
    chi2 = math.atan2(c[1] - b[1], c[0] - b[0])
    return wrap_pi(chi2 - chi1)


def turn_tangent(turn_radius_m: float, course_change_rad: float) -> float:
    """The tangent length of a turn of radius R through the course change, R tan(|dchi|/2)."""
    return turn_radius_m * math.tan(min(abs(course_change_rad), math.radians(170.0)) / 2.0)


def wheel_over_distance(turn_radius_m: float, course_change_rad: float, speed_mps: float = 0.0,
                        lag_s: float = 0.0) -> float:
    """Distance before the waypoint at which to put the rudder over: the tangent length of a turn of
    radius R through the course change, R tan(|dchi|/2), plus the distance run during the steering lag."""
    return turn_tangent(turn_radius_m, course_change_rad) + speed_mps * lag_s


def validate_route(route) -> tuple[tuple[float, float], ...]:
    """Route as a tuple of (north, east) floats; raises ValueError on < 2 points, non-finite values or
    coincident consecutive points (naming the index)."""
    pts = tuple((float(p[0]), float(p[1])) for p in route)
    if len(pts) < 2:
        raise ValueError(f"a route needs at least 2 points (start and one waypoint), got {len(pts)}")
    for i, (n, e) in enumerate(pts):
        if not (math.isfinite(n) and math.isfinite(e)):
            raise ValueError(f"waypoint {i} is not finite: {(n, e)}")
        if i and math.hypot(n - pts[i - 1][0], e - pts[i - 1][1]) < 1e-6:
            raise ValueError(f"waypoints {i - 1} and {i} coincide at {(n, e)}")
    return pts


@dataclass(frozen=True)
class GuidanceConfig:
    switch_radius_m: float  # waypoint switching circle, n Lpp (eq. 19, n = 1 in the paper)
    los_radius_m: float  # LOS circle about the ship (eq. 19)
    wheel_over: bool = False  # switch at the wheel-over point when it lies outside the circle
    turn_radius_m: float | None = None  # turning ability for the wheel-over point
    wheel_over_lag_s: float = 0.0  # steering lag added to the wheel-over distance
    course_change_indication_s: float = 60.0  # IMO: at least 60 s before wheel-over
    switch_on_passing: bool = True  # also switch when the ship passes the waypoint's normal line
    arrival_margin_m: float = 0.0  # the last waypoint counts as reached this far inside its circle


@dataclass(frozen=True)
class GuidanceOutput:
    wp_index: int
    xte_m: float
    along_track_m: float
    distance_to_wp_m: float
    track_course_rad: float
    psi_d_rad: float  # LOS desired heading (eq. 18)
    los_lookahead_m: float
    reached: bool
    switched: bool  # the active leg changed on this step
    course_change_rad: float  # at the waypoint ahead
    wheel_over_distance_m: float  # along-track distance before the waypoint where the turn starts
    time_to_wheel_over_s: float  # inf when not approaching a turn
    course_change_warning: bool  # early course-change indication active


class LosGuidance:
    """Active-leg selection and LOS heading for a route (see module doc)."""

    def __init__(self, route, config: GuidanceConfig):
        self.route = validate_route(route)
        if not config.switch_radius_m > 0 or not config.los_radius_m > 0:
            raise ValueError("switch and LOS radii must be positive")
        if config.course_change_indication_s < 60.0:
            raise ValueError("course_change_indication_s: IMO MSC.74(69) asks for at least 60 s")
        self.config = config
        self._legs: dict = {}  # wp_index -> what does not change on its leg (`_leg`)
        self._legs_of = (None, None)  # the (route, config) they were computed for
        self.reset()

    def reset(self) -> None:
        self.wp_index = 1
        self.reached = False

    def _leg(self, wp_index: int) -> tuple:
        """What the update needs of the leg to `wp_index` and does not change while the route and the
        config stay: its start, its waypoint, `leg_geometry`, the course change at its waypoint and the
        turn's tangent length there (None without a wheel-over turn)."""
        route, cfg = self.route, self.config
        if self._legs_of[0] is not route or self._legs_of[1] is not cfg:
            self._legs, self._legs_of = {}, (route, cfg)
        leg = self._legs.get(wp_index)
        if leg is None:
            dchi = course_change(route, wp_index)
            tangent = (turn_tangent(cfg.turn_radius_m, dchi)
                       if cfg.wheel_over and cfg.turn_radius_m and wp_index < len(route) - 1 else None)
            leg = self._legs[wp_index] = (route[wp_index - 1], route[wp_index],
                                          *leg_geometry(route[wp_index - 1], route[wp_index]), dchi, tangent)
        return leg

    def _switch_distance(self, wp_index: int, speed: float) -> float:
        """Along-track distance before waypoint `wp_index` where the turn onto the next leg begins."""
        cfg = self.config
        wod = cfg.switch_radius_m
        tangent = self._leg(wp_index)[7]
        if tangent is not None:
            wod = max(wod, tangent + speed * cfg.wheel_over_lag_s)  # wheel_over_distance, its tangent kept
        return wod

    def update(self, north: float, east: float, speed_mps: float = 0.0) -> GuidanceOutput:
        cfg = self.config
        last = len(self.route) - 1
        switched = False
        measured = None  # (wp_index, along, xte, dist) of the leg last measured in the loop
        while not self.reached:
            i = self.wp_index
            start, wp, length, cos_chi, sin_chi, _course, _dchi, _tangent = self._leg(i)
            along, xte = _along_and_xte(north, east, start, cos_chi, sin_chi)
            dist = math.hypot(north - wp[0], east - wp[1])
            measured = (i, along, xte, dist)
            to_go = length - along
            # arrival: a noisy position estimate inside the circle may be a ship just outside it, so
            # with a margin the last waypoint is reached only that far inside
            margin = cfg.arrival_margin_m if i == last else 0.0
            inside = dist <= cfg.switch_radius_m - margin
            at_wheel_over = False
            if cfg.wheel_over and i < last:
                sd = self._switch_distance(i, speed_mps)
                at_wheel_over = to_go <= sd and abs(xte) <= sd
            passed = cfg.switch_on_passing and to_go < 0.0
            if not (inside or at_wheel_over or passed):
                break
            if i == last:
                self.reached = True
            else:
                self.wp_index += 1
                switched = True
        i = self.wp_index
        start, wp, length, cos_chi, sin_chi, course, dchi, _tangent = self._leg(i)
        if measured is not None and measured[0] == i:  # the leg the loop stopped on: measured already
            _i, along, xte, dist = measured
        else:
            along, xte = _along_and_xte(north, east, start, cos_chi, sin_chi)
            dist = math.hypot(north - wp[0], east - wp[1])
        to_go = length - along
        wod = self._switch_distance(i, speed_mps)
        if self.reached or i == last or speed_mps <= 0.0:
            t_wo = math.inf
        else:
            t_wo = max(to_go - wod, 0.0) / speed_mps
        warning = (not self.reached) and i < last and t_wo <= cfg.course_change_indication_s
        lookahead = los_lookahead(xte, cfg.los_radius_m)
        return frozen_record(GuidanceOutput, dict(
            wp_index=i, xte_m=xte, along_track_m=along, distance_to_wp_m=dist,
            track_course_rad=course, psi_d_rad=los_heading(xte, course, cfg.los_radius_m, lookahead),
            los_lookahead_m=lookahead, reached=self.reached,
            switched=switched, course_change_rad=dchi, wheel_over_distance_m=wod, time_to_wheel_over_s=t_wo,
            course_change_warning=warning))


def track_normal(track_course_rad: float) -> tuple[float, float]:
    """Unit vector (north, east) to starboard of a track: the direction of positive XTE."""
    return -math.sin(track_course_rad), math.cos(track_course_rad)


class DriftCarryOver:
    """Earth-frame estimate of the ground velocity a current (or leeway) adds across the track, kept
    so an integral controller's crab angle carries over a waypoint switch.

    An integral track controller on a straight leg ends up holding a crab angle beta into the
    disturbance: the ship's own motion then runs U sin(beta) to port, cancelling a cross-track
    disturbance velocity c_perp = U sin(beta) (+ to starboard). That measures only the component of
    the disturbance normal to the old track; `record_leg` replaces that component of the estimate
    and keeps the other one (from earlier legs, zero at first). The crab angle for the new track is
    then asin(c . n_new / U): the earth-frame disturbance seen from the new track. Pure state, no I/O.
    """

    def __init__(self):
        self.north_mps = 0.0
        self.east_mps = 0.0

    def reset(self) -> None:
        self.north_mps = self.east_mps = 0.0

    def cross_track(self, track_course_rad: float) -> float:
        """Component of the estimate to starboard of the track (m/s)."""
        nn, ne = track_normal(track_course_rad)
        return self.north_mps * nn + self.east_mps * ne

    def record_leg(self, track_course_rad: float, crab_rad: float, speed_mps: float) -> None:
        """The ship held `crab_rad` (+ = heading to port of the track) at `speed_mps` on this track."""
        nn, ne = track_normal(track_course_rad)
        change = speed_mps * math.sin(crab_rad) - self.cross_track(track_course_rad)
        self.north_mps += change * nn
        self.east_mps += change * ne

    def record_measured_drift(self, heading_rad: float, cog_rad: float, sog_mps: float) -> None:
        """Initialise from the measured drift while running straight (r ~ 0, so the hull's own
        sideslip v ~ 0): the ground velocity's component across the heading is the disturbance's
        component across the heading; the component along the heading cannot be told from the
        ship's own speed through water and is left at 0."""
        across = sog_mps * math.sin(cog_rad - heading_rad)
        nn, ne = track_normal(heading_rad)
        self.north_mps, self.east_mps = across * nn, across * ne

    def crab_for(self, track_course_rad: float, speed_mps: float, limit_rad: float) -> float:
        """Crab angle (+ = to port) that cancels the estimate's cross-track part on this track,
        clamped to +-limit_rad; 0 when the speed is not positive."""
        if not speed_mps > 0:
            return 0.0
        s = self.cross_track(track_course_rad) / speed_mps
        lim = math.sin(limit_rad)
        return math.asin(max(-lim, min(lim, s)))
