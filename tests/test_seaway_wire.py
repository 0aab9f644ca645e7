"""The goals table's seaway row over the wire: `scenarios/seed_route_seaway.toml` (typical sensors, Hs
2.5 m, Tp 9 s from 45 deg off the bow) run once in lockstep as two processes (autopilot and
plant-emulator, NMEA 2000 sensors and CAN orders), shared by the module:

- the row's bounds of docs/control.md ("On realistic sensors and in a seaway") hold over the wire:
  route completed, turn overshoot below half a ship length, settled RMS XTE below 5 m, fewer than
  6 rudder reversals a minute;
- the in-process loop is the wire: the same scenario in process gives the lockstep run's states.csv,
  every column of every row to the bit, over its first 340 s (the first turn, run hard over: a
  rudder order at the limit goes as the code one step inside it on both ways).
"""

import dataclasses
import pathlib

import pytest

from hil.bench.closed_loop import run_in_process
from hil.wire.records import STATE_COLUMNS, state_fields
from hil.wire.scenario import load_scenario
from plant_emulator.ships import load_ship

pytestmark = pytest.mark.slow

ROOT = pathlib.Path(__file__).resolve().parents[1]
SEAWAY = ROOT / "scenarios" / "seed_route_seaway.toml"
LPP = load_ship("container_a").Lpp


@pytest.fixture(scope="module")
def wire_run(tmp_path_factory):
    from hil.bench.runner import run_over_wire

    out = tmp_path_factory.mktemp("seaway_wire")
    metrics = run_over_wire(load_scenario(SEAWAY), SEAWAY, mode="lockstep", out_dir=out, progress=False,
                            report=False)
    return metrics, (out / "states.csv").read_text().splitlines()


def test_the_seaway_row_holds_over_the_wire(wire_run):
    m, _lines = wire_run
    print({k: m[k] for k in ("max_turn_overshoot_m", "rms_xte_settled_m", "rudder_reversals_per_min")})
    assert m["lockstep_timeouts"] == 0
    assert m["reached"]
    assert m["max_turn_overshoot_m"] < 0.5 * LPP
    assert m["rms_xte_settled_m"] < 5.0
    assert m["rudder_reversals_per_min"] < 6.0


def test_in_process_gives_the_lockstep_states_to_the_bit(wire_run):
    _m, wire_lines = wire_run
    header, wire_rows = wire_lines[0], wire_lines[1:]
    assert header.split(",") == list(STATE_COLUMNS)
    cut = dataclasses.replace(load_scenario(SEAWAY), duration_s=340.0)
    inproc = run_in_process(cut).rows
    assert len(inproc) == 3401 and len(wire_rows) > len(inproc)
    # the first turn runs the rudder hard over (where the two used to part: 35.000 against 34.996 deg)
    assert max(abs(r["rudder_order_deg"]) for r in inproc) > 34.99
    for row, line in zip(inproc, wire_rows):
        fields = state_fields(row)
        diff = {c: (a, b) for c, a, b in zip(STATE_COLUMNS, fields, line.split(",")) if a != b}
        assert not diff, f"t = {row['t_s']:.1f} s: {diff}"
