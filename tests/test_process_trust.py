"""The autopilot trusts only what it is told to, over the wire: a second GNSS on another address, a
heading from a device that is not the gyro, and a magnetic heading under the gyro's own address are
all ignored and counted, and the ship holds its track; meanwhile every device on the bus answers an
ISO Request for its product information. Two real processes on udp_multicast, through
the public test API (`hil.testing`)."""

import json
import math
import time

import can
import cantools

from hil.testing import BusProbe, Plant, private_bus_spec
from hil.wire.codecs import nmea2000 as n2k

GYRO, INTRUDER = 0x12, 0x11  # the plant's gyro (docs/protocol.md, device map) and a device nobody named
DBC = cantools.database.load_file(str(__import__("pathlib").Path(__file__).resolve().parents[1]
                                      / "hil" / "wire" / "dbc" / "nmea2000_shiphil.dbc"))


def magnetic_heading_frame(source: int, heading_rad: float) -> can.Message:
    """127250 Vessel Heading with Reference = 1 (magnetic), as a magnetic compass sends it."""
    msg = DBC.get_message_by_name("VesselHeading")
    data = msg.encode({"Sid": 0, "Heading": heading_rad, "Deviation": 0.0, "Variation": 0.0, "Reference": 1,
                       "Reserved1": 63}, strict=False)
    return can.Message(arbitration_id=n2k.compose_id(127250, source, priority=2), is_extended_id=True, data=data)


def test_autopilot_ignores_untrusted_position_and_heading(tmp_path):
    spec = private_bus_spec()
    with BusProbe(spec) as probe:
        plant = Plant("seed_route.toml", bus=spec, mode="accelerated", speed=10.0, autopilot="shiphil",
                      out_dir=tmp_path, duration_s=60).start()
        try:
            probe.wait_for(127245, source=0x20, timeout_s=20)  # the autopilot steers
            for _ in range(40):  # 4 s of wall time, 40 s simulated: 500 m off, 90 deg off, each 10 Hz
                probe.send({"lat": 38.805, "lon": 122.005}, source=INTRUDER)
                probe.send({"heading": math.radians(120.0)}, source=INTRUDER)
                probe.send_frame(magnetic_heading_frame(GYRO, math.radians(120.0)))
                time.sleep(0.1)
            # every device of the plant answers an ISO Request for its 126996 Product Information
            probe.send_frame(n2k.iso_request_frame(n2k.PGN_PRODUCT_INFORMATION, source=INTRUDER))
            plant.run_until(t_s=60)
            answers = probe.frames(pgn=n2k.PGN_PRODUCT_INFORMATION)
        finally:
            plant.stop()
    stats = json.loads((tmp_path / "autopilot_stats.json").read_text())
    assert stats.get("refused_position_source", 0) >= 2 * 30  # lat and lon of most of the 40 frames
    assert stats.get("refused_heading_source", 0) >= 30
    assert stats.get("refused_heading_reference", 0) >= 30
    assembler, models = n2k.FastPacketAssembler(), {}
    for seen in answers:
        payload = assembler.feed(seen.source, seen.pgn, seen.frame.data)
        if payload is not None:
            models[seen.source] = n2k.ProductInfo.from_bytes(payload).model_id
    assert models == {0x10: "shiphil steering gear", 0x12: "shiphil gyro compass", 0x14: "shiphil GNSS receiver",
                      0x00: "shiphil engine controller", 0x20: "shiphil track pilot"}
    m = plant.metrics()
    assert m["max_abs_xte_m"] < 5.0, m["max_abs_xte_m"]  # the track held: nothing of it was steered on
