"""The fault matrix behind `hil faults [MATRIX.toml]`: one two-process run of a base scenario per row,
each row with its own `[[faults]]`, judged against what the row expects, and the table of the verdicts
(faults.md, faults.json). The shipped matrix is faults/seed_matrix.toml (every fault kind on the seed
route); the file format and the columns are in docs/faults.md ("The fault matrix").

    [matrix]
    name = "seed"
    scenario = "../scenarios/seed_route.toml"   # relative to the matrix file
    speed = 10.0                                # the accelerated rows' speed (default 10)

    [[row]]
    id = "rudder_stuck"            # unique; default the first fault's kind
    mode = "lockstep"              # lockstep (default), accelerated or realtime
    expect_alert = "steering_failure"   # the alert id expected after onset ("" or absent: none)
    alert_limit_s = 30.0           # ... raised within this of onset (absent: at any time)
    safe_state = "track"           # track (held throughout), standby or heading (entered), any
    route = true                   # the route must be completed (default true)
    max_rms_xte_settled_m = 5.0    # optional bound on the settled RMS XTE
    duration_s = 600.0             # optional: the scenario's duration for this row
    [[row.faults]]                 # the scenario's [[faults]] for this row
    kind = "rudder_stuck"
    start_s = 300.0
    end_s = 360.0

What is measured, per row (`evaluate`), from the run directory alone:

- alerts: the autopilot's own record (autopilot_stats.json ``alerts``, ``{t_s, id, severity, state,
  text}``, which metrics.json's ``alerts`` copy), taken from its clock to the plant's
  (`autopilot_clock`); without it metrics.json's, else the STATUSTEXT the plant heard
  (plant_stats.json), the ids found from the texts of `autopilot.alarms`.
  "Raised after onset" is the first raising of the expected id at or after the first fault's start;
- the mode: the autopilot's HEARTBEAT custom mode in mavlink.tlog (`autopilot.vehicle`);
- |XTE| during the faults' window and after it: the distance of the true position (states.csv) from
  the nearest leg of the route, so the corner a wheel-over turn cuts is not counted as an error;
- the route: metrics.json ``reached``;
- the logs: the plant's frames in can.log (all but the autopilot's, network management aside)
  equal its ``can_sent`` counter, mavlink.tlog decodes with pymavlink without a bad packet, and
  states.csv has a row every control period (a killed plant's outage aside).

Rows run in parallel on threads (each run is two OS processes; `hil.bench.runner.run_over_wire` gives
every run its own MAVLink port and bus), `default_workers()` of them by default (one per core).
"""

from __future__ import annotations

import concurrent.futures
import json
import math
import pathlib
import shutil
import sys
import time
import traceback
from dataclasses import asdict, dataclass, field

import numpy as np

from hil.wire.errors import ConfigError, UserError
from hil.wire.schema import Table, read_toml

from hil.bench.runner import autopilot_clock

DEFAULT_MATRIX = pathlib.Path(__file__).resolve().parents[2] / "faults" / "seed_matrix.toml"
MODES = ("lockstep", "accelerated", "realtime")
SAFE_STATES = ("track", "standby", "heading", "any")
DEFAULT_SPEED = 10.0
# network management the plant's nodes send on their own (address claims, ISO requests and their
# answers, heartbeats, product information): not counted in the plant's can_sent
NETWORK_PGNS = frozenset((59392, 59904, 60928, 126993, 126996, 126464))
# states.csv: a gap longer than this many control periods is a hole in the record
GAP_PERIODS = 1.5


@dataclass(frozen=True)
class Row:
    """One row of the matrix (module doc): the faults and what they are expected to do."""

    id: str
    faults: tuple            # raw [[faults]] tables, validated against the scenario
    mode: str = "lockstep"
    expect_alert: str | None = None
    alert_limit_s: float | None = None
    safe_state: str = "track"
    route: bool = True
    max_rms_xte_settled_m: float | None = None
    duration_s: float | None = None

    @property
    def kinds(self) -> str:
        return ", ".join(dict.fromkeys(f["kind"] for f in self.faults))


@dataclass(frozen=True)
class Matrix:
    path: str
    name: str
    scenario_path: str
    base: dict
    speed: float
    rows: tuple


def _row_scenario(base: dict, row: Row) -> dict:
    data = json.loads(json.dumps(base))  # a deep copy of plain TOML data
    data["faults"] = [dict(f) for f in row.faults]
    if row.duration_s is not None:
        data.setdefault("scenario", {})["duration_s"] = row.duration_s
    return data


def load_matrix(path) -> Matrix:
    """Read and validate a matrix file: every field is checked, and every row's scenario (the base
    with the row's faults) is built through the scenario schema and the fault parser for the row's
    mode, so a bad matrix is refused before anything runs, with a ConfigError naming the field
    (``row[2].faults[0].value``)."""
    from hil.wire.scenario import scenario_from_dict

    from plant_emulator.faults import KINDS, PROCESS_KINDS
    from plant_emulator.scenario_plant import faults_of

    path = pathlib.Path(path)
    data = read_toml(path)
    root = Table(path, "", data)
    m = root.table("matrix")
    name = m.string("name", path.stem)
    scenario_rel = m.string("scenario")
    speed = m.number("speed", DEFAULT_SPEED, positive=True)
    m.finish()
    scenario_path = (path.parent / scenario_rel).resolve()
    base = read_toml(scenario_path)
    if "faults" in base:
        raise ConfigError(path, "matrix.scenario", f"{scenario_path} declares [[faults]] of its own; "
                          "the matrix gives each row its faults")
    raw_rows = root.raw("row")
    root.finish()
    if not isinstance(raw_rows, list) or not raw_rows:
        raise ConfigError(path, "row", "expected one or more [[row]] tables")
    rows, ids = [], set()
    for i, entry in enumerate(raw_rows):
        t = Table(path, f"row[{i}]", entry)
        faults = t.raw("faults")
        if not isinstance(faults, list) or not faults or not all(isinstance(f, dict) for f in faults):
            raise t.error("faults", "expected one or more [[row.faults]] tables")
        kind0 = faults[0].get("kind")
        row_id = t.string("id", kind0 if isinstance(kind0, str) and kind0 else None)
        if row_id is None:
            raise t.error("id", "missing (required when the first fault names no kind)")
        if row_id in ids:
            raise t.error("id", f"{row_id!r} is the id of an earlier row")
        ids.add(row_id)
        expect = t.raw("expect_alert", "")
        if not isinstance(expect, str):
            raise t.error("expect_alert", f"expected an alert id or \"\", got {expect!r}")
        row = Row(id=row_id, faults=tuple(faults), mode=t.string("mode", "lockstep", choices=MODES),
                  expect_alert=expect or None, alert_limit_s=t.number("alert_limit_s", None, positive=True),
                  safe_state=t.string("safe_state", "track", choices=SAFE_STATES),
                  route=t.boolean("route", True),
                  max_rms_xte_settled_m=t.number("max_rms_xte_settled_m", None, positive=True),
                  duration_s=t.number("duration_s", None, positive=True))
        t.finish()
        _check_alert_id(path, f"row[{i}].expect_alert", row.expect_alert)
        try:
            scenario = scenario_from_dict(_row_scenario(base, row), str(path))
            faults_of(scenario, mode=row.mode)
        except ConfigError as exc:
            key = exc.key or ""
            raise ConfigError(path, f"row[{i}].{key}" if key else f"row[{i}]", exc.expected) from None
        for j, f in enumerate(row.faults):
            if f.get("kind") not in KINDS and f.get("kind") not in PROCESS_KINDS:
                raise ConfigError(path, f"row[{i}].faults[{j}].kind", f"unknown kind {f.get('kind')!r}")
        rows.append(row)
    return Matrix(path=str(path), name=name, scenario_path=str(scenario_path), base=base, speed=speed,
                  rows=tuple(rows))


def _check_alert_id(path, key: str, alert_id: str | None) -> None:
    if alert_id is None:
        return
    known = alert_ids()
    if alert_id not in known:
        raise ConfigError(path, key, f"expected one of the autopilot's alert ids ({', '.join(sorted(known))}), "
                          f"got {alert_id!r}")


# the alert set of a track control system (IEC 62065, IMO MSC.74(69) Annex 2) a row may expect
IEC_62065_IDS = frozenset(("position_lost", "heading_lost", "heading_monitor", "off_track", "off_heading",
                           "course_difference", "steering_failure", "propulsion_failure", "low_speed",
                           "wheel_over", "end_of_track", "plant_link_lost"))


def alert_ids() -> set:
    """Every alert id a row may expect: the track control system's set and whatever else the
    autopilot raises (`autopilot.alarms`, the navigation filter's included)."""
    from autopilot import alarms

    ids = {spec.id for spec in vars(alarms).values() if isinstance(spec, alarms.AlertSpec)}
    return ids | set(getattr(alarms, "ALERTS", {})) | IEC_62065_IDS


# ---------------------------------------------------------------- what a run directory says

def _run_clock(out: pathlib.Path):
    """`autopilot_clock` of the run in `out`, given its mode (plant_stats.json's): a lockstep run's
    is the identity, without parsing its tlog."""
    return autopilot_clock(out, (_json(out / "plant_stats.json") or {}).get("mode"))


def run_alerts(out: pathlib.Path, clock=None) -> list[dict]:
    """The run's alert records ``{t_s, id, severity, state, text}`` in time order (module doc); the
    autopilot's own record is taken to the plant's time by `clock` (default `autopilot_clock`)."""
    pilot = _json(out / "autopilot_stats.json") or {}
    own = [a for a in pilot.get("alerts", []) if isinstance(a, dict)]
    if own:  # what metrics.json's alerts copy, on the autopilot's clock
        clock = _run_clock(out) if clock is None else clock
        return sorted(({**a, "t_s": clock(float(a["t_s"]))} for a in own), key=lambda a: a["t_s"])
    metrics = _json(out / "metrics.json") or {}
    if isinstance(metrics.get("alerts"), list) and metrics["alerts"]:
        return sorted(metrics["alerts"], key=lambda a: a.get("t_s", 0.0))
    records = []
    by_text = _alert_texts()
    plant = _json(out / "plant_stats.json") or {}
    for entry in plant.get("alerts", []):
        t, _severity, text = entry
        found = by_text.get(text)
        if found is not None:
            records.append({"t_s": float(t), "id": found[0], "severity": found[1], "state": found[2],
                            "text": text})
    records.sort(key=lambda a: a["t_s"])
    return records


def _alert_texts() -> dict:
    from autopilot import alarms

    out = {}
    for spec in vars(alarms).values():
        if isinstance(spec, alarms.AlertSpec):
            out[spec.raised_text] = (spec.id, spec.severity, "active")
            out.setdefault(spec.cleared_text, (spec.id, spec.severity, "normal"))
    return out


def raised(record: dict) -> bool:
    """An alert record that raises its alert (IEC 62923 active states, or this bench's ``active``)."""
    return str(record.get("state", "")).startswith("active")


def mode_timeline(out: pathlib.Path, clock=None) -> list[tuple[float, str]]:
    """(t, mode), in time order: every HEARTBEAT of the autopilot in the run's tlog (its custom mode)
    and every mode change in the autopilot's own record (autopilot_stats.json ``modes``, its clock
    taken to the plant's by `clock`, default `autopilot_clock`), which holds the changes nobody heard
    (the plant gone)."""
    from hil.wire.logs import read_tlog
    from hil.wire.node import AUTOPILOT_COMPONENT

    from autopilot.vehicle import mode_of_custom

    out_modes = []
    path = out / "mavlink.tlog"
    if path.exists():
        for t, msg in read_tlog(path):
            if msg.get_type() == "HEARTBEAT" and msg.get_srcComponent() == AUTOPILOT_COMPONENT:
                mode = mode_of_custom(msg.custom_mode)
                if mode is not None:
                    out_modes.append((float(t), mode))
    pilot = _json(out / "autopilot_stats.json") or {}
    own = [m for m in pilot.get("modes", []) if isinstance(m, dict)]
    if own:
        clock = _run_clock(out) if clock is None else clock
        out_modes += [(clock(float(m["t_s"])), m["mode"]) for m in own]
    return sorted(out_modes)


def route_distance(north, east, route) -> np.ndarray:
    """Distance of each position from the nearest leg (segment) of the route, metres."""
    p = np.stack([np.asarray(north, float), np.asarray(east, float)], axis=1)
    pts = np.asarray(route, float)
    best = np.full(len(p), np.inf)
    for a, b in zip(pts[:-1], pts[1:]):
        d = b - a
        s = np.clip(((p - a) @ d) / float(d @ d), 0.0, 1.0)
        best = np.minimum(best, np.hypot(*(p - (a + s[:, None] * d)).T))
    return best


def logs_check(out: pathlib.Path, period_s: float, outages=()) -> tuple[bool, str]:
    """(complete, what was found): can.log against the plant's can_sent, the tlog decoded, the
    states record without holes (an outage window (start, end) of a killed plant aside)."""
    from pymavlink import mavutil

    from hil.wire.codecs import nmea2000 as n2k
    from hil.wire.logs import read_candump
    from hil.wire.records import read_states_csv

    problems, found = [], []
    plant = _json(out / "plant_stats.json")
    info = _json(out / "run.json") or {}
    pilot_address = (info.get("extra") or info).get("autopilot_address", 0x20)
    if plant is None:
        problems.append("no plant_stats.json")
    else:
        try:
            frames = read_candump(out / "can.log")
        except (UserError, OSError) as exc:
            frames = None
            problems.append(f"can.log unreadable ({exc})")
        if frames is not None:
            own = network = 0
            for f in frames:
                if not f.is_extended_id:
                    own += 1
                    continue
                parsed = n2k.parse_id(f.arbitration_id)
                if parsed.source == pilot_address:
                    continue
                own += 1
                network += parsed.pgn in NETWORK_PGNS
            sent = int(plant.get("can_sent", -1))
            found.append(f"can.log {own} plant frames, can_sent {sent}")
            if not own - network <= sent <= own:
                problems.append(f"can.log holds {own} plant frames ({network} network management), "
                                f"the plant counted {sent} sent")
    try:
        conn = mavutil.mavlink_connection(str(out / "mavlink.tlog"), dialect="ardupilotmega")
        count = bad = 0
        while True:
            msg = conn.recv_match()
            if msg is None:
                break
            if msg.get_type() == "BAD_DATA":
                bad += 1
            else:
                count += 1
        conn.close()
        found.append(f"tlog {count} messages")
        if bad or not count:
            problems.append(f"mavlink.tlog: {bad} bad packets of {count + bad}")
    except Exception as exc:  # pymavlink raises what it raises: the verdict says so
        problems.append(f"mavlink.tlog does not decode ({exc})")
    try:
        rows = read_states_csv(out / "states.csv")
        t = np.array([r["t_s"] for r in rows], float)
        gaps = np.diff(t)
        holes = [(float(t[k]), float(t[k + 1])) for k in np.nonzero((gaps > GAP_PERIODS * period_s) | (gaps <= 0))[0]]
        holes = [h for h in holes if not any(a - period_s <= h[0] and h[1] <= b + period_s for a, b in outages)]
        found.append(f"states {len(rows)} rows")
        if holes:
            problems.append(f"states.csv: {len(holes)} holes, first {holes[0][0]:.1f}-{holes[0][1]:.1f} s")
    except Exception as exc:
        problems.append(f"states.csv unreadable ({exc})")
    return not problems, "; ".join(problems) if problems else ", ".join(found)


def _json(path: pathlib.Path):
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return None


# ---------------------------------------------------------------- one row

@dataclass
class RowResult:
    """One row of the table (faults.json holds these fields)."""

    id: str
    kinds: str
    mode: str
    onset_s: float | None = None
    window_end_s: float | None = None
    expect_alert: str | None = None
    alert_limit_s: float | None = None
    alert_after_s: float | None = None
    safe_state: str = "track"
    safe_state_reached: bool = False
    safe_state_at_s: float | None = None
    max_xte_during_m: float | None = None
    max_xte_after_m: float | None = None
    rms_xte_settled_m: float | None = None
    route_completed: bool = False
    logs_complete: bool = False
    logs: str = ""
    verdict: str = "fail"
    reasons: list = field(default_factory=list)
    out_dir: str = ""
    wall_s: float = 0.0


def _window(row: Row, duration: float) -> tuple[float, float]:
    starts = [float(f.get("start_s", 0.0)) for f in row.faults]
    ends = []
    for f in row.faults:
        if f.get("end_s") is not None:
            ends.append(float(f["end_s"]))
        elif f.get("restart_after_s") is not None:
            ends.append(float(f["start_s"]) + float(f["restart_after_s"]))
        else:
            ends.append(duration)
    return min(starts), max(ends)


def evaluate(row: Row, out: pathlib.Path, metrics: dict, route, period_s: float, duration: float) -> RowResult:
    """The row's figures and verdict from its run directory (module doc)."""
    from hil.wire.records import read_states_csv

    res = RowResult(id=row.id, kinds=row.kinds, mode=row.mode, expect_alert=row.expect_alert,
                    alert_limit_s=row.alert_limit_s, safe_state=row.safe_state, out_dir=str(out))
    onset, end = _window(row, duration)
    kills = [w for w in metrics.get("faults") or [] if w.get("kind") in ("kill_plant", "kill_autopilot")]
    windows = [(float(w["start_s"]), float(w["end_s"])) for w in kills if w.get("end_s") is not None]
    end = max([end] + [b for _a, b in windows])
    res.onset_s, res.window_end_s = onset, end
    rows = read_states_csv(out / "states.csv")
    t = np.array([r["t_s"] for r in rows], float)
    dist = route_distance([r["north_m"] for r in rows], [r["east_m"] for r in rows], route)
    during = (t >= onset) & (t < end)
    after = t >= end
    res.max_xte_during_m = float(dist[during].max()) if during.any() else None
    res.max_xte_after_m = float(dist[after].max()) if after.any() else None
    rms = metrics.get("rms_xte_settled_m")
    res.rms_xte_settled_m = float(rms) if isinstance(rms, (int, float)) and math.isfinite(rms) else None
    res.route_completed = bool(metrics.get("reached"))
    reasons = [f"{w['kind']}: the program was not back before the end of the run" for w in kills
               if "back_at_s" not in w]
    clock = _run_clock(out)
    if row.expect_alert:
        first = next((a for a in run_alerts(out, clock) if a.get("id") == row.expect_alert and raised(a)
                      and float(a["t_s"]) >= onset - 1e-6), None)
        if first is None:
            reasons.append(f"{row.expect_alert} not raised")
        else:
            res.alert_after_s = float(first["t_s"]) - onset
            if row.alert_limit_s is not None and res.alert_after_s > row.alert_limit_s + 1e-6:
                reasons.append(f"{row.expect_alert} after {res.alert_after_s:.1f} s (limit {row.alert_limit_s:g} s)")
    # the modes from onset to the end of the record (after it the autopilot loses the plant that ended)
    modes = [(tm, m) for tm, m in mode_timeline(out, clock) if onset - 1e-6 <= tm <= t[-1] + 1e-6]
    if row.safe_state == "any":
        res.safe_state_reached = True
    elif row.safe_state == "track":
        res.safe_state_reached = bool(modes) and all(m == "track" for _tm, m in modes)
        if not res.safe_state_reached:
            other = next(((tm, m) for tm, m in modes if m != "track"), None)
            reasons.append("track not held" + (f" ({other[1]} at {other[0]:.1f} s)" if other else " (no heartbeat)"))
    else:
        hit = next((tm for tm, m in modes if m == row.safe_state), None)
        res.safe_state_reached, res.safe_state_at_s = hit is not None, hit
        if hit is None:
            reasons.append(f"{row.safe_state} never entered")
    if row.route and not res.route_completed:
        reasons.append("route not completed")
    if row.max_rms_xte_settled_m is not None and not (res.rms_xte_settled_m is not None
                                                       and res.rms_xte_settled_m < row.max_rms_xte_settled_m):
        reasons.append(f"settled RMS XTE {res.rms_xte_settled_m} m (limit {row.max_rms_xte_settled_m:g} m)")
    res.logs_complete, res.logs = logs_check(out, period_s, windows)
    if not res.logs_complete:
        reasons.append("logs: " + res.logs)
    res.reasons = reasons
    res.verdict = "pass" if not reasons else "fail"
    return res


def run_row(matrix: Matrix, row: Row, out_root: pathlib.Path) -> RowResult:
    """Run one row (its scenario written to DIR/<id>/scenario.toml) and judge it. Never raises: a
    run that fails is a failed row with the error as its reason."""
    import tomli_w

    from hil.bench.runner import run_over_wire
    from hil.wire.scenario import scenario_from_dict

    out = out_root / row.id
    wall0 = time.perf_counter()
    try:
        if out.exists():
            shutil.rmtree(out)
        out.mkdir(parents=True)
        data = _row_scenario(matrix.base, row)
        _absolute_references(data, pathlib.Path(matrix.scenario_path))
        path = out / "scenario.toml"
        path.write_text(f"# fault matrix {matrix.name}, row {row.id} (base {matrix.scenario_path})\n"
                        + tomli_w.dumps(data))
        scenario = scenario_from_dict(data, str(path))
        speed = matrix.speed if row.mode == "accelerated" else 1.0
        metrics = run_over_wire(scenario, path, mode=row.mode, speed=speed, out_dir=out, progress=False)
        result = evaluate(row, out, metrics, scenario.route.waypoints_ne_m, scenario.control_period_s,
                          scenario.duration_s)
    except Exception as exc:  # every failure is a row: the matrix goes on
        result = RowResult(id=row.id, kinds=row.kinds, mode=row.mode, expect_alert=row.expect_alert,
                           alert_limit_s=row.alert_limit_s, safe_state=row.safe_state, out_dir=str(out),
                           reasons=[f"run failed: {type(exc).__name__}: {exc}".splitlines()[0]])
        if out.exists():
            (out / "matrix-error.txt").write_text(traceback.format_exc())
    result.wall_s = time.perf_counter() - wall0
    return result


def _absolute_references(data: dict, scenario_path: pathlib.Path) -> None:
    """The base scenario's file references (ship file, CAN profile) made absolute, since the row's
    scenario file lives in the row's directory."""
    ship = data.get("ship", {}).get("name")
    if isinstance(ship, str) and ship.endswith(".toml") and not pathlib.Path(ship).is_absolute():
        data["ship"]["name"] = str((scenario_path.parent / ship).resolve())
    profile = data.get("wire", {}).get("can_profile")
    if isinstance(profile, str) and profile.endswith(".toml") and not pathlib.Path(profile).is_absolute():
        data["wire"]["can_profile"] = str((scenario_path.parent / profile).resolve())


def run_matrix(matrix: Matrix, out, *, workers: int | None = None, progress: bool = True) -> list[RowResult]:
    """Every row, `workers` at a time (default: one per core), in the matrix's order; writes
    DIR/faults.md and DIR/faults.json."""
    from hil.bench.campaign import default_workers
    from hil.bench.outdir import check_out_dir

    out = check_out_dir(out)
    out.mkdir(parents=True, exist_ok=True)
    workers = workers or default_workers()
    results: dict[str, RowResult] = {}
    with concurrent.futures.ThreadPoolExecutor(max_workers=workers, thread_name_prefix="fault-row") as pool:
        futures = {pool.submit(run_row, matrix, row, out): row for row in matrix.rows}
        for future in concurrent.futures.as_completed(futures):
            res = future.result()
            results[res.id] = res
            if progress:
                print(f"hil faults: {res.id} ({res.mode}): {res.verdict}"
                      + (f" ({'; '.join(res.reasons)})" if res.reasons else "") + f" [{res.wall_s:.0f} s]",
                      file=sys.stderr, flush=True)
            _write_tables(matrix, out, results)  # after every row: an interrupted matrix keeps what finished
    return [results[row.id] for row in matrix.rows]


def _write_tables(matrix: Matrix, out: pathlib.Path, results: dict) -> None:
    done = [results[row.id] for row in matrix.rows if row.id in results]
    waiting = [row.id for row in matrix.rows if row.id not in results]
    note = f"\n\nNot run yet: {', '.join(waiting)}.\n" if waiting else "\n"
    (out / "faults.md").write_text(f"# Fault matrix {matrix.name}\n\nBase scenario: {matrix.scenario_path}\n\n"
                                   + faults_table(done) + note)
    (out / "faults.json").write_text(json.dumps(summary(matrix, done), indent=2) + "\n")


def summary(matrix: Matrix, results: list[RowResult]) -> dict:
    return {"matrix": matrix.name, "path": matrix.path, "scenario": matrix.scenario_path,
            "rows": len(results), "passed": sum(r.verdict == "pass" for r in results),
            "failed": sum(r.verdict != "pass" for r in results), "results": [asdict(r) for r in results]}


def _num(value, fmt: str = "{:.1f}") -> str:
    return "-" if value is None else fmt.format(value)


def faults_table(results: list[RowResult]) -> str:
    """The Markdown table, one row per fault (docs/faults.md explains the columns)."""
    lines = ["| fault | mode | expected alert | raised after onset s (limit) | safe state | reached "
             "| max XTE during m | max XTE after m | route completed | logs complete | verdict |",
             "|" + "---|" * 11]
    for r in results:
        alert = r.expect_alert or "none"
        after = "-" if not r.expect_alert else (
            (_num(r.alert_after_s) if r.alert_after_s is not None else "not raised")
            + (f" ({r.alert_limit_s:g})" if r.alert_limit_s is not None else ""))
        verdict = r.verdict + (f": {'; '.join(r.reasons)}" if r.reasons else "")
        lines.append(f"| {r.id} | {r.mode} | {alert} | {after} | {r.safe_state} "
                     f"| {'yes' if r.safe_state_reached else 'no'} | {_num(r.max_xte_during_m)} "
                     f"| {_num(r.max_xte_after_m)} | {'yes' if r.route_completed else 'no'} "
                     f"| {'yes' if r.logs_complete else 'no'} | {verdict} |")
    return "\n".join(lines)
