"""`hil report DIR` rebuilt from a lockstep run's wire logs equals the run's own report: the same
metrics (every key, every leg) and the same report.md rows, because the true track is replayed from the
logged orders (hil.bench.report.replay_states_from_logs) instead of read off the quantised, noisy
sensor values on the wire. Run on the first 450 s of the seed route with noisy sensors: long enough
for a turn and settled metrics."""

import json
import pathlib
import re
import shutil

import pytest

from hil.bench import report
from hil.bench.runner import run_over_wire
from hil.cli import main as hil_main
from hil.wire.records import read_states_csv
from hil.wire.scenario import load_scenario

pytestmark = pytest.mark.slow

SEED = pathlib.Path(__file__).resolve().parents[1] / "scenarios" / "seed_route.toml"


def rebuild_scenario() -> str:
    """The seed route's first 450 s (leg 1, the 37 deg turn at WP1, leg 2 settled from about 371 s),
    with noisy sensors, so the wire carries another track than the true one (GNSS 0.5 m, heading 0.05 deg)."""
    text = re.sub(r"^duration_s = [0-9.]+", "duration_s = 450.0", SEED.read_text(), flags=re.M)
    assert "duration_s = 450.0" in text and "[sensors]" not in text
    return text + """
[sensors]
seed = 3
gnss = { position_noise_m = 0.5, sog_noise_mps = 0.02 }
heading = { heading_noise_deg = 0.05 }
"""


def metric_rows(text: str) -> list[str]:
    """The table rows of a report.md (metrics and per leg), in order."""
    return [line for line in text.splitlines() if line.startswith("| ")]


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("rebuild")
    path = tmp / "s.toml"
    path.write_text(rebuild_scenario())
    metrics = run_over_wire(load_scenario(path), path, mode="lockstep", out_dir=tmp / "run")
    return tmp / "run", metrics


def test_the_report_rebuilt_from_the_logs_equals_the_runs_own(run_dir, capsys):
    out, metrics = run_dir
    own = json.loads((out / "metrics.json").read_text())
    own_rows = metric_rows((out / "report.md").read_text())
    # the run has what the comparison is about: a turn, settled samples, a speed setpoint
    assert own["legs"][1]["settled_from_s"] is not None and own["settled_time_s"] > 60.0
    assert own["speed_setpoint_mps"] == 7.2 and own["max_abs_speed_error_settled_mps"] is not None
    assert own["max_turn_overshoot_m"] > 1.0

    assert hil_main(["report", str(out)]) == 0
    assert str(out / "report.md") in capsys.readouterr().out
    rebuilt = json.loads((out / "metrics_from_logs.json").read_text())
    assert rebuilt == own                                   # every key, every leg, bit for bit
    rows = metric_rows((out / "report.md").read_text())
    assert rows == own_rows
    for key in ("scenario", "controller", "ship", "mode", "lockstep_timeouts", "speed_setpoint_mps"):
        assert any(row.startswith(f"| {key} |") for row in rows), key
    assert not any("| nan |" in row for row in rows if row.startswith("| speed_setpoint_mps"))

    # the replayed states are the plant's own, row for row (lat/lon may differ in the 1e-9 deg digit:
    # the plant's geodetic solve starts from its previous fix)
    true_rows, replayed = read_states_csv(out / "states.csv"), read_states_csv(out / "states_from_logs.csv")
    assert len(replayed) == len(true_rows)
    for got, want in zip(replayed, true_rows):
        assert {k: v for k, v in got.items() if k not in ("lat_deg", "lon_deg")} == \
            {k: v for k, v in want.items() if k not in ("lat_deg", "lon_deg")}
        assert abs(got["lat_deg"] - want["lat_deg"]) <= 1.5e-9 and abs(got["lon_deg"] - want["lon_deg"]) <= 1.5e-9

    # while what the sensors put on the wire is another track (the noise), which is why the report
    # does not read its states from there
    measured = report.states_from_logs(out)
    worst = max(abs(m["north_m"] - t["north_m"]) for m, t in zip(measured, true_rows))
    assert worst > 1.0


def test_the_rebuild_needs_only_the_logs_and_the_scenario(run_dir, tmp_path, capsys):
    out, _metrics = run_dir
    logs_only = tmp_path / "logs_only"
    logs_only.mkdir()
    for name in ("can.log", "mavlink.tlog"):   # no states.csv, metrics.json, plant_stats.json
        shutil.copy(out / name, logs_only / name)
    manifest = json.loads((out / "run.json").read_text())
    manifest["scenario_path"] = str(tmp_path / "gone.toml")   # the scenario file has moved
    (logs_only / "run.json").write_text(json.dumps(manifest))
    assert hil_main(["report", str(logs_only)]) == 2
    assert "gone.toml: the run's scenario file is gone; give --scenario FILE" in capsys.readouterr().err

    shutil.copy(out.parent / "s.toml", tmp_path / "moved.toml")
    assert hil_main(["report", str(logs_only), "--scenario", str(tmp_path / "moved.toml")]) == 0
    rebuilt = json.loads((logs_only / "metrics_from_logs.json").read_text())
    own = json.loads((out / "metrics.json").read_text())
    # the plant's own counters are in plant_stats.json only, the alert states in autopilot_stats.json;
    # every track metric is rebuilt
    assert "lockstep_timeouts" not in rebuilt and "alerts" not in rebuilt
    assert {k: v for k, v in own.items() if k not in ("lockstep_timeouts", "alerts")} == rebuilt


def test_a_finished_run_ends_the_autopilot_with_run_finished_not_stopping(run_dir):
    out, _metrics = run_dir
    err = (out / "autopilot.stderr").read_text()
    assert "autopilot: run finished (SIGTERM from the bench): final order rudder midships, rpm held" in err
    assert "stopping" not in err


def test_the_lockstep_alert_times_need_no_tlog(run_dir):
    """In lockstep the autopilot's clock is the plant's: the offsets read from the tlog (what a paced
    run needs) are all 0, so the run's alerts, taken without reading it, are the same to the bit."""
    from hil.bench.runner import autopilot_alerts

    out, metrics = run_dir
    from_tlog = autopilot_alerts(out)                       # no mode: the clock taken from the answers
    assert from_tlog and from_tlog == autopilot_alerts(out, "lockstep") == metrics["alerts"]
