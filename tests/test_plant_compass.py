"""The optional second heading source: a magnetic compass declared in the scenario's ``[sensors]``,
played by the plant as a device of its own (NAME class 40 function 160 "heading sensors", 0x13) that
sends 127250 with Reference magnetic and its deviation and variation; the autopilot makes it true
(`autopilot.sources.true_heading`) for the heading monitor, over the wire and in process alike."""

import dataclasses
import math
import random
import socket

import pytest

from autopilot.sources import source_policy_from_table, true_heading
from hil.bench.closed_loop import SensorInputs, autopilot_config_from_scenario
from hil.wire.codecs.can import CanProfile
from hil.wire.codecs import nmea2000 as n2k
from hil.wire.errors import ConfigError
from hil.wire.node import COMPASS_ADDRESS, GYRO_ADDRESS
from hil.wire.scenario import load_scenario
from plant_emulator.emulator import EmulatorOptions, PlantEmulator
from plant_emulator.scenario_plant import Geodetic
from plant_emulator.sensors import Reading, SensorSuite, Truth, sensor_config
from hil.testing import find_scenario

COMPASS = {"variation_deg": -3.5, "deviation_deg": 1.0}
TRUTH = Truth(north_m=0.0, east_m=0.0, heading_rad=math.radians(40.0), yaw_rate_radps=0.0, vn_mps=5.0,
              ve_mps=4.0, rudder_rad=0.0, rpm=80.0)


def test_the_compass_reads_magnetic_and_is_fitted_only_when_declared():
    plain = sensor_config({}, 0.1, 0.1)
    assert "compass" not in plain.sensors  # the seed route's plant has no compass
    assert [r.sensor for r in SensorSuite(plain).readings(0, 0.0, TRUTH)] == ["gnss", "heading", "rudder", "shaft"]
    config = sensor_config({"compass": COMPASS}, 0.1, 0.1)
    [compass] = [r for r in SensorSuite(config).readings(0, 0.0, TRUTH) if r.sensor == "compass"]
    # true 40 deg, variation 3.5 deg west, deviation 1 deg east: the compass reads 40 + 3.5 - 1 = 42.5
    assert math.degrees(compass.values["heading_rad"]) == pytest.approx(42.5)
    assert true_heading(compass.values["heading_rad"], {"Reference": 1, "Deviation": compass.values["deviation_rad"],
                                                        "Variation": compass.values["variation_rad"]}) \
        == pytest.approx(TRUTH.heading_rad)
    for bad in ({"variation_deg": 200.0}, {"deviation": 1.0}, {"heading_noise_deg": -1.0}):
        with pytest.raises(ConfigError, match="compass"):
            sensor_config({"compass": bad}, 0.1, 0.1)


def test_in_process_the_monitor_gets_the_compass_made_true():
    inputs = SensorInputs(Geodetic(load_scenario(find_scenario("seed_route.toml")).origin))
    config = sensor_config({"compass": COMPASS}, 0.1, 0.1)
    inputs.update(SensorSuite(config).readings(0, 0.0, TRUTH))
    meas = inputs.measurements(0.0)
    assert meas.heading_secondary_rad == pytest.approx(meas.heading_rad) and meas.heading_secondary_t == 0.0


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_the_plant_plays_the_compass_as_a_device_and_the_autopilot_makes_it_true(tmp_path):
    scenario = load_scenario(find_scenario("seed_route.toml"))
    scenario = dataclasses.replace(scenario, sensors={**scenario.sensors, "compass": COMPASS})
    config = autopilot_config_from_scenario(scenario)
    assert config.sources.sources["heading_secondary"].address == COMPASS_ADDRESS  # the bench names it
    emulator = PlantEmulator(scenario, EmulatorOptions(bus=f"udp_multicast:{random.randint(44000, 47999)}",
                                                       mavlink_url=f"udpin:127.0.0.1:{free_udp_port()}",
                                                       out_dir=str(tmp_path)))
    emulator.open()
    try:
        name = emulator.devices["compass"].name
        assert (emulator.devices["compass"].address, name.device_class, name.device_function) == (COMPASS_ADDRESS, 40, 160)
        _step, _readings, (heading_frames, frames, _packets) = emulator._prepare(0)
    finally:
        emulator.close()
    profile = CanProfile.load("default")
    headings = {n2k.parse_id(f.arbitration_id).source: f for f in heading_frames + frames
                if n2k.parse_id(f.arbitration_id).pgn == 127250}
    assert set(headings) == {GYRO_ADDRESS, COMPASS_ADDRESS}
    gyro, compass = (profile.decode_fields(headings[a]) for a in (GYRO_ADDRESS, COMPASS_ADDRESS))
    assert gyro["Reference"] == 0 and compass["Reference"] == 1  # the gyro true, the compass magnetic
    assert math.degrees(compass["Variation"]) == pytest.approx(-3.5, abs=0.01)
    assert math.degrees(compass["Deviation"]) == pytest.approx(1.0, abs=0.01)
    # the autopilot's screen: the gyro's heading steered on, the compass's the monitor's, made true
    policy = source_policy_from_table({"heading": GYRO_ADDRESS, "heading_secondary": COMPASS_ADDRESS})
    seen = policy.screen(COMPASS_ADDRESS, {"heading": compass["Heading"]}, compass)
    assert seen.values == {} and seen.refused == ()
    assert seen.heading_secondary == pytest.approx(gyro["Heading"], abs=2e-4)
    # no [sources]: a magnetic heading is still never steered on
    assert source_policy_from_table({}).screen(COMPASS_ADDRESS, {"heading": compass["Heading"]}, compass).refused \
        == (("heading", "reference"),)
