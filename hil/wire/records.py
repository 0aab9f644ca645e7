"""Run records shared by the in-process loop and the two-process runner: `states.csv` (one row per
control tick, the columns below, SI except where the name says deg/degps/rpm) and `metrics.json`.
Pure file I/O; imports neither program."""

from __future__ import annotations

import csv
import json
import math
import pathlib

STATE_COLUMNS = ("t_s", "north_m", "east_m", "lat_deg", "lon_deg", "heading_deg", "u_mps", "v_mps",
                 "r_degps", "rudder_deg", "rudder_order_deg", "rpm", "rpm_order", "xte_m", "wp_index",
                 "wave_heading_deg", "wave_sway_m")
# the wave-frequency motion the sensors measure on top of the true (low-frequency) state above
# (plant_emulator.waves): 0 in calm water, and 0 when a row or an older file lacks them
OPTIONAL_COLUMNS = ("wave_heading_deg", "wave_sway_m")

# printed precision: lat/lon to 1e-9 deg (0.1 mm), everything else to 10 significant digits
_FORMATS = {"t_s": "{:.3f}", "lat_deg": "{:.9f}", "lon_deg": "{:.9f}", "wp_index": "{:d}"}


def state_fields(row) -> list[str]:
    """One states.csv row (a mapping with at least STATE_COLUMNS) as its printed fields."""
    out = []
    for col in STATE_COLUMNS:
        value = row.get(col, 0.0) if col in OPTIONAL_COLUMNS else row[col]
        if col == "wp_index":
            out.append(str(int(value)))
        else:
            out.append(_FORMATS.get(col, "{:.10g}").format(float(value)))
    return out


def write_states_csv(path, rows) -> None:
    """Write rows (mappings with at least STATE_COLUMNS) to `path` with a header line."""
    path = pathlib.Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(STATE_COLUMNS)
        for row in rows:
            w.writerow(state_fields(row))


def append_states_csv(f, rows, header: bool = False) -> None:
    """Rows added to an open states.csv (`header`: the header line first), flushed: the record a
    killed process leaves behind."""
    w = csv.writer(f)
    if header:
        w.writerow(STATE_COLUMNS)
    for row in rows:
        w.writerow(state_fields(row))
    f.flush()


def read_states_csv(path) -> list[dict]:
    """Rows of a states.csv as dicts of floats (wp_index as int); the header must hold STATE_COLUMNS."""
    from hil.wire.errors import ConfigError

    path = pathlib.Path(path)
    with path.open(newline="") as f:
        r = csv.DictReader(f)
        present = [c for c in STATE_COLUMNS if c in (r.fieldnames or []) or c not in OPTIONAL_COLUMNS]
        missing = [c for c in STATE_COLUMNS if c not in (r.fieldnames or []) and c not in OPTIONAL_COLUMNS]
        if missing:
            raise ConfigError(path, missing[0], f"column missing from states.csv (expected {', '.join(STATE_COLUMNS)})")
        rows = []
        for line, raw in enumerate(r, start=2):
            try:
                row = {c: float(raw[c]) for c in present}
            except (TypeError, ValueError):
                raise ConfigError(path, f"line {line}", "expected numbers in every column") from None
            row["wp_index"] = int(row["wp_index"])
            for c in OPTIONAL_COLUMNS:
                row.setdefault(c, 0.0)
            rows.append(row)
    return rows


def json_safe(value):
    """The value with NaN/inf replaced by None, recursively (strict JSON)."""
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: json_safe(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [json_safe(v) for v in value]
    return value


def write_metrics_json(path, metrics: dict) -> None:
    """metrics.json: strict JSON (NaN/inf written as null)."""
    path = pathlib.Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(json_safe(metrics), indent=2) + "\n")


FAULT_COLUMNS = ("kind", "start_s", "end_s", "fields")


def write_faults_csv(path, faults) -> None:
    """faults.csv: one row per injected fault (metrics.json's ``faults`` records): kind, window in
    simulated seconds (``end_s`` empty: to the end of the run) and its other fields as k=v; nothing is
    written for a run without faults."""
    import csv

    if not faults:
        return
    with open(path, "w", newline="") as f:
        out = csv.writer(f)
        out.writerow(FAULT_COLUMNS)
        for fault in faults:
            fields = ";".join(f"{k}={v}" for k, v in fault.items() if k not in ("kind", "start_s", "end_s"))
            out.writerow([fault["kind"], fault["start_s"], "" if fault.get("end_s") is None else fault["end_s"], fields])

