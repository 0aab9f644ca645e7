"""The process faults (kill_plant, kill_autopilot), the fault matrix (`hil faults`) and its file's
validation. One tiny matrix run serves the assertions on all three of its rows: a lockstep run with
corrupted CAN frames (the plausibility check keeps the route from being ended early), and the two
process faults, accelerated and short."""

import json
import pathlib

import pytest

from hil.wire.errors import ConfigError

ROOT = pathlib.Path(__file__).resolve().parents[1]
SEED_ROUTE = ROOT / "scenarios" / "seed_route.toml"

TINY = f"""
[matrix]
name = "tiny"
scenario = "{SEED_ROUTE}"
speed = 5.0

[[row]]
id = "corrupt"
duration_s = 90.0
route = false
[[row.faults]]
kind = "can_corrupt"
start_s = 20.0
probability = 0.1

[[row]]
id = "kill_plant"
mode = "accelerated"
duration_s = 150.0
expect_alert = "heading_lost"
alert_limit_s = 3.0
safe_state = "standby"
route = false
[[row.faults]]
kind = "kill_plant"
start_s = 30.0
restart_after_s = 10.0

[[row]]
id = "kill_autopilot"
mode = "accelerated"
duration_s = 150.0
route = false
[[row.faults]]
kind = "kill_autopilot"
start_s = 20.0
restart_after_s = 10.0
"""


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    from hil.cli import main

    tmp = tmp_path_factory.mktemp("matrix")
    path = tmp / "tiny.toml"
    path.write_text(TINY)
    rc = main(["faults", str(path), "--out", str(tmp / "out"), "--json"])
    table = json.loads((tmp / "out" / "faults.json").read_text())
    return rc, table, {r["id"]: r for r in table["results"]}, tmp / "out"


def test_the_matrix_writes_its_table_and_every_row_passes(tiny):
    rc, table, rows, out = tiny
    assert table["rows"] == 3 and table["passed"] == 3, [r["reasons"] for r in rows.values()]
    assert rc == 0
    text = (out / "faults.md").read_text()
    assert text.count("| pass |") == 3 and "| kill_plant | accelerated | heading_lost |" in text
    assert all(r["logs_complete"] for r in rows.values())


def test_corrupt_frames_never_reach_the_waypoint_switching(tiny):
    _rc, _table, rows, out = tiny
    run = out / "corrupt"
    plant = json.loads((run / "plant_stats.json").read_text())
    pilot = json.loads((run / "autopilot_stats.json").read_text())
    assert plant["injected"]["can_corrupt"] > 100
    assert pilot["plausibility"]["implausible_position"] > 0  # corrupted fixes came, and were refused
    metrics = json.loads((run / "metrics.json").read_text())
    assert not plant["mission_complete"] and metrics["duration_s"] >= 89.0  # the route was not ended early
    from hil.wire.records import read_states_csv

    assert max(r["wp_index"] for r in read_states_csv(run / "states.csv")) == 1  # still on the first leg
    # the flips that pass the plausibility limits (a fix up to max_speed x dt + 10 m off) still reach the
    # track-error feedback: 11.2 m at 10 % corruption on the first leg; a jump to another leg's line
    # (hundreds of metres) would exceed this
    assert rows["corrupt"]["max_xte_during_m"] < 15.0


def test_kill_plant_is_resumed_and_the_record_is_whole(tiny):
    _rc, _table, rows, out = tiny
    run = out / "kill_plant"
    metrics = json.loads((run / "metrics.json").read_text())
    (window,) = metrics["faults"]
    # killed at the first PROGRESS (1 s apart) at or after 30 s; resumed from its last checkpoint (1 s apart)
    assert window["kind"] == "kill_plant" and 29.0 <= window["killed_at_s"] <= 31.5
    assert window["end_s"] == window["back_at_s"] >= window["killed_at_s"] + 10.0
    assert "kill_plant,30.0," in (run / "faults.csv").read_text()
    plant = json.loads((run / "plant_stats.json").read_text())
    assert plant["resumed"] == 1
    from hil.wire.records import read_states_csv

    t = [r["t_s"] for r in read_states_csv(run / "states.csv")]
    assert t[-1] >= 149.9 and max(b - a for a, b in zip(t, t[1:])) < 0.15  # one row a tick, the outage included
    # the autopilot lost its heading while the plant was gone, within its timeout, and fell back to standby
    r = rows["kill_plant"]
    assert r["alert_after_s"] is not None and r["alert_after_s"] <= 3.0 and r["safe_state_reached"]
    # metrics.json's alerts on the plant's clock, as the window is (the autopilot keeps its own)
    lost = next(a for a in metrics["alerts"] if a["id"] == "heading_lost" and a["state"].startswith("active"))
    assert window["killed_at_s"] - 1.0 <= lost["t_s"] <= window["start_s"] + 3.0
    assert "exited" not in (run / "plant-emulator.stderr").read_text()


def test_kill_autopilot_comes_back_in_its_start_mode(tiny):
    _rc, _table, rows, out = tiny
    run = out / "kill_autopilot"
    metrics = json.loads((run / "metrics.json").read_text())
    (window,) = metrics["faults"]
    assert window["kind"] == "kill_autopilot" and window["back_at_s"] >= window["killed_at_s"] + 10.0
    assert (run / "autopilot.killed-1.csv").exists() and (run / "autopilot.csv").exists()
    from hil.bench.fault_matrix import mode_timeline

    from hil.wire.records import read_states_csv

    end = read_states_csv(run / "states.csv")[-1]["t_s"]  # after it the autopilot loses the plant that ended
    modes = [m for t, m in mode_timeline(run) if window["back_at_s"] < t <= end]
    assert modes and set(modes) == {"track"}  # the configuration's start mode, no silent other
    assert rows["kill_autopilot"]["max_xte_after_m"] < 20.0  # it steered the route again


@pytest.mark.parametrize("change, key, words", [
    (("[[row]]\nid = \"corrupt\"", "[[row]]\nid = \"kill_plant\""), r"row\[1\]\.id", "earlier row"),
    (('mode = "accelerated"\nduration_s = 150.0\nexpect_alert', 'mode = "lockstep"\nduration_s = 150.0\nexpect_alert'),
     r"row\[1\]\.faults\[0\]\.kind", "lockstep would wait"),
    (("probability = 0.1", "probability = 2.0"), r"row\[0\]\.faults\[0\]\.probability", "0 to 1"),
    (('safe_state = "standby"', 'safe_state = "parked"'), r"row\[1\]\.safe_state", "expected one of"),
    (('expect_alert = "heading_lost"', 'expect_alert = "heading_gone"'), r"row\[1\]\.expect_alert", "alert ids"),
    (("restart_after_s = 10.0\n\n[[row]]", "restart_after_s = 10.0\nend_s = 50.0\n\n[[row]]"),
     r"row\[1\]\.faults\[0\]\.end_s", "not a field"),
    (("speed = 5.0", "speed = -1.0"), r"matrix\.speed", "positive"),
])
def test_a_bad_matrix_is_refused_naming_the_field(tmp_path, change, key, words):
    from hil.bench.fault_matrix import load_matrix

    old, new = change
    assert old in TINY
    path = tmp_path / "bad.toml"
    path.write_text(TINY.replace(old, new, 1))
    with pytest.raises(ConfigError, match=key) as info:
        load_matrix(path)
    assert words in str(info.value)


def test_the_shipped_matrix_covers_every_fault_kind():
    from hil.bench.fault_matrix import DEFAULT_MATRIX, load_matrix
    from plant_emulator.faults import KINDS

    matrix = load_matrix(DEFAULT_MATRIX)
    kinds = {f["kind"] for row in matrix.rows for f in row.faults}
    assert kinds == set(KINDS)
    assert {row.mode for row in matrix.rows if any(f["kind"].startswith("kill_") for f in row.faults)} == {"accelerated"}


def test_process_faults_are_refused_in_lockstep_and_in_process(tmp_path):
    from hil.bench.closed_loop import run_in_process
    from hil.wire.scenario import load_scenario

    path = tmp_path / "s.toml"
    path.write_text(SEED_ROUTE.read_text() + '\n[[faults]]\nkind = "kill_plant"\nstart_s = 5.0\nrestart_after_s = 5.0\n')
    with pytest.raises(ConfigError, match=r"faults\[0\]\.kind") as info:
        run_in_process(load_scenario(path))
    assert "no process to kill" in str(info.value)


def test_metrics_alerts_are_taken_from_the_autopilot_clock_to_the_plant_s(tmp_path):
    """An accelerated autopilot's clock runs from its own start: 12.5 s behind the plant's here, and
    set back to 0 by a restart (the answers after the restart are the ones that count)."""
    from hil.bench.runner import autopilot_alerts
    from hil.wire import logs
    from hil.wire.codecs import mavlink as mv
    from hil.wire.node import AUTOPILOT_COMPONENT

    codec = mv.MavlinkCodec(1, AUTOPILOT_COMPONENT)
    with logs.TlogWriter(tmp_path / "mavlink.tlog") as w:
        for k in range(100):  # the killed autopilot's answers: 3 s behind
            msg = mv.hil_actuator_controls(mv.ActuatorOrders(0.1 * k, 0.0, 80.0), 0.6, 200.0)
            w.write(codec.pack(msg), time_usec=int((0.1 * k + 3.0) * 1e6))
        for k in range(200):  # the restarted one's: from 0 again, 12.5 s behind
            msg = mv.hil_actuator_controls(mv.ActuatorOrders(0.1 * k, 0.0, 80.0), 0.6, 200.0)
            w.write(codec.pack(msg), time_usec=int((0.1 * k + 12.5) * 1e6))
    record = {"t_s": 4.2, "id": "heading_lost", "severity": "alarm", "state": "active_unacknowledged", "text": "x"}
    (tmp_path / "autopilot_stats.json").write_text(json.dumps({"alerts": [record]}))
    [alert] = autopilot_alerts(tmp_path)
    assert alert == {**record, "t_s": pytest.approx(16.7, abs=1e-3)}


def test_a_lockstep_runs_alert_times_are_its_own_without_its_tlog(tmp_path):
    """In lockstep the autopilot's clock is the plant's: run_alerts takes the autopilot's record as it
    is, from the run's mode (plant_stats.json), without the tlog a paced run's offsets come from."""
    from hil.bench.fault_matrix import run_alerts

    (tmp_path / "plant_stats.json").write_text(json.dumps({"mode": "lockstep"}))
    alerts = [{"t_s": 12.5, "id": "position_lost", "severity": "warning", "state": "active", "text": "x"},
              {"t_s": 3.25, "id": "heading_lost", "severity": "alarm", "state": "active", "text": "y"}]
    (tmp_path / "autopilot_stats.json").write_text(json.dumps({"alerts": alerts}))
    (tmp_path / "mavlink.tlog").mkdir()  # not a log at all: reading it would fail
    assert [(a["t_s"], a["id"]) for a in run_alerts(tmp_path)] == [(3.25, "heading_lost"), (12.5, "position_lost")]
