"""The wire faults of [[faults]] (plant_emulator.wire_faults): what each kind does to the plant's
frames and packets (pure), seeded and deterministic, the lockstep tick markers left alone, refused in
process; over the wire in lockstep: the counters in plant_stats.json, what the autopilot saw, can.log
holding what went on the wire; and the issue's bound: the seed route with 10 % CAN loss."""


import json
import pathlib

import can
import pytest

from hil.wire.codecs import nmea2000 as n2k
from hil.wire.errors import ConfigError
from hil.wire.node import PLANT_COMPONENT, PLANT_DEVICES
from plant_emulator.faults import parse_faults
from plant_emulator.wire_faults import FLOOD_ID, WireFaults

pytestmark = pytest.mark.serial  # lockstep runs that count time-outs against the wall clock: run alone (make test)

PLANT_DEVICE_ADDRESSES = tuple(d.address for d in PLANT_DEVICES)  # the plant's devices (docs/protocol.md)

SEED_ROUTE = pathlib.Path(__file__).resolve().parents[1] / "scenarios" / "seed_route.toml"


def wire(*entries, seed=1, lockstep=False):
    return WireFaults(parse_faults(list(entries)), seed=seed, lockstep=lockstep)


def frame(pgn, data=b"\x01\x02\x03\x04\x05\x06\x07\x08"):
    return can.Message(arbitration_id=n2k.compose_id(pgn, 0x10, priority=2), is_extended_id=True, data=data)


class Msg:
    def __init__(self, kind):
        self.kind = kind

    def get_type(self):
        return self.kind


def test_can_loss_drops_about_its_share_and_is_seeded():
    wf = wire({"kind": "can_loss", "start_s": 1.0, "end_s": 100.0, "probability": 0.1})
    assert len(wf.can(0.5, [frame(127245)] * 10)) == 10  # before the window
    sent = sum(len(wf.can(1.0 + 0.1 * i, [frame(127245)] * 10)) for i in range(500))
    assert wf.injected["can_loss"] == 5000 - sent
    assert 0.08 < wf.injected["can_loss"] / 5000 < 0.12
    again = wire({"kind": "can_loss", "start_s": 1.0, "end_s": 100.0, "probability": 0.1})
    assert sum(len(again.can(1.0 + 0.1 * i, [frame(127245)] * 10)) for i in range(500)) == sent
    other = wire({"kind": "can_loss", "start_s": 1.0, "end_s": 100.0, "probability": 0.1}, seed=2)
    assert sum(len(other.can(1.0 + 0.1 * i, [frame(127245)] * 10)) for i in range(500)) != sent


def test_can_duplicate_corrupt_and_delay():
    wf = wire({"kind": "can_duplicate", "start_s": 0.0})
    out = wf.can(1.0, [frame(127245), frame(129025)])
    assert [n2k.parse_id(f.arbitration_id).pgn for f in out] == [127245, 127245, 129025, 129025]
    wf = wire({"kind": "can_corrupt", "start_s": 0.0, "probability": 1.0})
    original = frame(127245)
    out = [wf.can(0.1 * i, [original])[0] for i in range(200)]
    assert all(f.data != original.data for f in out)
    wrong = sum(len(f.data) != 8 for f in out)
    assert wrong == wf.injected["can_corrupt_length"] and 60 < wrong < 140  # about half
    assert all(bin(int.from_bytes(a, "big") ^ int.from_bytes(original.data, "big")).count("1") == 1
               for a in (f.data for f in out) if len(a) == 8)  # one bit flipped
    wf = wire({"kind": "can_delay", "start_s": 0.0, "end_s": 1.0, "delay_ms": 250.0})
    assert wf.can(0.5, [frame(127245)]) == []
    assert wf.can(0.7, []) == [] and wf.held == 1
    late = wf.can(0.8, [frame(129025)])  # held until 0.75: out with the next burst, first
    assert [n2k.parse_id(f.arbitration_id).pgn for f in late] == [127245]  # 129025 at 0.8 held too
    assert wf.can(1.1, []) and wf.held == 0 and wf.injected["can_delay"] == 2


def test_bus_flood_rate_and_identity():
    wf = wire({"kind": "bus_flood", "start_s": 10.0, "end_s": 20.0, "frames_per_s": 200.0})
    frames = [f for i in range(300) for f in wf.can(0.1 * i, [])]
    assert len(frames) == wf.injected["bus_flood"] == pytest.approx(2000, abs=20)  # 10 s at 200/s
    cid = n2k.parse_id(FLOOD_ID)
    assert (cid.priority, cid.pgn, cid.source) == (0, 65280, 254)
    assert all(f.arbitration_id == FLOOD_ID and len(f.data) == 8 for f in frames)


def test_mavlink_loss_and_delay_and_lockstep_markers_untouched():
    wf = wire({"kind": "mavlink_loss", "start_s": 0.0, "probability": 1.0},
              {"kind": "can_loss", "start_s": 0.0, "probability": 1.0}, lockstep=True)
    packets = [(Msg("HIL_GPS"), b"g"), (Msg("HIL_STATE_QUATERNION"), b"q")]
    assert [p[1] for p in wf.mavlink(1.0, packets)] == [b"q"]  # the tick marker goes through
    assert [n2k.parse_id(f.arbitration_id).pgn for f in wf.can(1.0, [frame(129025), frame(127250)])] == [127250]
    free = wire({"kind": "mavlink_loss", "start_s": 0.0, "probability": 1.0})  # realtime: nothing spared
    assert free.mavlink(1.0, packets) == [] and free.injected["mavlink_loss"] == 2
    wf = wire({"kind": "mavlink_delay", "start_s": 0.0, "delay_ms": 100.0})
    assert wf.mavlink(1.0, packets) == [] and [p[1] for p in wf.mavlink(1.1, [])] == [b"g", b"q"]


def seed_route(tmp_path, faults: str, duration: float | None = None) -> pathlib.Path:
    text = SEED_ROUTE.read_text()
    if duration is not None:
        text = text.replace("duration_s = 1800.0", f"duration_s = {duration}")
    path = tmp_path / "wire_faults.toml"
    path.write_text(text + "\n" + faults)
    return path


def test_wire_faults_are_refused_in_process(tmp_path):
    from hil.bench.closed_loop import run_in_process
    from hil.wire.scenario import load_scenario

    path = seed_route(tmp_path, '[[faults]]\nkind = "mavlink_delay"\nstart_s = 5.0\ndelay_ms = 100.0\n', 30.0)
    with pytest.raises(ConfigError, match=r"faults\[0\]\.kind") as info:
        run_in_process(load_scenario(path))
    assert "acts on the wire" in str(info.value)


WIRE_MIX = """
[[faults]]
kind = "can_loss"
start_s = 0.0
probability = 0.1

[[faults]]
kind = "can_corrupt"
start_s = 40.0
end_s = 45.0
probability = 0.2

[[faults]]
kind = "bus_flood"
start_s = 10.0
end_s = 20.0
frames_per_s = 100.0

[[faults]]
kind = "mavlink_loss"
start_s = 30.0
end_s = 40.0
probability = 0.5

# every frame but the heading (lockstep's tick marker on CAN) over the first ticks: no position yet
[[faults]]
kind = "can_loss"
start_s = 0.0
end_s = 0.25
probability = 1.0
"""


def test_wire_faults_act_over_the_wire_in_lockstep(tmp_path):
    from hil.bench.runner import run_over_wire
    from hil.wire.logs import read_candump
    from hil.wire.scenario import load_scenario

    path = seed_route(tmp_path, WIRE_MIX, 45.0)
    run_over_wire(load_scenario(path), path, mode="lockstep", out_dir=tmp_path / "run", report=False)
    out = tmp_path / "run"
    plant = json.loads((out / "plant_stats.json").read_text())
    pilot = json.loads((out / "autopilot_stats.json").read_text())
    injected = plant["injected"]
    # corruption last: a bit flip in a full-length position frame is believed by the autopilot and
    # may end the route early (a known weakness, reported), so the run may stop inside its window
    assert plant["ticks"] >= 401
    # 100/s over [10, 20): the last burst in the window is the step at 19.9 s (plant step resolution)
    assert injected["bus_flood"] == pytest.approx(1000, abs=12)
    assert pilot["can_stats"]["unknown_id"] >= injected["bus_flood"]
    assert injected["can_corrupt"] > 0
    # the autopilot reads NMEA 2000 ([wire] source default): the plant's only MAVLink is the tick
    # marker, which lockstep spares, so mavlink_loss has nothing to drop (its test: the next one)
    assert injected.get("mavlink_loss", 0) == 0
    # about 10 % of the plant's frames lost (the heading frames, lockstep's tick markers, spared)
    share = injected["can_loss"] / (plant["can_sent"] + injected["can_loss"])
    assert 0.05 < share < 0.11
    # what the autopilot saw: every frame that went on the wire, the wrong lengths rejected; besides
    # the plant's bursts (can_sent) only the claims its devices sent on their own: the answers to the
    # autopilot's ISO Request, and their claims at start if the autopilot was listening by then
    assert pilot["can_received"] == plant["can_sent"] + pilot["claims_and_requests_received"]
    assert 4 <= pilot["claims_and_requests_received"] <= 8
    # (a short frame holding every mapped field is still decoded: docs/faults.md, short_frame_padded)
    stats = pilot["can_stats"]
    assert stats.get("wrong_dlc", 0) > 0
    assert stats.get("wrong_dlc", 0) + stats.get("short_frame_padded", 0) >= injected["can_corrupt_length"]
    # can.log holds the frames as they went on the wire: the plant's, the flood's
    sent = [f for f in read_candump(out / "can.log") if f.is_extended_id
            and n2k.parse_id(f.arbitration_id).source in (*PLANT_DEVICE_ADDRESSES, 254)]
    assert len(sent) >= plant["can_sent"]
    assert sum(f.arbitration_id == FLOOD_ID for f in sent) == injected["bus_flood"]
    from hil.wire.logs import read_tlog

    sent = {msg.get_type() for _t, msg in read_tlog(out / "mavlink.tlog") if msg.get_srcComponent() == PLANT_COMPONENT}
    assert sent == {"HIL_STATE_QUATERNION"}  # HIL_GPS and RAW_RPM would go unread: not sent
    # the first position fixes are lost (the last fault): those ticks have no data and are still answered
    assert pilot["ticks_without_data"] >= 1
    assert plant.get("lockstep_timeouts", 0) == 0


def test_mavlink_loss_acts_over_the_wire_where_the_autopilot_reads_mavlink(tmp_path):
    """With ``[wire] source = "mavlink"`` the plant sends HIL_GPS (and RAW_RPM) too: there the tlog
    (what went on the wire) has about half the fixes in the loss window, the tick markers all."""
    from hil.bench.runner import run_over_wire
    from hil.wire.logs import read_tlog
    from hil.wire.scenario import load_scenario

    loss = '[[faults]]\nkind = "mavlink_loss"\nstart_s = 30.0\nend_s = 40.0\nprobability = 0.5\n'
    path = seed_route(tmp_path, '[wire]\nsource = "mavlink"\n\n' + loss, 40.0)
    run_over_wire(load_scenario(path), path, mode="lockstep", out_dir=tmp_path / "run", report=False)
    plant = json.loads((tmp_path / "run" / "plant_stats.json").read_text())
    log = [(t, msg.get_type()) for t, msg in read_tlog(tmp_path / "run" / "mavlink.tlog")
           if msg.get_srcComponent() == PLANT_COMPONENT]
    fixes = [t for t, kind in log if kind == "HIL_GPS"]
    before = sum(20.0 <= t < 30.0 for t in fixes)
    during = sum(30.0 <= t < 40.0 for t in fixes)
    assert before > 0 and 0.3 * before < during < 0.7 * before
    assert plant["injected"]["mavlink_loss"] > before - during  # RAW_RPM lost too
    assert sum(kind == "HIL_STATE_QUATERNION" for _t, kind in log) == plant["ticks"]  # markers spared
    assert plant.get("lockstep_timeouts", 0) == 0


def test_seed_route_is_completed_with_ten_percent_can_loss(tmp_path):
    """The issue's bound: 10 % CAN loss over the whole run, lockstep."""
    from hil.bench.runner import run_over_wire
    from hil.wire.scenario import load_scenario

    path = seed_route(tmp_path, '[[faults]]\nkind = "can_loss"\nstart_s = 0.0\nprobability = 0.1\n')
    result = run_over_wire(load_scenario(path), path, mode="lockstep", out_dir=tmp_path / "run", report=False)
    metrics = json.loads((tmp_path / "run" / "metrics.json").read_text())
    assert metrics["reached"] and metrics["rms_xte_settled_m"] < 5.0
    plant = json.loads((tmp_path / "run" / "plant_stats.json").read_text())
    assert plant["injected"]["can_loss"] > 0.05 * plant["can_sent"]
    assert result is not None
    assert plant.get("lockstep_timeouts", 0) == 0
