"""`hil campaign`: the same campaign gives the same results.parquet on 1 or 2 LocalCluster workers and on
a separate `dask scheduler` + `dask worker`; a failing run is an error row; --resume after an interrupt
gives the uninterrupted table; parallel lockstep runs equal their solo runs; bad files are refused by
the path they name. Short scenarios (the seed route cut to 300 s, 60 s over the wire) keep it small."""

import os
import pathlib
import signal
import socket
import subprocess
import sys
import time

import pyarrow.parquet as pq
import pytest

from hil.bench.campaign import (TIMING_COLUMNS, _Progress, execute_run, load_campaign, run_campaign, run_seeds,
                                run_specs, validate_campaign)
from hil.cli import main
from hil.wire.errors import ConfigError

ROOT = pathlib.Path(__file__).resolve().parents[1]

SIX = """
[campaign]
name = "six"
scenario = "short.toml"
runs = 3
seed = 5

[vary]
"environment.current_speed_mps" = { uniform = [0.0, 1.0] }
"environment.current_set_deg" = { uniform = [0.0, 360.0] }
"environment.wind_speed_mps" = { normal = [8.0, 3.0], min = 0.0 }

[sweep]
"controller.kind" = ["smc", "pid"]
"""


def short_scenario(directory: pathlib.Path, duration_s: float, name: str = "short.toml") -> pathlib.Path:
    text = (ROOT / "scenarios" / "seed_route.toml").read_text()
    text = text.replace("duration_s = 1800.0", f"duration_s = {duration_s}")
    assert f"duration_s = {duration_s}" in text
    path = directory / name
    path.write_text(text)
    return path


def comparable(table):
    return table.drop_columns([c for c in TIMING_COLUMNS if c in table.column_names])


def read_results(out) -> object:
    return comparable(pq.read_table(pathlib.Path(out) / "results.parquet"))


@pytest.fixture(scope="module")
def six(tmp_path_factory):
    d = tmp_path_factory.mktemp("campaign")
    short_scenario(d, 300.0)
    (d / "six.toml").write_text(SIX)
    return d


@pytest.fixture(scope="module")
def one_worker(six):
    run_campaign(load_campaign(six / "six.toml"), six / "w1", workers=1, progress=False)
    return read_results(six / "w1")


@pytest.fixture(scope="module")
def two_workers(six):
    summary = run_campaign(load_campaign(six / "six.toml"), six / "w2", workers=2, progress=False)
    assert summary["runs"] == 6
    return read_results(six / "w2")


def test_two_workers_equal_one_worker_row_for_row(one_worker, two_workers, six):
    assert one_worker.num_rows == 6
    assert one_worker.column("run_id").to_pylist() == list(range(6))
    assert one_worker.column("status").to_pylist() == ["ok"] * 6
    assert one_worker.column("controller").to_pylist() == ["smc", "pid"] * 3
    # the draws differ from run to run, and every run's track came back
    assert len(set(one_worker.column("environment.current_speed_mps").to_pylist())) == 6
    assert all(len(t) > 10 for t in one_worker.column("track_north_m").to_pylist())
    assert one_worker.to_pylist() == two_workers.to_pylist()
    assert one_worker.equals(two_workers)
    for name in ("summary.json", "report.md", "cdf_settled_xte.png", "tracks_envelope.png", "worst_track.png",
                 "vs_controller_kind.png", "vs_environment_current_speed_mps.png"):
        assert (six / "w2" / name).is_file(), name
    assert not (six / "w2" / "runs").exists()  # no per-run directories without --keep-runs


def test_seeds_derive_from_master_seed_and_run_id():
    import numpy as np

    _, seed_3, _ = run_seeds(5, 3)
    assert seed_3 == int(np.random.SeedSequence(5).spawn(4)[3].spawn(3)[1].generate_state(1)[0])
    assert run_seeds(5, 3)[1] == seed_3 and run_seeds(6, 3)[1] != seed_3 and run_seeds(5, 4)[1] != seed_3


def test_more_runs_keep_the_ids_values_and_seeds_of_fewer(six):
    small = run_specs(load_campaign(six / "six.toml", runs=2))
    large = run_specs(load_campaign(six / "six.toml", runs=5))
    assert [(s.run_id, s.seed, s.values) for s in small] == [(s.run_id, s.seed, s.values) for s in large[:4]]


def _free_tcp_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture
def dask_cluster(tmp_path):
    """A real `dask scheduler` and `dask worker` as separate processes on 127.0.0.1, killed at teardown."""
    port = _free_tcp_port()
    address = f"tcp://127.0.0.1:{port}"
    procs = []
    try:
        procs.append(subprocess.Popen([sys.executable, "-m", "dask", "scheduler", "--host", "127.0.0.1", "--port",
                                       str(port), "--no-dashboard"], stdout=subprocess.DEVNULL,
                                      stderr=open(tmp_path / "scheduler.stderr", "wb"), start_new_session=True,
                                      cwd=tmp_path))
        procs.append(subprocess.Popen([sys.executable, "-m", "dask", "worker", address, "--nworkers", "2",
                                       "--nthreads", "1", "--host", "127.0.0.1", "--no-dashboard"],
                                      stdout=subprocess.DEVNULL, stderr=open(tmp_path / "worker.stderr", "wb"),
                                      start_new_session=True, cwd=tmp_path))
        yield address
    finally:
        for p in reversed(procs):
            if p.poll() is None:
                os.killpg(p.pid, signal.SIGTERM)
                try:
                    p.wait(timeout=10)
                except subprocess.TimeoutExpired:
                    os.killpg(p.pid, signal.SIGKILL)
                    p.wait(timeout=10)


def test_separate_scheduler_and_worker_processes_equal_local_cluster(dask_cluster, six, one_worker, two_workers,
                                                                     capsys):
    assert main(["campaign", str(six / "six.toml"), "--scheduler", dask_cluster, "--out", str(six / "sched"),
                 "--json"]) == 0
    assert '"runs": 6' in capsys.readouterr().out
    table = read_results(six / "sched")
    assert table.to_pylist() == one_worker.to_pylist()
    assert table.equals(two_workers)


def test_a_run_that_raises_is_an_error_row_and_the_campaign_goes_on(tmp_path):
    short_scenario(tmp_path, 300.0)
    (tmp_path / "c.toml").write_text('[campaign]\nname = "err"\nscenario = "short.toml"\nruns = 1\n'
                                     '[sweep]\n"speed.setpoint_mps" = [7.2, 60.0]\n')
    summary = run_campaign(load_campaign(tmp_path / "c.toml"), tmp_path / "o", workers=1, progress=False)
    rows = pq.read_table(tmp_path / "o" / "results.parquet").to_pylist()
    assert [r["status"] for r in rows] == ["ok", "error"]
    assert rows[0]["error"] == "" and rows[0]["max_abs_xte_tracking_m"] is not None
    assert "ConfigError" in rows[1]["error"] and "speed.setpoint_mps" in rows[1]["error"]
    assert "cannot reach 60.0 m/s" in rows[1]["error"]
    assert rows[1]["max_abs_xte_m"] is None and rows[1]["success"] is False
    assert summary["runs"] == 2 and summary["failed"] == 1
    assert "Failed runs" in (tmp_path / "o" / "report.md").read_text()


def test_a_lockstep_run_that_times_out_is_an_error_row(tmp_path):
    import tempfile

    short_scenario(tmp_path, 300.0)
    (tmp_path / "t.toml").write_text('[campaign]\nname = "slow"\nscenario = "short.toml"\nmode = "lockstep"\n'
                                     'timeout_s = 1\n')
    spec = run_specs(load_campaign(tmp_path / "t.toml"))[0]
    runs_dirs = pathlib.Path(tempfile.gettempdir()).glob
    before = set(runs_dirs(f"hil-campaign-{spec.run_id}-*"))
    row = execute_run(spec)  # 300 s of lockstep ticks take longer than 1 s of wall time
    assert row["status"] == "error" and row["success"] is False
    assert "did not finish within 1 s of wall time" in row["error"]
    assert "max_abs_xte_m" not in row and row["controller"] == "smc"
    # its temporary run directory is gone with the two programs
    assert set(runs_dirs(f"hil-campaign-{spec.run_id}-*")) <= before


def test_resume_after_an_interrupt_gives_the_uninterrupted_table(six, two_workers):
    campaign = load_campaign(six / "six.toml")
    out = six / "resumed"
    with pytest.raises(KeyboardInterrupt):
        run_campaign(campaign, out, workers=2, progress=False, stop_after=2)
    kept = pq.read_table(out / "results.parquet")
    assert kept.num_rows == 2  # what finished is kept, merged into results.parquet
    assert not (out / "results.parts").exists()
    done = set(kept.column("run_id").to_pylist())
    summary = run_campaign(campaign, out, workers=2, resume=True, progress=False)
    assert summary["runs"] == 6
    table = read_results(out)
    assert table.to_pylist() == two_workers.to_pylist()
    # the runs kept before the interrupt were not run again: their wall times are the first ones
    again = pq.read_table(out / "results.parquet").to_pylist()
    assert {r["run_id"]: r["wall_time_s"] for r in again if r["run_id"] in done} == \
        {r["run_id"]: r["wall_time_s"] for r in kept.to_pylist()}


def _parts(out: pathlib.Path) -> int:
    return len(list((out / "results.parts").glob("part-*.parquet"))) if (out / "results.parts").exists() else 0


def _wait_for(condition, what: str, timeout_s: float = 120.0) -> None:
    deadline = time.monotonic() + timeout_s
    while not condition():
        assert time.monotonic() < deadline, f"timed out waiting for {what}"
        time.sleep(0.02)


def test_a_lost_worker_and_ctrl_c_keep_what_finished_and_resume_completes(six, two_workers, capsys):
    """`hil campaign` as its own process: its worker is killed (SIGKILL) after the first run; the nanny
    starts a new one and the campaign goes on, the lost run done again, not an error row. Then Ctrl-C as a
    terminal sends it (SIGINT to the whole process group, workers too): exit 130, no traceback, the
    finished runs merged into results.parquet; --resume completes the uninterrupted table."""
    import psutil

    out = six / "ctrl_c"
    err = six / "ctrl_c.stderr"
    proc = subprocess.Popen([sys.executable, "-m", "hil.cli", "campaign", str(six / "six.toml"), "--workers", "1",
                             "--out", str(out)], stdout=subprocess.DEVNULL, stderr=open(err, "wb"),
                            start_new_session=True)
    try:
        _wait_for(lambda: _parts(out) >= 1, "the first finished run")
        workers = [c for c in psutil.Process(proc.pid).children() if "spawn_main" in " ".join(c.cmdline())]
        assert len(workers) == 1
        workers[0].kill()
        _wait_for(lambda: _parts(out) >= 2 or proc.poll() is not None, "a run after the lost worker")
        os.killpg(proc.pid, signal.SIGINT)
        assert proc.wait(timeout=60) == 130
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    text = err.read_text()
    assert "Traceback" not in text and "KeyboardInterrupt" not in text, text
    assert "interrupted;" in text and "--resume continues" in text
    kept = pq.read_table(out / "results.parquet").to_pylist()
    assert 2 <= len(kept) < 6 and not (out / "results.parts").exists()
    assert all(r["status"] == "ok" for r in kept), [r["error"] for r in kept]
    assert main(["campaign", str(six / "six.toml"), "--workers", "1", "--out", str(out), "--resume", "--json"]) == 0
    assert f"resuming, {len(kept)} runs already" in capsys.readouterr().err
    assert read_results(out).to_pylist() == two_workers.to_pylist()


def test_progress_is_a_bar_on_a_terminal_and_plain_lines_otherwise(capsys):
    def feed(bar):
        for i in range(20):
            bar.update({"status": "error" if i % 5 == 0 else "ok"})
        bar.close()
        return capsys.readouterr().err

    bar = feed(_Progress(20, "campaign x", True, tty=True))
    assert "20/20" in bar and "errors=4" in bar and "|" in bar and "runs done" not in bar
    lines = feed(_Progress(20, "campaign x", True, tty=False)).splitlines()
    assert lines == [f"campaign x: {k}/20 runs done, {(k + 4) // 5} failed" for k in range(2, 21, 2)]
    assert feed(_Progress(20, "campaign x", False, tty=True)) == ""


def test_keep_runs_keeps_a_directory_that_reproduces_the_row(tmp_path):
    from hil.bench.closed_loop import run_in_process
    from hil.wire.scenario import load_scenario

    short_scenario(tmp_path, 300.0)
    (tmp_path / "k.toml").write_text('[campaign]\nname = "keep"\nscenario = "short.toml"\nseed = 3\n[vary]\n'
                                     '"environment.current_speed_mps" = { uniform = [0.2, 1.0] }\n')
    spec = run_specs(load_campaign(tmp_path / "k.toml"), keep_root=tmp_path / "o" / "runs")[0]
    row = execute_run(spec)
    assert row["status"] == "ok", row["error"]
    kept = tmp_path / "o" / "runs" / "run-000000"
    for name in ("scenario.toml", "states.csv", "metrics.json", "report.md", "track.png"):
        assert (kept / name).is_file(), name
    # the kept scenario is the run: its values and seed, alone
    scenario = load_scenario(kept / "scenario.toml")
    assert scenario.environment.current_speed_mps == row["environment.current_speed_mps"] > 0.2
    again = run_in_process(scenario).metrics
    assert again["max_abs_xte_m"] == row["max_abs_xte_m"] and again["rms_xte_settled_m"] == row["rms_xte_settled_m"]


def test_resume_refuses_results_of_another_campaign(six, two_workers, tmp_path):
    text = SIX.replace("seed = 5", "seed = 6")
    (six / "other.toml").write_text(text)
    with pytest.raises(Exception, match="different campaign"):
        run_campaign(load_campaign(six / "other.toml"), six / "w2", workers=1, resume=True, progress=False)


@pytest.mark.slow
def test_four_parallel_lockstep_runs_equal_their_solo_runs(tmp_path):
    short_scenario(tmp_path, 60.0)
    (tmp_path / "lk.toml").write_text('[campaign]\nname = "lk"\nscenario = "short.toml"\nruns = 4\nseed = 2\n'
                                      'mode = "lockstep"\n[vary]\n'
                                      '"environment.current_speed_mps" = { uniform = [0.0, 1.0] }\n'
                                      '"controller.kind" = { choice = ["smc", "pid", "ilos"] }\n')
    campaign = load_campaign(tmp_path / "lk.toml")
    run_campaign(campaign, tmp_path / "o", workers=4, progress=False)
    parallel = read_results(tmp_path / "o").to_pylist()
    assert [r["status"] for r in parallel] == ["ok"] * 4, [r["error"] for r in parallel]
    assert len({r["max_abs_xte_m"] for r in parallel}) == 4
    for spec in run_specs(campaign):
        solo = {k: v for k, v in execute_run(spec).items() if k not in TIMING_COLUMNS}
        assert solo == parallel[spec.run_id]


BAD = [
    ('"environment.current_speedy" = { uniform = [0.0, 1.0] }', "environment.current_speedy"),
    ('"environment.current_speed_mps" = { gauss = [0.0, 1.0] }', "vary.environment.current_speed_mps"),
    ('"environment.current_speed_mps" = { uniform = [1.0, 0.0] }', "vary.environment.current_speed_mps.uniform"),
    ('"environment.current_speed_mps" = { uniform = [0.0, 6.0] }', "environment.current_speed_mps"),
    ('"environment.wind_speed_mps" = { normal = [8.0, -3.0] }', "vary.environment.wind_speed_mps.normal"),
    ('"environment.wind_speed_mps" = { normal = [8.0, 3.0], min = -1.0 }', "environment.wind_speed_mps"),
    ('"environment.wind_speed_mps" = { uniform = [0.0, 5.0], min = 0.0 }', "vary.environment.wind_speed_mps.min"),
    ('"controller.kind" = { choice = ["smc", "mpc"] }', "controller.kind"),
    ('"controller.smc.k9" = { uniform = [0.5, 2.0] }', "controller.smc.k9"),
    ('"sensors.gyro.heading_noise_deg" = { uniform = [0.0, 1.0] }', "sensors.gyro"),
]


@pytest.mark.parametrize("line,named", BAD)
def test_bad_campaign_files_are_refused_naming_the_path(tmp_path, line, named, capsys):
    short_scenario(tmp_path, 300.0)
    path = tmp_path / "bad.toml"
    path.write_text(f'[campaign]\nname = "bad"\nscenario = "short.toml"\nruns = 2\n[vary]\n{line}\n')
    with pytest.raises(ConfigError) as err:
        campaign = load_campaign(path)
        validate_campaign(campaign, run_specs(campaign))
    assert named in str(err.value) and str(path) in str(err.value)
    # the command says so before anything runs: no output directory, no cluster
    assert main(["campaign", str(path), "--out", str(tmp_path / "o")]) == 2
    assert named in capsys.readouterr().err
    assert not (tmp_path / "o").exists()


def test_bad_campaign_tables_are_refused(tmp_path):
    short_scenario(tmp_path, 300.0)
    cases = {'[campaign]\nname = "x"\nscenario = "missing.toml"\n': "campaign.scenario",
             '[campaign]\nname = "x"\nscenario = "short.toml"\nmode = "wire"\n': "campaign.mode",
             '[campaign]\nname = "x"\nscenario = "short.toml"\nruns = 0\n': "campaign.runs",
             '[campaign]\nname = "x"\nscenario = "short.toml"\n[sweep]\n"controller.kind" = []\n': "sweep.controller.kind",
             '[campaign]\nname = "x"\nscenario = "short.toml"\n[sweep]\n"controller.smc.k1" = [1.0, "a"]\n':
                 "sweep.controller.smc.k1",
             '[campaign]\nname = "x"\nscenario = "short.toml"\n[varry]\n': "varry"}
    for text, named in cases.items():
        (tmp_path / "c.toml").write_text(text)
        with pytest.raises(ConfigError, match=named.replace(".", r"\.")):
            load_campaign(tmp_path / "c.toml")
