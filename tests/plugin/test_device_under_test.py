"""The plant against a device under test, through the plugin's fixtures only: the third-party-style
example autopilot (examples/third_party_autopilot.py, a separate program that does not import shiphil)
steering the plant over CAN, and the bus fixture playing a device frame by frame."""


import math
import subprocess
import sys

import pytest

from conftest import DBC, EXAMPLE

pytestmark = pytest.mark.serial  # realtime timing / wall-clock work counts: run alone (make test)

DEVICE = 0x30
GEAR, GYRO, GNSS, ENGINE = 0x10, 0x12, 0x14, 0x00  # the plant's devices (docs/protocol.md, device map)


def test_bus_fixture_sees_the_plant_and_moves_its_rudder(shiphil_plant, shiphil_bus, two_legs):
    plant = shiphil_plant(two_legs(duration=120), mode="accelerated", speed=10.0, device_address=DEVICE)
    heading = shiphil_bus.wait_for(127250, source=GYRO, timeout_s=10)
    assert math.degrees(heading.values["heading"]) == pytest.approx(26.56, abs=0.5)
    assert shiphil_bus.wait_for(129025, source=GNSS).values["lat"] == pytest.approx(38.80, abs=0.01)
    # an order from another address is not the device's: the gear does not move
    shiphil_bus.send({"rudder_order": math.radians(10.0)}, source=0x31)
    stray = shiphil_bus.collect(127245, 1.0, source=GEAR)
    assert stray and max(abs(s.values["rudder_position"]) for s in stray) < math.radians(0.5)
    # the device's order: the gear moves towards 10 deg at its rate (2.3 deg/s: 4 s simulated)
    for _ in range(20):
        shiphil_bus.send({"rudder_order": math.radians(10.0)}, source=DEVICE)
        seen = shiphil_bus.collect(127245, 0.1, source=GEAR)
        if seen and seen[-1].values["rudder_position"] > math.radians(9.0):
            break
    assert seen[-1].values["rudder_position"] == pytest.approx(math.radians(10.0), abs=math.radians(1.0))
    assert shiphil_bus.saw_pgn(61444, source=ENGINE)  # shaft speed (J1939 EEC1), from the engine controller
    plant.run_until(t_s=20)
    assert plant.t_s >= 20


def test_example_autopilot_steers_the_plant(shiphil_plant, shiphil_bus_spec, two_legs):
    """The worked example: a vendor-style pilot on the bus, the plant in accelerated time (the device
    is slaved to the heading frames, so it paces itself on the plant)."""
    plant = shiphil_plant(two_legs(duration=400, rpm=100.0), mode="accelerated", speed=20.0, device_address=DEVICE)
    device = subprocess.Popen([sys.executable, str(EXAMPLE), "--bus", shiphil_bus_spec, "--dbc", str(DBC),
                               "--origin", "38.80", "122.00", "--waypoints", "0,0", "2000,1000", "3000,3000",
                               "--rpm", "100", "--address", hex(DEVICE)],
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        assert device.stdout.readline().strip() == "READY"
        orders = plant.bus.wait_for(127245, source=DEVICE, timeout_s=10)
        assert orders.values["rudder_order"] is not None
        plant.run_until(t_s=400)
    finally:
        device.terminate()
        out, err = device.communicate(timeout=10)
    assert device.returncode == 0, err
    assert int(out.split()[-1]) > 3000  # ticks: one per heading frame (10 Hz) over most of 400 s
    assert plant.bus.saw_pgn(0, source=DEVICE)  # TSC1
    m = plant.metrics()
    assert m["orders_from"] == f"device at {DEVICE:#04x}"
    leg1 = m["legs"][0]
    assert leg1["max_abs_xte_settled_m"] < 10.0, leg1  # the device holds the first leg
    assert m["closest_approach_m"][1] < 172.0  # and comes within the switching circle of WP1
    assert m["legs"][1]["max_abs_xte_m"] < 200.0  # then turns onto the second leg


def test_lockstep_refused_for_a_device(shiphil_plant, two_legs):
    with pytest.raises(Exception, match="lockstep needs shiphil's handshake"):
        shiphil_plant(two_legs(), mode="lockstep")
