"""Realtime rehearsal (cache warming) and the lockstep spin-poll default.

The rehearsal runs a tick's code once, shortly before the tick, on the last tick's data. It must be
invisible: the same setpoints as a service that never rehearses, no frame or datagram sent, no counter
or decode statistic moved, and a failure inside it switches it off instead of stopping the program.
The realtime smoke run in test_process_wire.py checks that both programs rehearse in a real run.
"""


import contextlib
import math
import pickle
import socket
import subprocess
import sys
import time

import pytest

from autopilot.service import AutopilotService, ServiceOptions
from hil.wire.bus import open_bus
from hil.bench.closed_loop import autopilot_config_from_scenario
from hil.wire.codecs import mavlink as mav
from hil.wire.codecs.can import CanProfile
from hil.wire.node import AUTOPILOT_COMPONENT, PLANT_SOURCE
from hil.wire.process import LOCKSTEP_SPIN_POLLS, spin_polls_for
from hil.wire.scenario import load_scenario
from plant_emulator.emulator import EmulatorOptions, PlantEmulator

pytestmark = pytest.mark.serial  # realtime timing / wall-clock work counts: run alone (make test)

SEED = "scenarios/seed_route.toml"
# each sensor's source as the autopilot's [sources] trusts it (autopilot_config_from_scenario): the plant's devices
GNSS, GYRO = PLANT_SOURCE["lat"], PLANT_SOURCE["heading"]


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def drain_count(bus, wait_s=0.2) -> int:
    """Frames another device on the bus receives within `wait_s`."""
    n, end = 0, time.monotonic() + wait_s
    while time.monotonic() < end:
        if bus.recv(timeout=0.02) is not None:
            n += 1
    return n


def sensor_frames(profile, k: int) -> list:
    """Tick k of a ship 7 m/s north-east, weaving: position, speed, then rate of turn and heading."""
    t = 0.1 * k
    heading = math.radians(30.0 + 8.0 * math.sin(0.05 * k))
    lat = 38.80 + 7.0 * t * math.cos(heading) / 111_000.0
    lon = 122.00 + 7.0 * t * math.sin(heading) / 86_500.0
    return (profile.encode({"lat": lat, "lon": lon}, GNSS)
            + profile.encode({"cog": heading, "sog": 7.0}, GNSS)
            + profile.encode({"yaw_rate": math.radians(0.4 * math.cos(0.05 * k))}, GYRO)
            + profile.encode({"heading": heading}, GYRO))


@contextlib.contextmanager
def realtime_services(*options: dict):
    """Realtime autopilot services on private buses, one per dict of ServiceOptions fields, each with a
    listener on its bus; their clocks follow a simulated time the test moves (``sim_t[0]``)."""
    config = autopilot_config_from_scenario(load_scenario(SEED))
    sim_t = [0.0]
    made, listeners = [], []
    try:
        for fields in options:
            port = free_udp_port()
            svc = AutopilotService(config, ServiceOptions(mode="realtime", bus=f"udp_multicast:{port}",
                                                          mavlink_url=f"udpout:127.0.0.1:{free_udp_port()}",
                                                          **fields))
            svc.open()
            svc.clock.now = lambda: sim_t[0]
            made.append(svc)
            listeners.append(open_bus(f"udp_multicast:{port}"))
        yield made, listeners, sim_t
    finally:
        for svc in made:
            svc.close()
        for bus in listeners:
            bus.shutdown()


@pytest.fixture
def twins():
    """A rehearsing and a plain autopilot, with a listener on the rehearsing one's bus."""
    with realtime_services({"rehearse_s": 0.002}, {"rehearse_s": None}) as (made, listeners, sim_t):
        yield made, listeners[0], sim_t


def test_rehearsal_changes_no_setpoint_sends_nothing_and_moves_no_counter(twins):
    (rehearsing, plain), listener, sim_t = twins
    profile = CanProfile.load("default")
    drain_count(listener)  # the address claim and heartbeat of open()
    rehearsed = sent_by_ticks = 0
    for k in range(1, 80):
        if k > 1:
            rehearsing.prepare_rehearsal()
            before = (dict(rehearsing.stats), dict(rehearsing.profile.stats), rehearsing.ticks,
                      rehearsing.last_setpoints, pickle.dumps(rehearsing.autopilot))
            rehearsing.rehearse()
            rehearsing.rehearse()  # a second call finds no copy to step: it must do nothing either
            rehearsed += 1
            after_stats = dict(rehearsing.stats)
            assert after_stats.pop("rehearsals") == rehearsed
            before[0].pop("rehearsals", None)
            assert after_stats == before[0]
            assert dict(rehearsing.profile.stats) == before[1]
            assert (rehearsing.ticks, rehearsing.last_setpoints) == before[2:4]
            assert pickle.dumps(rehearsing.autopilot) == before[4]  # no state of the real autopilot moved
            assert drain_count(listener, 0.03) == 0, "a rehearsal sent a frame"
        sim_t[0] = 0.1 * k
        for frame in sensor_frames(profile, k):
            rehearsing._handle_can(frame)
            plain._handle_can(frame)
        assert rehearsing.last_setpoints == plain.last_setpoints
        sent_by_ticks += drain_count(listener, 0.03)
    assert rehearsing.ticks == plain.ticks == 79
    assert rehearsed == 78 and plain.stats["rehearsals"] == 0
    assert abs(rehearsing.last_setpoints.rudder_order_rad) > 1e-4  # the route made it steer
    assert sent_by_ticks + drain_count(listener) >= 2 * 79  # the real ticks did send: rudder, TSC1 (+ extras)


def primed_for_rehearsal(twins):
    """The rehearsing autopilot of `twins` after two ticks of sensor frames, its rehearsal prepared."""
    (svc, _), _, sim_t = twins
    profile = CanProfile.load("default")
    for k in (1, 2):
        sim_t[0] = 0.1 * k
        for frame in sensor_frames(profile, k):
            svc._handle_can(frame)
    svc.prepare_rehearsal()
    return svc


def test_a_failing_rehearsal_is_switched_off_and_said_once(twins, capsys):
    svc = primed_for_rehearsal(twins)

    def broken(*args, **kwargs):
        raise ValueError("boom")

    svc.profile.decode_frame = broken
    svc.rehearse()
    svc.rehearse()
    assert svc.opt.rehearse_s is None
    assert capsys.readouterr().err.count("rehearsal switched off (ValueError: boom)") == 1
    assert svc.stats["rehearsals"] == 0


def test_a_stop_signal_during_a_rehearsal_is_not_swallowed(twins, capsys):
    # a SIGTERM's handler raises Stop in whatever code runs; 2 ms of each 50 ms tick is a rehearsal,
    # whose guard switches failures off. A stop is no failure: it must reach the loop, which sends
    # the final midships order (before this, the autopilot ran on and was killed by SIGKILL)
    from autopilot.service import Stop
    from plant_emulator.__main__ import _Stopped

    svc = primed_for_rehearsal(twins)
    lead = svc.opt.rehearse_s

    def signalled(*args, **kwargs):
        raise Stop("SIGTERM")

    svc.profile.decode_frame = signalled
    with pytest.raises(Stop):
        svc.rehearse()
    assert svc.opt.rehearse_s == lead and "switched off" not in capsys.readouterr().err
    for stop in (Stop("SIGINT"), _Stopped("SIGTERM")):   # neither program's stop is an Exception
        with pytest.raises(type(stop)):
            try:
                raise stop
            except Exception:
                pytest.fail(f"{type(stop).__name__} was caught by except Exception")


def test_plant_rehearsal_sends_nothing_and_keeps_its_orders_and_counters(tmp_path):
    port = free_udp_port()
    plant = PlantEmulator(load_scenario(SEED), EmulatorOptions(
        mode="realtime", bus=f"udp_multicast:{port}", mavlink_url=f"udpin:127.0.0.1:{free_udp_port()}",
        out_dir=str(tmp_path)))
    listener = open_bus(f"udp_multicast:{port}")
    try:
        plant.open()
        drain_count(listener)  # its address claim
        profile = CanProfile.load("default")
        answer = (profile.encode({"rudder_order": math.radians(7.5)}, 0x20)
                  + profile.encode({"rpm_order": 80.0}, 0x20))
        for frame in answer:
            plant._handle_can(frame)
        assert plant.rudder_order == pytest.approx(math.radians(7.5), abs=1e-4) and plant.can_rpm_order == 80.0
        codec = mav.MavlinkCodec(1, AUTOPILOT_COMPONENT)
        plant._answer_packet = codec.pack(mav.hil_actuator_controls(
            mav.ActuatorOrders(t=1.0, rudder_order_rad=0.0, rpm_order=10.0, armed=True, lockstep=False),
            plant.rudder_limit, plant.rpm_max))
        heading_frames = profile.encode({"heading": 0.5}, GYRO)
        before = (dict(plant.stats), dict(plant.profile.stats), plant.rudder_order, plant.can_rpm_order)
        plant.rehearse(heading_frames)
        plant.rehearse(())  # the answer's part alone, as right after the readings are sent
        stats = dict(plant.stats)
        assert stats.pop("rehearsals") == 2
        before[0].pop("rehearsals", None)
        assert (stats, dict(plant.profile.stats), plant.rudder_order, plant.can_rpm_order) == before
        assert drain_count(listener) == 0, "a rehearsal sent a frame"
    finally:
        plant.close()
        listener.shutdown()


@pytest.mark.parametrize("requested,lockstep,cpus,expected", [
    (None, True, 2, LOCKSTEP_SPIN_POLLS),  # auto: spin in lockstep with a CPU for each program
    (None, True, 1, 0),                    # one CPU: a spinning receiver only delays its sender
    (None, False, 8, 0),                   # realtime never spins in wait_readable
    (500, True, 1, 500),                   # an explicit count wins in lockstep
    (500, False, 2, 0),
    (0, True, 2, 0),
])
def test_spin_polls_resolution(requested, lockstep, cpus, expected):
    assert spin_polls_for(requested, lockstep, cpus) == expected


@pytest.mark.parametrize("program", ["autopilot", "plant_emulator"])
@pytest.mark.parametrize("flag,needle", [
    (["--spin-polls", "lots"], "--spin-polls: a poll count 0..1000000 or 'auto' expected, got 'lots'"),
    (["--spin-polls", "-1"], "--spin-polls: a poll count 0..1000000 or 'auto' expected, got -1"),
    (["--rehearse-ms", "0"], "--rehearse-ms: more than 0 and under 1000 ms expected, got 0"),
    (["--rehearse-ms", "soon"], "--rehearse-ms: milliseconds expected, got 'soon'"),
    (["--rt-spin-ms", "-1"], "--rt-spin-ms: 0 to under 1000 ms expected, got -1"),
    (["--rt-spin-ms", "nan"], "--rt-spin-ms: 0 to under 1000 ms expected, got nan"),
    (["--rt-priority", "120"], "--rt-priority: a priority 0..99 (0 = normal scheduling) expected, got 120"),
    (["--rt-priority", "high"], "--rt-priority: a priority 0..99 (0 = normal scheduling) expected, got 'high'"),
    (["--rt-cpu-latency-us", "-1"], "--rt-cpu-latency-us: a latency 0..1000000 us expected, got -1"),
    (["--rt-cpu-latency-us", "low"], "--rt-cpu-latency-us: a latency 0..1000000 us expected, got 'low'"),
])
def test_bad_timing_flags_are_named(program, flag, needle):
    res = subprocess.run([sys.executable, "-m", program, *flag], capture_output=True, text=True, timeout=30)
    assert res.returncode == 2
    assert needle in res.stderr
    assert "Traceback" not in res.stderr


def test_ms_option_keeps_defaults_converts_and_switches_off():
    from hil.wire.process import ms_option

    assert ms_option("rt_spin_s", None) == {}                        # flag not given: the default stands
    assert ms_option("rt_spin_s", 3.0) == {"rt_spin_s": 0.003}
    assert ms_option("rt_spin_s", 0.0) == {"rt_spin_s": 0.0}          # 0 = always sleep
    assert ms_option("output_phase_s", 0.0, zero=None) == {"output_phase_s": None}   # 0 = off
