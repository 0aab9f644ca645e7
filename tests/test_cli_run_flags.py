"""`hil run` flags that are the bench's own (not the runner's): --bus, --speed, --in-process combinations."""


import re
import subprocess
import sys

import pytest

pytestmark = pytest.mark.serial  # realtime timing / wall-clock work counts: run alone (make test)

SEED = "scenarios/seed_route.toml"


def hil(*args):
    return subprocess.run([sys.executable, "-m", "hil.cli", *args], capture_output=True, text=True, timeout=60)


@pytest.mark.parametrize("args,needle", [
    (["--bus", "bogus"], "unknown kind 'bogus'"),
    (["--bus", "socketcan:nosuchcan7"], "nosuchcan7"),
    (["--bus", "udp_multicast", "--in-process"], "--bus applies to the two-process run"),
    (["--speed", "5"], "--speed applies to --mode accelerated only"),
    (["--mode", "accelerated", "--speed", "-3"], "positive factor"),
    (["--mode", "realtime", "--rt-priority", "120"], "--rt-priority: a priority 0..99 (0 = normal scheduling) expected, got 120"),
    (["--mode", "realtime", "--rt-cpu-latency-us", "-1"], "--rt-cpu-latency-us: a latency 0..1000000 us expected, got -1"),
    (["--rt-cpu-latency-us", "0"], "--rt-cpu-latency-us applies to --mode realtime or accelerated"),
    (["--in-process", "--rt-priority", "20"], "--rt-priority applies to --mode realtime or accelerated"),
    (["--duration", "-3"], "--duration: a positive number of seconds expected, got -3"),
    (["--duration", "nan", "--in-process"], "--duration: a positive number of seconds expected, got nan"),
    (["--duration", "ten"], "--duration: a number of seconds expected, got 'ten'"),
    (["--in-process", "--gcs", "udpout:127.0.0.1:14550"], "--gcs is for a two-process run"),
    (["--in-process", "--nmea0183", "udpin:127.0.0.1:10110"], "--nmea0183 is for a two-process run"),
    (["--nmea0183", "serial:/dev/ttyUSB0"], "--nmea0183: expected udpin:HOST:PORT"),
])
def test_bad_flags_fail_fast_with_a_named_error(args, needle, tmp_path):
    res = hil("run", SEED, "--out", str(tmp_path / "o"), *args)
    assert res.returncode == 2
    assert needle in res.stderr
    assert "Traceback" not in res.stderr
    assert not (tmp_path / "o" / "states.csv").exists()


def test_autopilot_config_from_the_seed_scenario_loads_back(tmp_path):
    from autopilot.config import load_autopilot_config

    path = tmp_path / "ap" / "autopilot.toml"
    res = hil("autopilot-config", SEED, "--out", str(path))
    assert res.returncode == 0, res.stderr
    cfg = load_autopilot_config(path)
    assert cfg.lpp_m == 172.0
    assert [tuple(p) for p in cfg.waypoints_ne_m][-1] == (7000.0, 2500.0)
    assert cfg.controller == "smc"


def test_autopilot_config_of_a_broken_scenario_names_the_field(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text(open(SEED).read().replace('name = "container_a"', 'name = 17'))
    res = hil("autopilot-config", str(bad))
    assert res.returncode == 2 and "ship.name" in res.stderr and "Traceback" not in res.stderr


def test_realtime_tuning_flags_reach_both_programs(tmp_path):
    # `hil run --rt-priority --rt-cpu-latency-us` override [wire]; each program says what the OS granted
    import os

    from hil.wire.realtime import CPU_LATENCY_DEVICE

    short = tmp_path / "short.toml"
    short.write_text(re.sub(r"^duration_s = [0-9.]+", "duration_s = 2.0", open(SEED).read(), flags=re.M))
    assert "duration_s = 2.0" in short.read_text()
    res = hil("run", str(short), "--mode", "realtime", "--rt-priority", "20", "--rt-cpu-latency-us", "0",
              "--out", str(tmp_path / "o"))
    assert res.returncode == 0, res.stderr
    for program in ("plant-emulator", "autopilot"):
        err = (tmp_path / "o" / f"{program}.stderr").read_text()
        assert f"{program}: SCHED_FIFO priority 20" in err or f"{program}: SCHED_FIFO 20 refused" in err, err
        expected = "held at 0 us" if os.access(CPU_LATENCY_DEVICE, os.W_OK) else "not limited"
        assert f"{program}: CPU wake-up latency {expected}" in err, err


def test_duration_overrides_the_scenarios_in_process_and_json_says_where_it_wrote(tmp_path):
    import json

    res = hil("run", SEED, "--in-process", "--json", "--duration", "20", "--out", str(tmp_path / "o"))
    assert res.returncode == 0, res.stderr
    metrics = json.loads(res.stdout)                      # stdout is the JSON object and nothing else
    assert metrics["reached"] is False and metrics["duration_s"] == pytest.approx(20.0)
    assert len((tmp_path / "o" / "states.csv").read_text().splitlines()) == 1 + 201   # 0..20 s at 10 Hz
    assert f"results in {tmp_path / 'o'}/" in res.stderr and "report.md" in res.stderr


def test_duration_reaches_both_programs_over_the_wire(tmp_path):
    res = hil("run", SEED, "--mode", "lockstep", "--duration", "3", "--out", str(tmp_path / "o"))
    assert res.returncode == 0, res.stderr
    assert len((tmp_path / "o" / "states.csv").read_text().splitlines()) == 1 + 31    # 0..3 s at 10 Hz
