"""The autopilot's fixed output instant (``--output-phase-ms``, realtime only).

A realtime tick's orders leave a fixed time after the heading that started the tick came in, so the
control period seen by the steering gear does not move with the tick's cost. The hold must change no
setpoint, must never send early, must let late orders go at once (and count them), and is capped at a
quarter of the wall control period. Only lower bounds of wall time are asserted: a slow machine can
make a tick late, never early.
"""


import math
import subprocess
import sys
import time

import pytest

from autopilot.service import AutopilotService, ServiceOptions
from hil.bench.closed_loop import autopilot_config_from_scenario
from hil.wire.codecs import nmea2000 as n2k
from hil.wire.codecs.can import CanProfile
from hil.wire.scenario import load_scenario

from test_rehearsal import realtime_services, sensor_frames

pytestmark = pytest.mark.serial  # realtime timing / wall-clock work counts: run alone (make test)

SEED = "scenarios/seed_route.toml"
PHASE_S = 0.020  # well above a tick's cost (under 1 ms here), under the cap of 25 ms at 10 Hz


def first_order_frame_at(bus, wait_s=0.5):
    """perf_counter when the first rudder order (127245) arrives on `bus`, or None."""
    end = time.monotonic() + wait_s
    while time.monotonic() < end:
        frame = bus.recv(timeout=0.02)
        if frame is not None and n2k.parse_id(frame.arbitration_id).pgn == 127245:
            return time.perf_counter()
    return None


@pytest.fixture
def phased_and_immediate():
    """Two realtime autopilots: orders held PHASE_S after the heading, or sent when ready; a listener
    on the first one's bus."""
    with realtime_services({"output_phase_s": PHASE_S}, {"output_phase_s": None}) as (made, listeners, sim_t):
        yield made, listeners[0], sim_t


def test_orders_leave_at_the_output_instant_and_the_setpoints_are_unchanged(phased_and_immediate):
    (phased, immediate), listener, sim_t = phased_and_immediate
    profile = CanProfile.load("default")
    assert phased.output_phase_s == PHASE_S and immediate.output_phase_s is None
    while listener.recv(timeout=0.1) is not None:
        pass  # the address claim and heartbeat of open()
    waits = []
    for k in range(1, 21):
        sim_t[0] = 0.1 * k
        *others, heading = sensor_frames(profile, k)
        for frame in others:
            phased._handle_can(frame)
            immediate._handle_can(frame)
        phased.node.rx_wall = arrived = time.perf_counter()  # what drain() records when the heading comes in
        phased._handle_can(heading)
        immediate._handle_can(heading)
        seen = first_order_frame_at(listener)
        assert seen is not None, f"tick {k}: no rudder order on the bus"
        waits.append(seen - arrived)
        assert phased.last_setpoints == immediate.last_setpoints
        while listener.recv(timeout=0.0) is not None:
            pass  # TSC1, XTE, the extras
    assert phased.ticks == immediate.ticks == 20
    assert min(waits) >= PHASE_S                     # never before the output instant
    assert phased.stats["orders_after_output_instant"] == 0
    assert len(phased.ready_s) == 20 and max(phased.ready_s) < PHASE_S  # ready before it, then held
    assert abs(phased.last_setpoints.rudder_order_rad) > 1e-4  # the route made it steer


def test_orders_ready_after_the_output_instant_leave_at_once_and_are_counted(phased_and_immediate):
    (phased, _), _, sim_t = phased_and_immediate
    profile = CanProfile.load("default")
    *others, heading = sensor_frames(profile, 1)
    sim_t[0] = 0.1
    for frame in others:
        phased._handle_can(frame)
    phased.node.rx_wall = time.perf_counter() - 1.0  # the heading came in a second ago
    phased._handle_can(heading)
    assert phased.ticks == 1 and phased.last_setpoints is not None
    assert phased.stats["orders_after_output_instant"] == 1
    assert phased.ready_s[-1] >= 1.0


@pytest.mark.parametrize("mode,speed,requested,expected", [
    ("realtime", 1.0, 0.001, 0.001),
    ("realtime", 1.0, 0.1, 0.025),       # capped at a quarter of the 100 ms control period
    ("accelerated", 10.0, 0.005, 0.0025),  # ... of the wall period: 10 ms at 10x
    ("realtime", 1.0, None, None),       # --output-phase-ms 0: when ready
    ("lockstep", 1.0, 0.001, None),      # lockstep never reads the wall clock
])
def test_output_phase_resolution(mode, speed, requested, expected):
    config = autopilot_config_from_scenario(load_scenario(SEED))
    assert math.isclose(config.control_period_s, 0.1)
    svc = AutopilotService(config, ServiceOptions(mode=mode, speed=speed, output_phase_s=requested))
    assert svc.output_phase_s == (pytest.approx(expected) if expected is not None else None)


@pytest.mark.parametrize("flag,needle", [
    (["--output-phase-ms", "-1"], "--output-phase-ms: 0 to 100 ms expected, got -1"),
    (["--output-phase-ms", "nan"], "--output-phase-ms: 0 to 100 ms expected, got nan"),
    (["--output-phase-ms", "soon"], "--output-phase-ms: milliseconds expected, got 'soon'"),
])
def test_bad_output_phase_is_named(flag, needle):
    res = subprocess.run([sys.executable, "-m", "autopilot", "--config", "x.toml", *flag],
                         capture_output=True, text=True, timeout=30)
    assert res.returncode == 2
    assert needle in res.stderr
    assert "Traceback" not in res.stderr


def test_the_orders_on_the_wire_go_to_the_engine_and_never_beyond_the_rudder_limit():
    # the autopilot's own encoding: TSC1 to --engine-address, a saturated rudder order quantised
    # toward zero at the configured limit, midships with "no direction order"
    from hil.wire.node import ENGINE_ADDRESS

    with realtime_services({}, {"engine_address": 0x05}) as (made, _listeners, _sim_t):
        for svc, engine in zip(made, (ENGINE_ADDRESS, 0x05)):
            limit = svc.config.rudder_limit_rad
            for order in (limit, -limit, 0.0):
                rudder, rpm = [], []
                svc._encode_orders(order, 80.0, rudder, rpm)
                decoded = svc.profile.decode_frame(rudder[0])
                assert abs(decoded.values["rudder_order"]) <= limit
                assert abs(decoded.values["rudder_order"]) == pytest.approx(abs(order), abs=1e-4)
                assert svc.profile.decode_fields(rudder[0])["DirectionOrder"] == (0 if order == 0 else 1 if order > 0 else 2)
                tsc1 = svc.profile.decode_frame(rpm[0])
                assert tsc1.pgn == 0 and tsc1.destination == engine and tsc1.values == {"rpm_order": 80.0}
