"""A live run with a fuzzing node on the bus: for 60 simulated seconds it sprays random frames (any
29-bit or 11-bit id, the profile's PGNs from addresses of its own, every length 0..8, all-ones and
random payloads, and frames too short for any field under the plant's and the autopilot's own
addresses). Both
programs keep running, their counters report the rejects, and the track holds."""


import pytest

pytestmark = pytest.mark.serial  # realtime timing / wall-clock work counts: run alone (make test)
import json
import random
import threading

import can

from hil.testing import BusProbe, Plant, private_bus_spec
from hil.wire.codecs import nmea2000 as n2k

PILOT = 0x20
TRUSTED = (0x10, 0x12, 0x14, 0x00, PILOT)  # the plant's devices (docs/protocol.md, device map), the autopilot
PGNS = [0, 59904, 60928, 61444, 127237, 127245, 127250, 127251, 127488, 129025, 129026, 129283]


def random_frame(rng: random.Random) -> can.Message:
    kind = rng.random()
    if kind < 0.15:  # an 11-bit id
        return can.Message(arbitration_id=rng.getrandbits(11), is_extended_id=False,
                           data=rng.randbytes(rng.randint(0, 8)))
    if kind < 0.3:  # too short for any field, under the trusted addresses: corruption, not spoofing (a
        # short frame that still holds a field is decoded, as NMEA 2000 senders drop trailing reserved bytes)
        pgn, source = rng.choice(PGNS), rng.choice(TRUSTED)
        return can.Message(arbitration_id=n2k.compose_id(pgn, source, rng.randint(0, 7)), is_extended_id=True,
                           data=rng.randbytes(rng.randint(0, 1)))
    source = rng.choice([s for s in range(254) if s not in TRUSTED])
    can_id = (n2k.compose_id(rng.choice(PGNS), source, rng.randint(0, 7)) if kind < 0.8
              else (rng.getrandbits(21) << 8) | source)
    data = b"\xff" * 8 if rng.random() < 0.2 else rng.randbytes(rng.randint(0, 8))
    return can.Message(arbitration_id=can_id, is_extended_id=True, data=data)


def test_both_programs_survive_a_fuzzing_node_and_the_track_holds(tmp_path):
    spec = private_bus_spec()
    rng = random.Random(20261216)
    sent = 0
    stop = threading.Event()
    with BusProbe(spec) as probe:
        plant = Plant("seed_route.toml", bus=spec, mode="accelerated", speed=10.0, autopilot="shiphil",
                      out_dir=tmp_path, duration_s=70).start()

        def spray():  # about 500 frames a wall second (5000 per simulated minute at speed 10)
            nonlocal sent
            while not stop.wait(0.002):
                probe.send_frame(random_frame(rng))
                sent += 1

        fuzzer = threading.Thread(target=spray, daemon=True)
        try:
            probe.wait_for(127245, source=PILOT, timeout_s=20)
            fuzzer.start()
            plant.run_until(t_s=65)  # 60 simulated seconds of fuzzing and more
        finally:
            stop.set()
            fuzzer.join(timeout=5)
            plant.stop()
    assert sent > 1000
    pilot = json.loads((tmp_path / "autopilot_stats.json").read_text())
    plant_stats = json.loads((tmp_path / "plant_stats.json").read_text())
    rejects = lambda stats: sum(v for k, v in stats["can_stats"].items()  # noqa: E731
                                if k in ("unknown_id", "wrong_dlc", "unexpected_source", "wrong_length",
                                         "decode_error", "fast_packet_error", "fast_packet_short_frame"))
    assert rejects(pilot) > 0.3 * sent and rejects(plant_stats) > 0.3 * sent, (pilot["can_stats"], plant_stats["can_stats"])
    assert sum(v for k, v in pilot.items() if k.startswith("refused_")) > 0  # believable frames from strangers
    m = plant.metrics()
    assert m["max_abs_xte_m"] < 5.0, m["max_abs_xte_m"]
    assert plant.t_s >= 65
