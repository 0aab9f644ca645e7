"""The autopilot on realistic sensors and in a seaway meets the goals table of docs/control.md ("On
realistic sensors and in a seaway"): the seed route in process with the plant's seeded sensor suite (the
pieces the two processes run), one test per row with its bounds, and the ideal-sensor run unchanged.
The autopilot's `[navigation]` table declares the sensor noise; it never reads the plant's preset.

Pure parts too: the rudder weather adjustment (`autopilot.weather`) holds the order inside a band
scheduled on the order's own noise, lets a hard-over through, and is absent without declared noise;
the last waypoint's arrival margin.
"""

import math
import pathlib

import numpy as np
import pytest

from autopilot.core import Autopilot, make_weather
from autopilot.guidance import GuidanceConfig, LosGuidance
from autopilot.navigation import NavigationConfig
from autopilot.weather import RudderWeather
from hil.bench.closed_loop import autopilot_config_from_scenario, run_in_process
from hil.wire.scenario import load_scenario
from plant_emulator.ships import load_ship

ROOT = pathlib.Path(__file__).resolve().parents[1]
SCENARIOS = ROOT / "scenarios"
LPP = load_ship("container_a").Lpp


def current_typical(tmp_path, controller):
    """seed_route_current.toml with the typical sensors and the typical scenario's [navigation]."""
    typical = (SCENARIOS / "seed_route_typical.toml").read_text()
    tables = typical[typical.index("\n[sensors]"):]
    text = (SCENARIOS / "seed_route_current.toml").read_text() + tables
    text = text.replace('kind = "smc"', f'kind = "{controller}"')
    path = tmp_path / f"current_typical_{controller}.toml"
    path.write_text(text)
    return path


def metrics_of(path):
    return run_in_process(load_scenario(path)).metrics


# the goals table's rows on the seed route: scenario, settled RMS XTE bound (m), reversals bound (/min);
# every row: the route completed and the turn overshoot below half a ship length
ROWS = {"typical, calm": ("seed_route_typical.toml", 2.0, 3.0),
        "poor, calm": ("seed_route_poor.toml", 5.0, 4.0),
        "typical, Hs 2.5 m Tp 9 s from 45 deg off the bow": ("seed_route_seaway.toml", 5.0, 6.0)}


@pytest.mark.parametrize("row", list(ROWS))
def test_goals_row(row):
    name, rms_bound, reversals_bound = ROWS[row]
    scenario = load_scenario(SCENARIOS / name)
    assert scenario.sensors["preset"] in ("typical", "poor")
    run = run_in_process(scenario)
    m = run.metrics
    print(row, {k: m[k] for k in ("max_turn_overshoot_m", "rms_xte_settled_m", "rudder_reversals_per_min")})
    assert m["reached"]
    assert m["max_turn_overshoot_m"] < 0.5 * LPP
    assert m["rms_xte_settled_m"] < rms_bound
    assert m["rudder_reversals_per_min"] < reversals_bound
    if scenario.environment.waves is not None:
        w = scenario.environment.waves
        assert (w.hs_m, w.tp_s) == (2.5, 9.0)
        # the sea is there: the sensors' heading carries the wave-frequency yaw
        assert float(np.std([r["wave_heading_deg"] for r in run.rows])) > 0.1


@pytest.mark.parametrize("controller", ["smc", "ilos"])
def test_typical_sensors_in_the_cross_current(tmp_path, controller):
    m = metrics_of(current_typical(tmp_path, controller))
    print(controller, {k: m[k] for k in ("max_abs_xte_settled_m", "rudder_reversals_per_min")})
    assert m["reached"]
    assert m["max_abs_xte_settled_m"] < 3.0
    assert m["rudder_reversals_per_min"] < 3.0


def test_ideal_sensors_not_worse_than_before_by_ten_percent():
    """Undeclared noise: the low-pass navigation and no weather adjustment, as before this filter
    (the demo's 16.7 m, 0.26 m, 0.90 per min)."""
    scenario = load_scenario(SCENARIOS / "seed_route.toml")
    assert make_weather(autopilot_config_from_scenario(scenario)) is None
    m = run_in_process(scenario).metrics
    assert m["reached"]
    assert m["max_turn_overshoot_m"] <= 1.1 * 16.7
    assert m["rms_xte_settled_m"] <= 1.1 * 0.26
    assert m["rudder_reversals_per_min"] <= 1.1 * 0.90


def test_weather_band_follows_the_orders_noise_and_holds_the_order():
    lim = math.radians(35.0)
    rng = np.random.default_rng(1)
    calm, noisy = RudderWeather(2.5, 2.0, lim), RudderWeather(2.5, 2.0, lim)
    out_calm, out_noisy, raw, width = [], [], [], []
    for k in range(6000):  # 600 s at 10 Hz on a straight run
        order = math.radians(1.0 + 0.3 * rng.standard_normal())
        raw.append(order)
        out_calm.append(calm.step(math.radians(1.0), 0.1, 0.0))
        out_noisy.append(noisy.step(order, 0.1, 0.0))
        width.append(noisy.width_rad())
    # a steady order: no band, the order passes
    assert calm.width_rad() == 0.0 and out_calm[-1] == math.radians(1.0)
    # 0.3 deg of noise: a band of ~2.5 x 0.3 deg, the held order moves far less often than the raw one
    assert math.degrees(noisy.width_rad()) == pytest.approx(0.75, rel=0.15)
    tail = np.array(out_noisy[3000:])
    assert np.count_nonzero(np.diff(tail)) < 0.15 * len(tail)  # the raw order moves every tick
    assert np.all(np.abs(tail - np.array(raw[3000:])) <= np.array(width[3000:]) + 1e-12)  # held within the band
    # a hard-over passes at once, and the band is at most max_deg
    assert noisy.step(lim, 0.1, 0.0) == lim
    wild = RudderWeather(2.5, 2.0, lim)
    for k in range(3000):
        wild.step(math.radians(5.0 * rng.standard_normal()), 0.1, 0.0)
    assert wild.width_rad() == pytest.approx(math.radians(2.0))
    # turning: the order is signal, the estimate does not grow
    turning = RudderWeather(2.5, 2.0, lim)
    for k in range(3000):
        turning.step(math.radians(5.0 * rng.standard_normal()), 0.1, math.radians(0.5))
    assert turning.width_rad() == 0.0


def test_weather_adjustment_only_with_declared_noise():
    config = autopilot_config_from_scenario(load_scenario(SCENARIOS / "seed_route.toml"))
    assert make_weather(config) is None and Autopilot(config).weather is None
    import dataclasses

    noisy = dataclasses.replace(config, navigation=NavigationConfig(filter="kalman", gnss_position_noise_m=1.5))
    assert isinstance(make_weather(noisy), RudderWeather)
    assert noisy.guidance_config().arrival_margin_m == pytest.approx(4.5)
    assert config.guidance_config().arrival_margin_m == 0.0
    off = dataclasses.replace(noisy, navigation=NavigationConfig(gnss_position_noise_m=1.5, weather_deadband_sigmas=0.0))
    assert make_weather(off) is None


def test_arrival_margin_on_the_last_waypoint():
    route = ((0.0, 0.0), (1000.0, 0.0))
    plain = LosGuidance(route, GuidanceConfig(switch_radius_m=100.0, los_radius_m=300.0))
    margin = LosGuidance(route, GuidanceConfig(switch_radius_m=100.0, los_radius_m=300.0, arrival_margin_m=5.0))
    assert plain.update(902.0, 0.0).reached  # 98 m from the waypoint: inside its 100 m circle
    assert not margin.update(902.0, 0.0).reached  # ... but not 5 m inside it
    assert margin.update(906.0, 0.0).reached
