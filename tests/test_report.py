"""hil.bench.report and `hil report DIR`: plots and report.md from a run directory's files alone, on a
synthetic run (a ship on a known track) so the test needs neither the plant nor the wire."""

import csv
import json
import math

import numpy as np
import pytest

from hil.bench import report
from hil.cli import main as hil_main
from hil.wire.errors import UserError


def synthetic_run(out_dir, n=300):
    """A ship sailing north-east then turning east at 5 m/s, rows every second."""
    rows = []
    north = east = 0.0
    for k in range(n):
        t = float(k)
        psi = math.radians(45.0 if t < 150 else min(90.0, 45.0 + (t - 150) * 1.0))
        north += 5 * math.cos(psi)
        east += 5 * math.sin(psi)
        rows.append({"t_s": t, "north_m": north, "east_m": east, "lat_deg": 0.0, "lon_deg": 0.0,
                     "heading_deg": math.degrees(psi), "u_mps": 5.0, "v_mps": -0.1 if 150 <= t < 195 else 0.0,
                     "r_degps": 1.0 if 150 <= t < 195 else 0.0, "rudder_deg": 10.0 if 150 <= t < 195 else 0.0,
                     "rudder_order_deg": 12.0 if 150 <= t < 195 else 0.0, "rpm": 100.0, "rpm_order": 100.0,
                     "xte_m": 3.0 * math.exp(-t / 50), "wp_index": 1 if t < 150 else 2})
    out_dir.mkdir(parents=True, exist_ok=True)
    with (out_dir / "states.csv").open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=report.STATE_COLUMNS)
        w.writeheader()
        w.writerows(rows)
    (out_dir / "metrics.json").write_text(json.dumps({"reached": True, "max_abs_xte_m": 3.0,
                                                      "legs": [{"max_abs_xte_m": 3.0}, {"max_abs_xte_m": 0.5}]}))
    info = report.RunInfo(name="synthetic", mode="lockstep", route_north_m=[0, 530, 600],
                          route_east_m=[0, 530, 1400], switching_radius_m=100.0, ship="box", lpp_m=100.0, beam_m=16.0)
    report.write_manifest(out_dir, info)
    return rows


def test_ship_outline_is_to_scale_and_points_along_the_heading():
    e, n = report.ship_outline(100.0, 200.0, math.radians(90.0), lpp=50.0, beam=10.0)
    # heading east: the bow is 25 m east of the midship point, the beam spans 10 m north-south
    assert e[0] == pytest.approx(225.0) and n[0] == pytest.approx(100.0)
    assert max(n) - min(n) == pytest.approx(10.0)
    assert max(e) - min(e) == pytest.approx(50.0)


def test_build_report_writes_plots_and_markdown(tmp_path):
    synthetic_run(tmp_path)
    path = report.build_report(tmp_path)
    assert path == tmp_path / "report.md"
    for png in ("track.png", "timeseries.png"):
        data = (tmp_path / png).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 20_000
    text = path.read_text()
    assert "![track](track.png)" in text and "![time series](timeseries.png)" in text
    assert "| max_abs_xte_m | 3 |" in text
    assert "## Per leg" in text and "| 2 | 0.5 |" in text


def test_read_states_names_the_missing_column(tmp_path):
    (tmp_path / "states.csv").write_text("t_s,north_m\n0,0\n")
    with pytest.raises(report.UserError if hasattr(report, "UserError") else Exception, match="east_m"):
        report.read_states_columns(tmp_path / "states.csv")


def test_hil_report_command_rebuilds_from_states(tmp_path, capsys):
    synthetic_run(tmp_path)
    assert hil_main(["report", str(tmp_path), "--states"]) == 0
    assert str(tmp_path / "report.md") in capsys.readouterr().out
    assert (tmp_path / "track.png").exists()


def test_hil_report_on_a_missing_directory_is_a_clear_error(tmp_path, capsys):
    assert hil_main(["report", str(tmp_path / "nope")]) == 2
    assert "not a directory" in capsys.readouterr().err


def test_read_states_reads_what_float_reads_and_a_bad_cell_as_nan(tmp_path):
    rows = synthetic_run(tmp_path, n=50)
    cols = report.read_states_columns(tmp_path / "states.csv")
    for c in report.STATE_COLUMNS:
        assert cols[c].tolist() == [float(r[c]) for r in rows], c   # the csv module writes repr: bit for bit
    # a cell that is no number, a short row: cell by cell, NaN where there is no number
    lines = (tmp_path / "states.csv").read_text().splitlines()
    lines[3] = lines[3].replace(lines[3].split(",")[5], "n/a", 1)
    lines[4] = ",".join(lines[4].split(",")[:-2])
    (tmp_path / "states.csv").write_text("\n".join(lines) + "\n")
    cols = report.read_states_columns(tmp_path / "states.csv")
    assert math.isnan(cols["heading_deg"][2]) and cols["heading_deg"][1] == rows[1]["heading_deg"]
    assert math.isnan(cols["wp_index"][3]) and math.isnan(cols["xte_m"][3]) and cols["rpm"][3] == 100.0
    assert len(cols["t_s"]) == 50


@pytest.fixture
def forking(monkeypatch):
    """The report forks its track child here, although a pytest-xdist worker runs threads of its own
    (execnet's), which makes `_fork_allowed` refuse outside the tests: the child only draws and
    leaves by its exit status, so those threads' locks are never touched in it."""
    import multiprocessing

    if "fork" not in multiprocessing.get_all_start_methods():
        pytest.skip("no fork on this platform")
    monkeypatch.setattr(report, "_fork_allowed", lambda: True)


def test_fork_is_refused_beside_other_threads():
    import threading

    ready, done = threading.Event(), threading.Event()
    thread = threading.Thread(target=lambda: (ready.set(), done.wait(5)))
    thread.start()
    try:
        ready.wait(5)
        assert not report._fork_allowed()  # a thread could hold a lock the child would inherit held
    finally:
        done.set()
        thread.join()


def test_the_track_drawn_in_a_forked_child_is_the_sequential_one(tmp_path, forking):
    synthetic_run(tmp_path)
    report.build_report(tmp_path)
    states, info = report.read_states_columns(tmp_path / "states.csv"), report.read_manifest(tmp_path)
    report.plot_track(states, info, tmp_path / "track-here.png")
    assert (tmp_path / "track.png").read_bytes() == (tmp_path / "track-here.png").read_bytes()


def _fails(path):
    raise UserError(f"{path}: cannot draw")


def _dies_in_a_child(parent_pid, path):
    import os
    import signal

    if os.getpid() != parent_pid:
        os.kill(os.getpid(), signal.SIGKILL)
    path.write_text("drawn here")


def test_a_failing_child_gives_the_sequential_error_and_a_dead_one_a_drawing_here(tmp_path, forking):
    import multiprocessing
    import os

    drawing = report.Drawing(_fails, tmp_path / "x.png")
    assert drawing.proc is not None                         # forked
    with pytest.raises(UserError, match=r"x\.png: cannot draw"):
        drawing.wait()                                      # the child failed: drawn again here, which raises
    drawing = report.Drawing(_dies_in_a_child, os.getpid(), tmp_path / "y.txt")
    assert drawing.proc is not None
    drawing.wait()                                          # killed by a signal: drawn here instead
    assert (tmp_path / "y.txt").read_text() == "drawn here"
    assert multiprocessing.active_children() == []          # every child reaped


@pytest.mark.parametrize("fork", [True, False])
def test_a_failing_time_series_leaves_what_the_sequential_path_leaves(tmp_path, monkeypatch, fork):
    import multiprocessing

    if fork and "fork" not in multiprocessing.get_all_start_methods():
        pytest.skip("no fork on this platform")
    monkeypatch.setattr(report, "_fork_allowed", lambda: fork)
    synthetic_run(tmp_path)
    states, info = report.read_states_columns(tmp_path / "states.csv"), report.read_manifest(tmp_path)
    with pytest.raises(KeyError, match="start_s"):          # a fault record without its window
        report.draw_plots(states, info, tmp_path, faults=[{"kind": "gnss_loss"}])
    assert (tmp_path / "track.png").exists()                # drawn first here, or by the child awaited
    assert multiprocessing.active_children() == []
