"""Record and replay through the public API: a bench run's can.log played back with python-can's
player (`hil replay`, `BusProbe.replay`), frame for frame, and into an autopilot-only process, which
answers with the orders of the run."""

import csv
import subprocess
import sys

import pytest

from hil.testing import BusProbe

PLANT = (0x10, 0x12, 0x14, 0x00)  # the plant's devices: steering gear, gyro, GNSS receiver, engine controller
PILOT = 0x20


def frames_of(log, sources):
    import can

    return [m for m in can.LogReader(str(log)) if m.is_extended_id and (m.arbitration_id & 0xFF) in sources]


@pytest.fixture
def recorded_run(shiphil_plant, two_legs):
    """A 15 s lockstep run of shiphil's own autopilot against the plant, started 15 deg off the track
    course so that the orders move: its logs."""
    plant = shiphil_plant(two_legs(duration=15, heading=41.56), mode="lockstep", autopilot="shiphil")
    plant.run_until(t_s=15)
    plant.stop()
    return plant.out_dir


def test_hil_replay_plays_every_frame_in_order(recorded_run, shiphil_bus, shiphil_bus_spec):
    log = recorded_run / "can.log"
    expected = frames_of(log, PLANT)
    assert len(expected) > 700
    cmd = [sys.executable, "-m", "hil.cli", "replay", str(log), "--bus", shiphil_bus_spec, "--speed", "5"]
    for source in PLANT:
        cmd += ["--source", hex(source)]
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    assert f"replayed {len(expected)} frames" in done.stderr
    got = [m for m in shiphil_bus.frames() if m.frame.is_extended_id and (m.frame.arbitration_id & 0xFF) in PLANT]
    assert [(m.frame.arbitration_id, bytes(m.frame.data)) for m in got] == \
        [(m.arbitration_id, bytes(m.data)) for m in expected]
    # pacing: 15 s recorded at speed 5 takes about 3 s (MessageSync); frames are not sent in a burst
    assert got[-1].t_wall - got[0].t_wall > 2.0


def test_replay_into_an_autopilot_gives_the_runs_orders(recorded_run, shiphil_bus_spec):
    """The plant's recorded frames drive a lone autopilot process (realtime, ticking on the heading
    frames, each a control period after the last: ``--tick-time heading-count``); tick for tick, in the
    lockstep run's order, it orders what the autopilot of the run ordered. (With its own wall clock,
    ``--tick-time wall``, the control law's steps would differ by the replay's jitter, about 0.3 deg
    on a saturated order.)"""
    out = recorded_run
    pilot_log = out / "replayed_autopilot.csv"
    pilot = subprocess.Popen([sys.executable, "-m", "autopilot", "--config", str(out / "autopilot.toml"),
                              "--mode", "realtime", "--mavlink", "udpout:127.0.0.1:9", "--bus", shiphil_bus_spec,
                              "--source", "nmea2000", "--tick-time", "heading-count",
                              "--log", str(pilot_log)],
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        assert pilot.stdout.readline().strip() == "READY"
        with BusProbe(shiphil_bus_spec) as probe:
            sent = probe.replay(out / "can.log", speed=1.0, sources=list(PLANT))
        assert sent > 700
    finally:
        pilot.terminate()
        pilot.communicate(timeout=10)
    run = list(csv.DictReader((out / "autopilot.csv").open()))
    replayed = list(csv.DictReader(pilot_log.open()))
    assert len(replayed) >= len(run) - 2
    n = min(len(run), len(replayed))
    rudder_diff = max(abs(float(a["rudder_order_deg"]) - float(b["rudder_order_deg"])) for a, b in zip(run[:n], replayed[:n]))
    rpm_diff = max(abs(float(a["rpm_order"]) - float(b["rpm_order"])) for a, b in zip(run[:n], replayed[:n]))
    span = max(abs(float(a["rudder_order_deg"])) for a in run[:n])
    print(f"replay vs run over {n} ticks: rudder {rudder_diff:.4f} deg of {span:.1f}, rpm {rpm_diff:.4f}")
    assert span > 5.0  # the orders moved: the comparison means something
    assert rudder_diff == 0.0, rudder_diff  # autopilot.csv carries 4 decimals: equal as logged
    assert rpm_diff == 0.0, rpm_diff


def test_replay_refuses_a_file_that_is_not_a_log(tmp_path, shiphil_bus_spec):
    bad = tmp_path / "bad.log"
    bad.write_text("this is not candump\n")
    done = subprocess.run([sys.executable, "-m", "hil.cli", "replay", str(bad), "--bus", shiphil_bus_spec],
                          capture_output=True, text=True, timeout=60)
    assert done.returncode == 2
    assert "hil: error:" in done.stderr and "Traceback" not in done.stderr
