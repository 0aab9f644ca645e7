"""Track-keeping metrics of a closed-loop run, from the recorded states (states.csv rows), the route and
Lpp. Pure numpy; the definitions are in docs/metrics.md and repeated in `compute_metrics`'s doc.

Cross-track error is recomputed here from the recorded (true) position against the leg the autopilot
was steering (`wp_index`: leg wp_index-1 -> wp_index), + to starboard, so a wrong autopilot XTE cannot
flatter its own score. Course over ground comes from the central difference of the recorded positions.
"""

from __future__ import annotations

import math

import numpy as np

from hil.wire.angles import wrap_pi

SETTLE_WINDOW_S = 60.0  # the ship must hold the settling conditions this long
SETTLE_RATE_DEGPS = 0.1  # |r| below this ...
SETTLE_COURSE_DEG = 2.0  # ... and |COG - track course| below this
SETTLE_XTE_SPREAD_M = 3.0  # ... and XTE within a band this wide (max - min over the window)
STEADY_WINDOW_S = 60.0  # steady_xte_m: mean XTE over the last minute of a settled leg
REVERSAL_HYSTERESIS_DEG = 0.5  # a rudder reversal counts after a move of at least this much
# rudder wear (docs/metrics.md, "Rudder wear"):
RATE_LIMIT_FRACTION = 0.95  # the gear counts as at its rate limit above this fraction of the rate
HF_CORNER_HZ = 0.05  # the rudder order's high-frequency part: above this corner (20 s period) ...
HF_ORDER = 2  # ... of a Butterworth high-pass of this order, run forward and backward (filtfilt)


def count_reversals(values, hysteresis: float) -> int:
    """Direction changes of a signal, counting a change only after the signal has moved at least
    `hysteresis` away from its last extreme (so sensor-level dither is not a reversal)."""
    values = list(values)
    if not values:
        return 0
    ref, direction, count = values[0], 0, 0
    for x in values[1:]:
        if direction == 0:
            if x - ref >= hysteresis:
                direction, ref = 1, x
            elif ref - x >= hysteresis:
                direction, ref = -1, x
        elif direction > 0:
            if x > ref:
                ref = x
            elif ref - x >= hysteresis:
                count, direction, ref = count + 1, -1, x
        else:
            if x < ref:
                ref = x
            elif x - ref >= hysteresis:
                count, direction, ref = count + 1, 1, x
    return count


def settled_start(t, r_degps, course_err_deg, window_s=SETTLE_WINDOW_S, rate_tol=SETTLE_RATE_DEGPS,
                  course_tol=SETTLE_COURSE_DEG, xte_m=None, xte_spread_m=SETTLE_XTE_SPREAD_M):
    """Index of the first sample from which, for `window_s` seconds (the window must fit in the
    samples), |r| <= rate_tol and |course error| <= course_tol hold and, when `xte_m` is given, the
    XTE stays inside a band `xte_spread_m` wide (max - min over the window: the cross-track
    transient has died out; the band floats, so a steady offset still settles). None if never."""
    t = np.asarray(t, float)
    ok = (np.abs(r_degps) <= rate_tol) & (np.abs(course_err_deg) <= course_tol)
    xte = None if xte_m is None else np.asarray(xte_m, float)
    n = len(t)
    if n == 0:
        return None
    # bad_after[i]: time of the first failing sample at or after i
    bad_after = np.full(n + 1, np.inf)
    for i in range(n - 1, -1, -1):
        bad_after[i] = t[i] if not ok[i] else bad_after[i + 1]
    ends = np.searchsorted(t, t + window_s - 1e-9, side="right")  # window of sample i: [i, ends[i])
    for i in range(n):
        if not (ok[i] and t[i] + window_s <= t[-1] + 1e-9 and bad_after[i] >= t[i] + window_s - 1e-9):
            continue
        if xte is not None and np.ptp(xte[i:ends[i]]) > xte_spread_m:
            continue
        return i
    return None


def rudder_order_high_pass(t, order_deg, corner_hz: float = HF_CORNER_HZ, order: int = HF_ORDER):
    """The high-frequency part of the rudder order: a Butterworth high-pass (`order`, corner
    `corner_hz`) run forward and backward over the record (scipy.signal.filtfilt: zero phase, so
    the split lies where the motion is, and the magnitude response is squared: -6 dB at the corner).
    Needs a uniform sampling (the recorded control ticks); a record too short for the filter's
    padding gives NaN."""
    import scipy.signal  # here, not at the top: the runner imports this module before its programs start

    t = np.asarray(t, float)
    x = np.asarray(order_deg, float)
    if len(t) < 2:
        return np.full(len(t), math.nan)
    fs = 1.0 / float(np.median(np.diff(t)))
    if not corner_hz < 0.5 * fs:
        return np.full(len(t), math.nan)
    b, a = scipy.signal.butter(order, corner_hz, btype="highpass", fs=fs)
    if len(x) <= 3 * max(len(a), len(b)):
        return np.full(len(t), math.nan)
    return scipy.signal.filtfilt(b, a, x)


def rudder_wear(t, rudder_deg, order_deg, settled_mask, rudder_rate_degps: float | None = None) -> dict:
    """The rudder-wear figures of a run (docs/metrics.md, "Rudder wear"): travel per hour of the
    actual rudder over the record, the share of the record's time the gear moves at (95 % of) its
    rate limit, and the RMS of the rudder order's high-frequency part over the settled samples."""
    t = np.asarray(t, float)
    rudder = np.asarray(rudder_deg, float)
    span_h = (t[-1] - t[0]) / 3600.0 if len(t) > 1 else 0.0
    travel = float(np.sum(np.abs(np.diff(rudder))))
    share = math.nan
    if rudder_rate_degps is not None and len(t) > 1 and rudder_rate_degps > 0:
        dt = np.diff(t)
        speed = np.abs(np.diff(rudder)) / np.where(dt > 0, dt, np.inf)
        at_limit = speed >= RATE_LIMIT_FRACTION * rudder_rate_degps
        share = float(np.sum(dt[at_limit]) / np.sum(dt))
    hf = rudder_order_high_pass(t, order_deg)
    mask = np.asarray(settled_mask, bool)
    return {"rudder_travel_per_hour_deg": travel / span_h if span_h > 0 else math.nan,
            "rudder_rate_limited_share": share,
            "rudder_order_hf_rms_deg": _rms(hf[mask]) if mask.any() else math.nan}


def _rms(x):
    return float(np.sqrt(np.mean(np.square(x)))) if len(x) else math.nan


def _max_abs(x):
    x = np.asarray(x, float)
    return float(np.max(np.abs(x))) if x.size and np.all(np.isfinite(x)) else math.nan


def route_progress(states, route, switch_radius_m: float) -> list[int]:
    """The leg (1..N) of each sample when nobody reports the active waypoint (a device under test):
    the leg to waypoint k is left for the next when the ship first comes within the switching circle
    of waypoint k, as a track pilot switches (the last leg is kept to the end)."""
    pts = [tuple(map(float, p)) for p in route]
    leg, out = 1, []
    for s in states:
        while leg < len(pts) - 1 and math.hypot(s["north_m"] - pts[leg][0], s["east_m"] - pts[leg][1]) <= switch_radius_m:
            leg += 1
        out.append(leg)
    return out


# The circle tests (`reached`, `entered_all_circles`) allow this much beyond the radius: the autopilot
# decides arrival on the position it was sent, which NMEA 2000 129025 carries to 1e-7 deg (1.1 cm), so
# a ship the autopilot saw inside the circle may be true millimetres outside it (campaign run 0 of
# seed_current_mc: 3 mm), and the metric should not call that route unfinished.
CIRCLE_TOLERANCE_M = 0.05
# A turn is complete when the COG first reaches the new track course; a ship that only approaches it
# from the turn's own side counts as complete within this many degrees of it.
TURN_COMPLETE_DEG = 1.0


def compute_metrics(states, route, lpp: float, switch_radius_m: float | None = None,
                    speed_setpoint_mps: float | None = None, rudder_rate_degps: float | None = None) -> dict:
    """Metrics of one run (units in the names; docs/metrics.md defines each):

    reached            the ship came within the switching circle (switch_radius_m, default 1 Lpp) of
                       the last waypoint (to CIRCLE_TOLERANCE_M, the position's wire resolution)
    duration_s         time to that moment (reached) or the length of the record
    entered_all_circles  every waypoint 1..N came within its switching circle
    closest_approach_m one per route point (point 0 = start of the first leg)
    max_abs_xte_m      largest |XTE| over the whole run
    rms_xte_settled_m  RMS XTE over the settled samples of all legs (settling: see `settled_start`)
    max_abs_xte_settled_m  largest |XTE| over the settled samples
    max_turn_overshoot_m   largest XTE on the outside of a turn, over the legs that start with a turn
    max_abs_xte_after_turn_m  largest |XTE| after the course over ground first reaches the new track
                       course (or, if it only approaches it from the turn's side, first comes within
                       TURN_COMPLETE_DEG of it), over the legs that start with a turn
    rudder_reversals_per_min  rudder direction reversals (actual rudder, hysteresis 0.5 deg) per
                       minute of settled samples
    total_rudder_travel_deg   sum of |change| of the actual rudder over the run
    rudder_travel_per_hour_deg  that travel divided by the record's length in hours
    rudder_rate_limited_share  share of the record's time the actual rudder moves at >= 95 % of the
                       steering gear's rate `rudder_rate_degps` (NaN without it)
    rudder_order_hf_rms_deg  RMS over the settled samples of the rudder order's high-frequency part
                       (2nd-order Butterworth high-pass at 0.05 Hz, filtfilt over the record)
    max_abs_speed_error_settled_mps  largest |SOG - speed_setpoint_mps| over the settled samples
                       (SOG from the recorded positions; NaN without a speed setpoint)
    legs               per leg (1..N) the same fields plus steady_xte_m (mean XTE over the last
                       minute of the settled part), mean_xte_settled_m (mean XTE over the whole
                       settled part) and settled_from_s
    """
    route = [tuple(map(float, p)) for p in route]
    if len(route) < 2:
        raise ValueError("route needs at least 2 points")
    if not states:
        raise ValueError("no states recorded")
    radius = float(switch_radius_m) if switch_radius_m is not None else float(lpp)
    t = np.array([s["t_s"] for s in states], float)
    north = np.array([s["north_m"] for s in states], float)
    east = np.array([s["east_m"] for s in states], float)
    rate = np.array([s["r_degps"] for s in states], float)
    rudder = np.array([s["rudder_deg"] for s in states], float)
    rudder_order = np.array([s["rudder_order_deg"] for s in states], float)
    wp = np.clip(np.array([int(s["wp_index"]) for s in states]), 1, len(route) - 1)

    pts = np.array(route)
    starts, ends = pts[wp - 1], pts[wp]
    chi = np.arctan2(ends[:, 1] - starts[:, 1], ends[:, 0] - starts[:, 0])
    xte = -(north - starts[:, 0]) * np.sin(chi) + (east - starts[:, 1]) * np.cos(chi)
    if len(t) > 1:
        v_north, v_east = np.gradient(north, t), np.gradient(east, t)
        cog = np.arctan2(v_east, v_north)
        sog = np.hypot(v_north, v_east)
    else:
        cog = chi.copy()
        sog = np.full(len(t), math.nan)
    setpoint = math.nan if speed_setpoint_mps is None else float(speed_setpoint_mps)
    speed_err = sog - setpoint
    course_err = np.degrees(wrap_pi(cog - chi))

    dist = np.hypot(north[:, None] - pts[None, :, 0], east[:, None] - pts[None, :, 1])
    closest = dist.min(axis=0)
    inside_last = np.nonzero(dist[:, -1] <= radius + CIRCLE_TOLERANCE_M)[0]
    reached = bool(inside_last.size)
    duration = float(t[inside_last[0]] - t[0]) if reached else float(t[-1] - t[0])

    legs = []
    settled_mask = np.zeros(len(t), bool)
    total_rev, total_settled_s = 0, 0.0
    overshoots, after_turn = [], []
    for k in range(1, len(route)):
        idx = np.nonzero(wp == k)[0]
        leg = {"leg": k, "from_wp": k - 1, "to_wp": k, "samples": int(idx.size),
               "closest_approach_m": float(closest[k]),
               "course_change_deg": None, "t_start_s": None, "t_end_s": None, "settled_from_s": None,
               "max_abs_xte_m": math.nan, "rms_xte_settled_m": math.nan, "max_abs_xte_settled_m": math.nan,
               "steady_xte_m": math.nan, "mean_xte_settled_m": math.nan, "max_turn_overshoot_m": math.nan, "max_abs_xte_after_turn_m": math.nan,
               "rudder_reversals_per_min": math.nan, "rudder_travel_deg": 0.0,
               "max_abs_speed_error_settled_mps": math.nan}
        if k >= 2:
            a, b, c = pts[k - 2], pts[k - 1], pts[k]
            turn = wrap_pi(math.atan2(c[1] - b[1], c[0] - b[0]) - math.atan2(b[1] - a[1], b[0] - a[0]))
            leg["course_change_deg"] = float(np.degrees(turn))
        if idx.size:
            lt, lx = t[idx], xte[idx]
            leg.update(t_start_s=float(lt[0]), t_end_s=float(lt[-1]), max_abs_xte_m=float(np.max(np.abs(lx))),
                       rudder_travel_deg=float(np.sum(np.abs(np.diff(rudder[idx])))))
            if k >= 2:
                s = math.copysign(1.0, leg["course_change_deg"])
                leg["max_turn_overshoot_m"] = float(max(0.0, np.max(-s * lx)))
                aligned = np.nonzero(s * course_err[idx] >= 0.0)[0]
                if not aligned.size:
                    # a ship that closes the new track from the side it turned from (a current setting
                    # it onto the track) never crosses the track course: its turn is complete once the
                    # COG is within TURN_COMPLETE_DEG of it, not never (which took in the switch offset)
                    aligned = np.nonzero(np.abs(course_err[idx]) <= TURN_COMPLETE_DEG)[0]
                tail = lx[aligned[0]:] if aligned.size else lx
                leg["max_abs_xte_after_turn_m"] = float(np.max(np.abs(tail)))
                overshoots.append(leg["max_turn_overshoot_m"])
                after_turn.append(leg["max_abs_xte_after_turn_m"])
            i0 = settled_start(lt, rate[idx], course_err[idx], xte_m=lx)
            if i0 is not None:
                sidx = idx[i0:]
                settled_mask[sidx] = True
                sx = xte[sidx]
                span = float(t[sidx[-1]] - t[sidx[0]])
                rev = count_reversals(rudder[sidx], REVERSAL_HYSTERESIS_DEG)
                total_rev += rev
                total_settled_s += span
                steady = sx[t[sidx] >= t[sidx[-1]] - STEADY_WINDOW_S]
                leg.update(settled_from_s=float(t[sidx[0]]), rms_xte_settled_m=_rms(sx),
                           max_abs_xte_settled_m=float(np.max(np.abs(sx))), steady_xte_m=float(np.mean(steady)),
                           mean_xte_settled_m=float(np.mean(sx)),
                           rudder_reversals_per_min=(rev / (span / 60.0)) if span > 0 else math.nan,
                           max_abs_speed_error_settled_mps=_max_abs(speed_err[sidx]))
        legs.append(leg)

    return {
        "reached": reached,
        "duration_s": duration,
        "entered_all_circles": bool(np.all(closest[1:] <= radius + CIRCLE_TOLERANCE_M)),
        "switch_radius_m": radius,
        "closest_approach_m": [float(c) for c in closest],
        "max_abs_xte_m": float(np.max(np.abs(xte))),
        "rms_xte_settled_m": _rms(xte[settled_mask]),
        "max_abs_xte_settled_m": float(np.max(np.abs(xte[settled_mask]))) if settled_mask.any() else math.nan,
        "max_turn_overshoot_m": float(max(overshoots)) if overshoots else 0.0,
        "max_abs_xte_after_turn_m": float(max(after_turn)) if after_turn else 0.0,
        "rudder_reversals_per_min": (total_rev / (total_settled_s / 60.0)) if total_settled_s > 0 else math.nan,
        "settled_time_s": total_settled_s,
        "total_rudder_travel_deg": float(np.sum(np.abs(np.diff(rudder)))),
        **rudder_wear(t, rudder, rudder_order, settled_mask, rudder_rate_degps),
        "speed_setpoint_mps": setpoint,
        "max_abs_speed_error_settled_mps": _max_abs(speed_err[settled_mask]),
        "legs": legs,
    }
