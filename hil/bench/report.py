"""The run report: `track.png` (as the seed paper's Fig. 6), `timeseries.png` (as its Fig. 7) and
`report.md`, built from a run directory's files alone.

Inputs, all in the run directory:

- ``states.csv`` — the fixed columns of `hil.wire.records` (t_s, north_m, east_m, lat_deg, lon_deg,
  heading_deg, u_mps, v_mps, r_degps, rudder_deg, rudder_order_deg, rpm, rpm_order, xte_m, wp_index;
  in a seaway also wave_heading_deg, wave_sway_m, plotted in a panel of their own when not all 0);
- ``metrics.json`` — `hil.bench.metrics.compute_metrics` output (plus latency/jitter keys of a realtime run);
- the autopilot's alerts (STATUSTEXT in ``mavlink.tlog``: heading or position lost and back), if any,
  as ``plant_stats.json`` lists them (``alerts``), or read from the tlog without it;
- ``run.json`` — the run's manifest written by the bench: scenario name, mode, route (start and
  waypoints, north/east metres), switching radius, ship name, Lpp and beam. Without it the plots
  still draw the track, only without the planned route and outlines.

Plots use matplotlib's Agg backend (no display). Chart convention: east to the right, north up,
equal axes; ship outlines (Lpp x B, at the heading of the moment) are to scale, or magnified by a
stated factor when the chart is many ship lengths wide (the legend says which).
"""

from __future__ import annotations

import csv
import json
import math
import os
import pathlib
import threading
from dataclasses import dataclass, field

import numpy as np

from hil.bench.plots import fixed_margins, ship_outline

STATE_COLUMNS = ("t_s", "north_m", "east_m", "lat_deg", "lon_deg", "heading_deg", "u_mps", "v_mps",
                 "r_degps", "rudder_deg", "rudder_order_deg", "rpm", "rpm_order", "xte_m", "wp_index")

MANIFEST = "run.json"


@dataclass
class RunInfo:
    """What the plots need beyond the states: the plan and the ship's size."""

    name: str = "run"
    mode: str = ""
    route_north_m: list = field(default_factory=list)   # start first, then the waypoints
    route_east_m: list = field(default_factory=list)
    switching_radius_m: float = 0.0
    ship: str = ""
    lpp_m: float = 0.0
    beam_m: float = 0.0
    extra: dict = field(default_factory=dict)

    def to_json(self) -> dict:
        return {"name": self.name, "mode": self.mode, "route_north_m": list(self.route_north_m),
                "route_east_m": list(self.route_east_m), "switching_radius_m": self.switching_radius_m,
                "ship": self.ship, "lpp_m": self.lpp_m, "beam_m": self.beam_m, **self.extra}

    @classmethod
    def from_json(cls, data: dict) -> "RunInfo":
        known = {"name", "mode", "route_north_m", "route_east_m", "switching_radius_m", "ship", "lpp_m", "beam_m"}
        kw = {k: data[k] for k in known if k in data}
        return cls(**kw, extra={k: v for k, v in data.items() if k not in known})


def write_manifest(out_dir, info: RunInfo) -> pathlib.Path:
    path = pathlib.Path(out_dir) / MANIFEST
    path.write_text(json.dumps(info.to_json(), indent=2) + "\n")
    return path


def read_manifest(out_dir) -> RunInfo:
    path = pathlib.Path(out_dir) / MANIFEST
    if not path.exists():
        return RunInfo(name=pathlib.Path(out_dir).name)
    return RunInfo.from_json(json.loads(path.read_text()))


def read_states_columns(path) -> dict[str, np.ndarray]:
    """states.csv -> {column: float array}, a cell that is not a number as NaN. Raises UserError
    naming the file when a column is missing."""
    from hil.wire.errors import UserError

    path = pathlib.Path(path)
    if not path.exists():
        raise UserError(f"{path}: no such file (a run directory holds states.csv)")
    with path.open(newline="") as fh:
        reader = csv.reader(fh)
        fieldnames = next(reader, [])
        missing = [c for c in STATE_COLUMNS if c not in fieldnames]
        if missing:
            raise UserError(f"{path}: missing column(s) {', '.join(missing)}; expected {', '.join(STATE_COLUMNS)}")
        lines = fh.read().splitlines()
    n = len(fieldnames)
    try:  # numpy's parser: a tenth of the time of a float() per cell
        table = np.loadtxt(lines, delimiter=",", dtype=float, comments=None, ndmin=2) if any(lines) \
            else np.empty((0, n))
        if table.shape[1] != n:
            raise ValueError("a row of another length than the header")
    except ValueError:  # a cell that is no number (NaN), a short or long row: cell by cell
        rows = [row[:n] + [""] * (n - len(row)) for row in csv.reader(lines) if row]
        table = np.array([[_number(cell) for cell in row] for row in rows], dtype=float).reshape(-1, n)
    return {c: np.ascontiguousarray(table[:, i]) for i, c in enumerate(fieldnames)}


def _number(cell) -> float:
    try:
        return float(cell)
    except (TypeError, ValueError):
        return math.nan


def plot_track(states: dict, info: RunInfo, path, outlines: int = 14) -> pathlib.Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Circle

    fig, ax = plt.subplots(figsize=(7.5, 7.5))
    if info.route_north_m:
        ax.plot(info.route_east_m, info.route_north_m, "k--", lw=1.2, label="planned route", zorder=4)
        for i, (n, e) in enumerate(zip(info.route_north_m[1:], info.route_east_m[1:]), start=1):
            ax.plot(e, n, "ks", ms=5)
            ax.annotate(f"WP{i}", (e, n), textcoords="offset points", xytext=(6, 6))
            if info.switching_radius_m > 0:
                ax.add_patch(Circle((e, n), info.switching_radius_m, fill=False, ls=":", color="0.4",
                                    label="switching circle" if i == 1 else None))
    ax.plot(states["east_m"], states["north_m"], "b-", lw=1.5, label="ship track", zorder=2)
    t = states["t_s"]
    if info.lpp_m > 0 and len(t) > 1 and outlines > 0:
        # to scale when that is visible; on a chart many ship lengths wide, magnified (and labelled so)
        extent = max(np.nanmax(states["north_m"]) - np.nanmin(states["north_m"]),
                     np.nanmax(states["east_m"]) - np.nanmin(states["east_m"]), info.lpp_m)
        mag = max(1, math.ceil(0.06 * extent / info.lpp_m - 0.25))
        label = "ship outline" + (f" (x{mag} size)" if mag > 1 else " (to scale)")
        for i, idx in enumerate(np.linspace(0, len(t) - 1, outlines).round().astype(int)):
            e, n = ship_outline(states["north_m"][idx], states["east_m"][idx], math.radians(states["heading_deg"][idx]),
                                info.lpp_m * mag, (info.beam_m or info.lpp_m / 6) * mag)
            ax.fill(e, n, facecolor="none", edgecolor="tab:red", lw=0.8, zorder=3, label=label if i == 0 else None)
    ax.set_xlabel("east (m)")
    ax.set_ylabel("north (m)")
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="best", fontsize=8)
    ax.set_title(f"{info.name}: track against planned route" + (f" ({info.mode})" if info.mode else ""))
    fixed_margins(fig, left=0.95, right=0.2, bottom=0.6, top=0.45)
    path = pathlib.Path(path)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_timeseries(states: dict, info: RunInfo, path, faults=()) -> pathlib.Path:
    """The time series of a run; each injected fault's window (`faults`: metrics.json's ``faults``)
    shaded on every panel, named on the first."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t = states["t_s"]
    # heading unwrapped so a course through north is a curve, not a 360 deg jump
    states = dict(states)
    h = states["heading_deg"]
    ok = np.isfinite(h)
    if ok.any():
        h = h.copy()
        h[ok] = np.degrees(np.unwrap(np.radians(h[ok])))
        states["heading_deg_unwrapped"] = h
    else:
        states["heading_deg_unwrapped"] = h
    panels = [
        ("u (m/s)", [("u_mps", "surge u", "b-")]),
        ("v (m/s)", [("v_mps", "sway v", "b-")]),
        ("r (deg/s)", [("r_degps", "yaw rate r", "b-")]),
        ("heading (deg, unwrapped)", [("heading_deg_unwrapped", "heading", "b-")]),
        ("rudder (deg)", [("rudder_order_deg", "order", "r--"), ("rudder_deg", "angle", "b-")]),
        ("propeller (rpm)", [("rpm_order", "order", "r--"), ("rpm", "shaft", "b-")]),
        ("XTE (m)", [("xte_m", "cross-track error", "b-")]),
    ]
    # in a seaway: the wave-frequency motion the sensors measure on top of the true state above
    wave_h, wave_y = states.get("wave_heading_deg"), states.get("wave_sway_m")
    if wave_h is not None and wave_y is not None and np.any(np.nan_to_num(wave_h) != 0.0):
        panels.insert(4, ("waves (deg, m)", [("wave_heading_deg", "WF heading deg", "c-"),
                                             ("wave_sway_m", "WF sway m", "m-")]))
    fig, axes = plt.subplots(len(panels), 1, figsize=(8, 12), sharex=True)
    t_end = float(t[-1]) if len(t) else 0.0
    for ax, (label, series) in zip(axes, panels):
        for k, fault in enumerate(faults):
            end = fault.get("end_s")
            ax.axvspan(fault["start_s"], t_end if end is None else end, color="orange", alpha=0.2, lw=0,
                       label=fault["kind"] if ax is axes[0] and k < 6 else None)
        for col, name, style in series:
            ax.plot(t, states[col], style, lw=1.0, label=name)
        ax.set_ylabel(label, fontsize=8)
        ax.grid(True, alpha=0.3)
        if len(series) > 1 or (faults and ax is axes[0]):
            ax.legend(loc="upper right", fontsize=7)
    axes[-1].set_xlabel("time (s)")
    axes[0].set_title(f"{info.name}: motions, rudder, propeller and XTE against time")
    fixed_margins(fig, left=1.0, right=0.2, bottom=0.55, top=0.4, hspace=0.12)
    path = pathlib.Path(path)
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def _fmt(v) -> str:
    if isinstance(v, bool) or v is None:
        return str(v)
    if isinstance(v, float):
        return "nan" if math.isnan(v) else f"{v:.4g}"
    if isinstance(v, list):
        return ", ".join(_fmt(x) for x in v)
    return str(v)


_SEVERITIES = ("EMERGENCY", "ALERT", "CRITICAL", "ERROR", "WARNING", "NOTICE", "INFO", "DEBUG")  # MAV_SEVERITY 0..7


def severity_name(severity: int) -> str:
    return _SEVERITIES[severity] if 0 <= severity < len(_SEVERITIES) else str(severity)


def read_alerts(tlog_path) -> list[tuple[float, str, str]]:
    """(simulated t, severity name, text) of every STATUSTEXT in a run's tlog: the autopilot's alerts
    (heading or position lost and back; docs/field.md). Empty without a tlog. It parses the whole
    log (about 2 s for the seed route's 4 MB), so the report takes the same list from
    `plant_stats.json` (`alerts`, kept by the plant as they arrive) and reads the tlog only without it."""
    path = pathlib.Path(tlog_path)
    if not path.exists():
        return []
    from hil.wire.logs import read_tlog

    return [(float(t), severity_name(msg.severity), str(msg.text).rstrip("\x00"))
            for t, msg in read_tlog(path) if msg.get_type() == "STATUSTEXT"]


def run_alerts(out_dir) -> list[tuple[float, str, str]]:
    """A run directory's alerts: from `plant_stats.json` when it has them, else from the tlog."""
    out_dir = pathlib.Path(out_dir)
    stats_path = out_dir / "plant_stats.json"
    if stats_path.exists():
        try:
            recorded = json.loads(stats_path.read_text()).get("alerts")
        except (OSError, ValueError):
            recorded = None
        if isinstance(recorded, list):
            return [(float(t), severity_name(int(sev)), str(text)) for t, sev, text in recorded]
    return read_alerts(out_dir / "mavlink.tlog")


def write_report_md(out_dir, info: RunInfo, metrics: dict, source: str | None = None) -> pathlib.Path:
    """report.md: the metrics table (one row per key, in the order of `metrics`), the per-leg table,
    the alerts, the plots and the directory's files. `source` says where the states came from when
    they are not the run's own states.csv (`hil report DIR`)."""
    out_dir = pathlib.Path(out_dir)
    lines = [f"# Run report: {info.name}", ""]
    if info.mode:
        lines.append(f"Mode: **{info.mode}**" + (f", ship {info.ship}" if info.ship else ""))
        lines.append("")
    if metrics.get("late_ticks"):
        lines.append(f"The plant ran late: {metrics['late_ticks']} ticks went out more than "
                     f"{_fmt(metrics.get('late_tick_tolerance_ms'))} ms (a tenth of the wall control period) after "
                     f"their instant, p99 {_fmt(metrics.get('tick_late_p99_ms'))} ms, worst "
                     f"{_fmt(metrics.get('tick_late_max_ms'))} ms: the machine did not keep up with speed "
                     f"{_fmt(metrics.get('speed'))}, and the timing figures are those of a slower run.")
        lines.append("")
    if source:
        lines += [f"Rebuilt: {source}.", ""]
    lines += ["## Metrics", "", "| metric | value |", "|---|---|"]
    for key, value in metrics.items():
        if key in ("legs", "faults", "alerts"):
            continue
        lines.append(f"| {key} | {_fmt(value)} |")
    legs = metrics.get("legs") or []
    if legs and isinstance(legs, list) and isinstance(legs[0], dict):
        keys = [k for k in legs[0] if k != "leg" and not isinstance(legs[0][k], (list, dict))]
        lines += ["", "## Per leg", "", "| leg | " + " | ".join(keys) + " |", "|---" * (len(keys) + 1) + "|"]
        for i, leg in enumerate(legs, start=1):
            lines.append(f"| {leg.get('leg', i)} | " + " | ".join(_fmt(leg.get(k)) for k in keys) + " |")
    faults = metrics.get("faults") or []
    if faults:
        lines += ["", "## Injected faults (shaded on the time series)", "", "| kind | start (s) | end (s) | fields |",
                  "|---|---|---|---|"]
        for f in faults:
            fields = ", ".join(f"{k} = {_fmt(v)}" for k, v in f.items() if k not in ("kind", "start_s", "end_s"))
            lines.append(f"| {f['kind']} | {_fmt(f['start_s'])} | {'end of run' if f.get('end_s') is None else _fmt(f['end_s'])} "
                         f"| {fields or '-'} |")
    states = metrics.get("alerts") or []
    if states and isinstance(states, list) and isinstance(states[0], dict):
        lines += ["", "## Alert states (IEC 62923: every change)", "", "| t (s) | id | severity | state | text |",
                  "|---|---|---|---|---|"]
        lines += [f"| {_fmt(a.get('t_s'))} | {a.get('id')} | {a.get('severity')} | {a.get('state')} | {a.get('text')} |"
                  for a in states]
    alerts = run_alerts(out_dir)
    if alerts:
        lines += ["", "## Alerts (the autopilot's STATUSTEXT, as in mavlink.tlog)", "", "| t (s) | severity | text |",
                  "|---|---|---|"]
        lines += [f"| {t:.1f} | {severity} | {text} |" for t, severity, text in alerts]
    lines += ["", "## Track (as the seed paper's Fig. 6)", "", "![track](track.png)", "",
              "## Time series (as the seed paper's Fig. 7)", "", "![time series](timeseries.png)", ""]
    files = [p.name for p in sorted(out_dir.iterdir()) if p.is_file() and p.name != "report.md"]
    lines += ["## Files", ""] + [f"- `{name}`" for name in files] + [""]
    path = out_dir / "report.md"
    path.write_text("\n".join(lines))
    return path


DRAW_TIMEOUT_S = 120.0  # a forked drawing not ended by then (a few tenths of a second, normally) is redrawn here


def _fork_allowed() -> bool:
    """Whether a child may be forked to draw: the platform forks, this process runs no other thread
    (a fork copies the locks other threads hold; the runner has joined its own by then, while a
    pytest-xdist or dask worker has its own threads) and is no daemon (multiprocessing gives those
    no children)."""
    import multiprocessing

    return ("fork" in multiprocessing.get_all_start_methods() and threading.active_count() == 1
            and not multiprocessing.current_process().daemon)


def _draw_and_exit(plot, args) -> None:
    """The forked child: draw, then leave at once by its exit status alone (no handler, no flush of
    the buffers it inherited: the parent's output is not written twice)."""
    try:
        plot(*args)
    except BaseException:
        os._exit(1)
    os._exit(0)


class Drawing:
    """`plot(*args)` (a plot function that writes its file) drawn in a forked child, where one may be
    forked (`_fork_allowed`), while this process goes on; else drawn here at once, before anything
    the caller draws next (the order of the sequential path, whose errors it raises). The child inherits
    matplotlib imported (the caller imports it first) and the data, and says only whether it
    succeeded (its exit status). `wait()` joins it; when the child failed in any way (an exception,
    a signal, no end within DRAW_TIMEOUT_S: it is killed then) the plot is drawn again here, so the
    error is the one the sequential path raises, raised here, and never a hang."""

    def __init__(self, plot, *args):
        self.plot, self.args, self.proc = plot, args, None
        if _fork_allowed():
            import multiprocessing

            proc = multiprocessing.get_context("fork").Process(target=_draw_and_exit, args=(plot, args),
                                                               name=f"report-{plot.__name__}")
            try:
                proc.start()
            except OSError:  # no process to be had (EAGAIN, ENOMEM): drawn here
                proc = None
            self.proc = proc
        if self.proc is None:
            plot(*args)

    def wait(self, redraw: bool = True) -> None:
        """The plot drawn: the child's end awaited (the plot drawn here again if it failed), or nothing
        to wait for (drawn here already). `redraw=False` (the caller failed meanwhile) only awaits the
        child."""
        proc, self.proc = self.proc, None
        if proc is None:
            return
        proc.join(DRAW_TIMEOUT_S)
        if proc.exitcode is None:
            proc.kill()
            proc.join()
        if proc.exitcode != 0 and redraw:
            self.plot(*self.args)


def draw_plots(states: dict, info: RunInfo, out_dir, faults=()) -> None:
    """track.png and timeseries.png of a run directory, at the same time: the track in a forked child
    (`Drawing`) while this process draws the time series (the larger of the two), or one after the
    other, the track first, where no child may be forked."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot  # noqa: F401  (before the fork: the child inherits it imported)

    out_dir = pathlib.Path(out_dir)
    track = Drawing(plot_track, states, info, out_dir / "track.png")
    try:
        plot_timeseries(states, info, out_dir / "timeseries.png", faults=faults)
    except BaseException:
        track.wait(redraw=False)
        raise
    track.wait()


def build_report(out_dir, info: RunInfo | None = None, metrics: dict | None = None) -> pathlib.Path:
    """Plots (`draw_plots`) and report.md for a run directory; returns the report path."""
    out_dir = pathlib.Path(out_dir)
    info = info or read_manifest(out_dir)
    states = read_states_columns(out_dir / "states.csv")
    if metrics is None:
        mpath = out_dir / "metrics.json"
        metrics = json.loads(mpath.read_text()) if mpath.exists() else {}
    draw_plots(states, info, out_dir, faults=metrics.get("faults") or ())
    return write_report_md(out_dir, info, metrics)


# ------------------------------------------------------------------ states from the wire logs

def run_info_from_scenario_file(path, mode: str = "") -> RunInfo:
    """RunInfo (route, switching radius, ship size, origin) from a scenario file."""
    from hil.wire.node import plant_device_addresses
    from hil.wire.scenario import load_scenario
    from plant_emulator.ships import load_ship

    scenario = load_scenario(path)
    ship = load_ship(scenario.ship)
    points = scenario.route.waypoints_ne_m
    return RunInfo(name=scenario.name, mode=mode, route_north_m=[p[0] for p in points],
                   route_east_m=[p[1] for p in points], switching_radius_m=scenario.route.switch_radius_lpp * ship.Lpp,
                   ship=ship.name, lpp_m=ship.Lpp, beam_m=ship.B,
                   extra={"origin_lat_deg": scenario.origin.lat_deg, "origin_lon_deg": scenario.origin.lon_deg,
                          "plant_address": 0x10, "plant_addresses": plant_device_addresses(),
                          "autopilot_address": 0x20})


def states_from_logs(out_dir, info: RunInfo | None = None, can_profile: str | None = None) -> list[dict]:
    """Rebuild the states.csv rows of a wire run from `mavlink.tlog` (pymavlink) and `can.log` (candump,
    decoded through the DBC profile with cantools), one row per tick marker.

    A tick is a HIL_STATE_QUATERNION the plant sent (its time_usec is the tick time). Per tick: lat/lon
    from 129025 (north/east from them about the run's origin), heading from 127250, yaw rate from
    127251, rudder angle from 127245 position, shaft rpm from the profile's first message for it, as
    the autopilot reads it (EEC1 on the default profile; each from its plant device, the compass aside),
    rudder order from 127245 angle order and rpm order from TSC1 (from the autopilot's address), XTE
    from NAV_CONTROLLER_OUTPUT and the waypoint from MISSION_CURRENT (the latest at each tick). u and v
    are the latest fix's ground velocity (cm/s, as HIL_STATE_QUATERNION carries it with each tick) in
    the body frame, i.e. through the water only in calm water. Values are the
    measured ones: with sensor noise or latency configured they differ from the true states.csv.
    """
    from hil.wire.codecs.can import CanProfile
    from hil.wire.errors import UserError
    from hil.wire.geodesy import GeoOrigin, to_local
    from hil.wire.logs import read_candump, read_tlog

    out_dir = pathlib.Path(out_dir)
    info = info or read_manifest(out_dir)
    ex = info.extra
    if "origin_lat_deg" not in ex:
        raise UserError(f"{out_dir / MANIFEST}: no origin_lat_deg/origin_lon_deg; give --scenario")
    origin = GeoOrigin(ex["origin_lat_deg"], ex["origin_lon_deg"])
    from hil.wire.node import plant_device_addresses

    autopilot_sa = ex.get("autopilot_address", 0x20)
    # the plant's devices (run.json's plant_addresses; a run before them sent everything from
    # plant_address), the magnetic compass aside: the states are the gyro's heading
    devices = ex.get("plant_addresses") or plant_device_addresses()
    plant_sas = {a for key, a in devices.items() if key != "compass"} | {ex.get("plant_address", 0x10)}

    # MAVLink: events in log order, keyed by tick
    ticks: list[int] = []
    per_tick: dict[int, dict] = {}
    current = None
    mav_by_time: list = []
    for stamp, msg in read_tlog(out_dir / "mavlink.tlog"):
        mtype = msg.get_type()
        src = msg.get_srcComponent()
        if mtype == "HIL_STATE_QUATERNION":
            # the plant's HIL_STATE_QUATERNION carries the latest fix's ground velocity (the HIL_GPS
            # vn/ve, to the same cm/s), and it goes every tick whatever the autopilot reads
            current = int(msg.time_usec)
            ticks.append(current)
            per_tick[current] = {"yaw_rate": float(msg.yawspeed), "vn": msg.vx * 0.01, "ve": msg.vy * 0.01}
        mav_by_time.append((int(round(stamp * 1e6)), mtype, msg, src))
    answers: dict[int, dict] = {}
    for t_usec, mtype, msg, _src in mav_by_time:
        slot = answers.setdefault(t_usec, {})
        if mtype == "NAV_CONTROLLER_OUTPUT":
            slot["xte"] = float(msg.xtrack_error)
        elif mtype == "MISSION_CURRENT":
            slot["wp"] = int(msg.seq)

    # CAN: the latest value of each signal at each log time (the plant logs at the tick's time)
    profile = CanProfile.load(can_profile or ex.get("can_profile", "default"))
    profile.read_first_only()  # each quantity from the message the autopilot reads it from
    can_at: dict[int, dict] = {}
    for frame in read_candump(out_dir / "can.log"):
        decoded = profile.decode_frame(frame)
        if decoded is None or (decoded.source not in plant_sas and decoded.source != autopilot_sa):
            continue
        slot = can_at.setdefault(int(round(frame.timestamp * 1e6)), {})
        for key, value in decoded.values.items():
            if value is None:
                continue
            if decoded.source == autopilot_sa and key in ("rudder_order", "rpm_order", "xte"):
                slot[key] = value
            elif decoded.source in plant_sas and key not in ("rudder_order", "rpm_order", "xte"):
                slot[key] = value

    # every value logged at or before a tick's time counts for that tick (lockstep answers are logged
    # at the tick's own time; in realtime the latest answer is the previous tick's, as in states.csv)
    events = sorted(list(can_at.items()) + list(answers.items()), key=lambda kv: kv[0])
    rows = []
    last: dict = {}
    i = 0
    for t_usec in ticks:
        while i < len(events) and events[i][0] <= t_usec:
            last.update(events[i][1])
            i += 1
        tick = per_tick[t_usec]
        if "lat" not in last or "heading" not in last:
            continue
        north, east = to_local(last["lat"], last["lon"], origin)
        psi = last["heading"]
        vn, ve = tick["vn"], tick["ve"]
        rows.append({"t_s": t_usec * 1e-6, "north_m": north, "east_m": east, "lat_deg": last["lat"],
                     "lon_deg": last["lon"], "heading_deg": math.degrees(psi),
                     "u_mps": vn * math.cos(psi) + ve * math.sin(psi), "v_mps": -vn * math.sin(psi) + ve * math.cos(psi),
                     "r_degps": math.degrees(last.get("yaw_rate", tick["yaw_rate"])),
                     "rudder_deg": math.degrees(last.get("rudder_position", math.nan)),
                     "rudder_order_deg": math.degrees(last.get("rudder_order", math.nan)),
                     "rpm": last.get("rpm", math.nan), "rpm_order": last.get("rpm_order", math.nan),
                     "xte_m": last.get("xte", math.nan), "wp_index": int(last.get("wp", 0))})
    return rows


def _autopilot_events(out_dir, info: RunInfo, profile):
    """What the autopilot said, in log order with its simulated-time stamp (microseconds), from both
    logs: ``rudder_order`` / ``rpm_order`` decoded from its CAN frames (127245, TSC1) through the
    profile, ``mav_orders`` (HIL_ACTUATOR_CONTROLS), ``xte`` (NAV_CONTROLLER_OUTPUT), ``wp`` and
    ``complete`` (MISSION_CURRENT). Each a list of (t_usec, value)."""
    from hil.wire.codecs.mavlink import mavlink2
    from hil.wire.logs import read_candump, read_tlog
    from hil.wire.node import AUTOPILOT_ADDRESS

    autopilot_sa = info.extra.get("autopilot_address", AUTOPILOT_ADDRESS)
    events: dict[str, list] = {"rudder_order": [], "rpm_order": [], "mav_orders": [], "xte": [], "wp": [],
                               "complete": []}
    for frame in read_candump(pathlib.Path(out_dir) / "can.log"):
        decoded = profile.decode_frame(frame, sources=(autopilot_sa,))
        if decoded is None:
            continue
        t_usec = int(round(frame.timestamp * 1e6))
        # as the plant takes them (plant_emulator.emulator._handle_can): a TSC1 carries the rpm order
        # (its last CAN frame of an answer), another frame with an angle order the rudder order
        if "rpm_order" in decoded.values:
            if decoded.values["rpm_order"] is not None:
                events["rpm_order"].append((t_usec, decoded.values["rpm_order"]))
        elif decoded.values.get("rudder_order") is not None:
            events["rudder_order"].append((t_usec, decoded.values["rudder_order"]))
    for stamp, msg in read_tlog(pathlib.Path(out_dir) / "mavlink.tlog"):
        mtype, t_usec = msg.get_type(), int(round(stamp * 1e6))
        if mtype == "HIL_ACTUATOR_CONTROLS":
            events["mav_orders"].append((t_usec, msg))
        elif mtype == "NAV_CONTROLLER_OUTPUT":
            events["xte"].append((t_usec, float(msg.xtrack_error)))
        elif mtype == "MISSION_CURRENT":
            events["wp"].append((t_usec, int(msg.seq)))
            if getattr(msg, "mission_state", 0) == mavlink2.MISSION_STATE_COMPLETE:  # the plant ends the run on it
                events["complete"].append((t_usec, True))
    return events


class _Latest:
    """The latest value of one event list at or before a time (events in log order)."""

    def __init__(self, events, initial):
        self.events, self.i, self.value = events, 0, initial

    def at(self, t_usec: int):
        while self.i < len(self.events) and self.events[self.i][0] <= t_usec:
            self.value = self.events[self.i][1]
            self.i += 1
        return self.value


def replay_states_from_logs(out_dir, scenario, info: RunInfo | None = None) -> list[dict]:
    """The true states.csv rows of a wire run, rebuilt from its logs: the orders the autopilot sent
    (`can.log` decoded through the DBC profile, or HIL_ACTUATOR_CONTROLS in `mavlink.tlog` when the run
    took its orders from MAVLink) replayed through the plant model of `scenario` from its start state.

    Why a replay and not the decoded sensor values (`states_from_logs`): the wire carries measurements,
    position to 1e-7 deg (1.1 cm north, 0.9 cm east here), rudder angle to 0.0001 rad, and with
    `[sensors]` noise and latency too, while the run's metrics are those of the true track. The true
    track is a function of the orders alone, and the plant applies each order it logs from the moment
    it logs it (stamped with the simulated time of the step it acts on), so the replay gives the
    plant's own states.csv row for row, noise or not. XTE and waypoint are the autopilot's
    (NAV_CONTROLLER_OUTPUT, MISSION_CURRENT), as the plant records them. The run ends where the plant
    ended it: at the tick the mission was complete, at the run's duration, or at the logs' end.
    """
    from hil.wire.codecs import mavlink as mav
    from hil.wire.codecs.can import CanProfile
    from hil.wire.geodesy import to_geodetic
    from plant_emulator.scenario_plant import faults_of, ship_of, simulator_of, state_row, waves_of

    out_dir = pathlib.Path(out_dir)
    info = info or read_manifest(out_dir)
    ex = info.extra
    ship = ship_of(scenario)
    profile = CanProfile.load(ex.get("can_profile", "default"))
    events = _autopilot_events(out_dir, info, profile)
    sim = simulator_of(scenario, ship, faults=faults_of(scenario))  # the gear and engine faults, as the plant ran them
    waves = waves_of(scenario, ship)  # the wave-frequency columns of the row, as the plant records them
    st = sim.state
    rudder_limit, rpm_max = ship.rudder_limit, ship.n_max * 60.0
    if ex.get("orders", "can") == "mavlink":
        parsed = [(t, mav.parse_hil_actuator_controls(m, rudder_limit, rpm_max)) for t, m in events["mav_orders"]]
        parsed = [(t, o) for t, o in parsed if o is not None]
        rudder = _Latest([(t, o.rudder_order_rad) for t, o in parsed], st.delta)
        rpm = _Latest([(t, o.rpm_order) for t, o in parsed], st.n * 60.0)
    else:
        rudder, rpm = _Latest(events["rudder_order"], st.delta), _Latest(events["rpm_order"], st.n * 60.0)
    xte, wp, complete = _Latest(events["xte"], 0.0), _Latest(events["wp"], 1), _Latest(events["complete"], False)
    stamps = [e[-1][0] for e in events.values() if e]
    end_usec = max(stamps) if stamps else 0
    duration = float(ex.get("duration_s", scenario.duration_s))
    steps_per_tick = max(1, round(scenario.control_period_s / scenario.dt_s))
    rows, step = [], 0
    while True:
        st = sim.state
        t_usec = mav.time_to_usec(st.t)
        delta_order, rpm_order = rudder.at(t_usec), rpm.at(t_usec)
        if step % steps_per_tick == 0:
            rows.append(state_row(st, to_geodetic(st.north, st.east, scenario.origin), delta_order, rpm_order,
                                  xte.at(t_usec), wp.at(t_usec), waves))
            if complete.at(t_usec) or st.t >= duration - 1e-9 or t_usec >= end_usec:
                break
        sim.step(delta_order, rpm_order / 60.0)
        step += 1
    return rows


def rebuilt_metrics(out_dir, rows, scenario, info: RunInfo) -> dict:
    """The metrics of a run rebuilt from its records, as `hil run` computed them: the track metrics
    of `rows` (`hil.bench.closed_loop.run_metrics`: scenario, controller, ship, speed setpoint), then
    the run's own figures (`run_figures`: mode, lockstep time-outs, realtime timing) from
    `plant_stats.json` and the manifest, where the directory has them, and the ``alerts`` from
    `autopilot_stats.json` when it is there (the logs do not hold the alert states)."""
    from hil.bench.closed_loop import autopilot_config_from_scenario, load_scenario_ship, run_metrics
    from hil.bench.runner import autopilot_alerts, run_figures

    if info.extra.get("controller"):  # `hil run --controller` overrides the file's
        scenario = scenario.with_controller(info.extra["controller"])
    ship = load_scenario_ship(scenario)
    metrics = run_metrics(rows, scenario, autopilot_config_from_scenario(scenario, ship), ship.name, ship.rudder_rate)
    stats_path = pathlib.Path(out_dir) / "plant_stats.json"
    stats = json.loads(stats_path.read_text()) if stats_path.exists() else None
    metrics.update(run_figures(info.mode or None, info.extra.get("speed"), stats, info.extra.get("host_steal_ms")))
    if (pathlib.Path(out_dir) / "autopilot_stats.json").exists():  # the autopilot's alert states, as kept
        metrics["alerts"] = autopilot_alerts(out_dir, info.mode or None)
    return metrics


def scenario_of_run(out_dir, info: RunInfo, scenario_path=None):
    """The scenario a run directory was run from: `scenario_path` if given, else the manifest's."""
    from hil.wire.errors import UserError
    from hil.wire.scenario import load_scenario

    path = scenario_path or info.extra.get("scenario_path")
    if not path:
        raise UserError(f"{pathlib.Path(out_dir) / MANIFEST}: no scenario_path; give --scenario FILE")
    if not pathlib.Path(path).exists():
        raise UserError(f"{path}: the run's scenario file is gone; give --scenario FILE")
    return load_scenario(path)


def rebuild_from_logs(out_dir, info: RunInfo | None = None, scenario_path=None) -> pathlib.Path:
    """`hil report DIR`: the run's true states replayed from the logs (`replay_states_from_logs`) ->
    states_from_logs.csv, metrics computed from them as `hil run` computes its own
    (metrics_from_logs.json), plots and report.md. For a run whose scenario file is unchanged, the
    report's rows equal those of the run's own report (tests/test_report_rebuild.py)."""
    from hil.wire.records import read_states_csv, write_metrics_json, write_states_csv

    out_dir = pathlib.Path(out_dir)
    info = info or read_manifest(out_dir)
    scenario = scenario_of_run(out_dir, info, scenario_path)
    rows = replay_states_from_logs(out_dir, scenario, info)
    write_states_csv(out_dir / "states_from_logs.csv", rows)
    # the metrics from the rows as written, as the run computes its own from states.csv
    metrics = rebuilt_metrics(out_dir, read_states_csv(out_dir / "states_from_logs.csv"), scenario, info)
    write_metrics_json(out_dir / "metrics_from_logs.json", metrics)
    states = read_states_columns(out_dir / "states_from_logs.csv")
    draw_plots(states, info, out_dir)
    return write_report_md(out_dir, info, metrics,
                           source="states replayed from the orders in can.log and mavlink.tlog (states_from_logs.csv)")
