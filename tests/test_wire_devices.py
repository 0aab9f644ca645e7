"""Every NMEA 2000 device the bench plays does what a device on a real bus does besides its data:
126996 Product Information (a fast packet, layout in the DBC) on an ISO Request, 126993 Heartbeat every
60 s, and its own NAME and address; the plant's devices (`hil.wire.node.PLANT_DEVICES`) answer for
themselves on a real python-can bus (udp_multicast)."""

import random
import time

import pytest

from hil.wire.bus import open_bus
from hil.wire.codecs import CodecError
from hil.wire.codecs import nmea2000 as n2k
from hil.wire.codecs.can import CanProfile
from hil.wire.node import AUTOPILOT_DEVICE, PLANT_COMPONENT, PLANT_DEVICES, WireNode

from test_wire_node import recv_all

INFO = n2k.ProductInfo(model_id="shiphil gyro compass", software_version="shiphil 0.1.0", model_version="gyro",
                       serial_code="005A29", product_code=4242)


def test_product_information_round_trips_as_a_fast_packet():
    payload = INFO.to_bytes()
    assert len(payload) == 134
    assert payload[:4] == bytes([0x34, 0x08, 0x92, 0x10])  # version 2.100 = 2100, product code 4242, little-endian
    assert payload[4:24] == b"shiphil gyro compass" and payload[24:36] == b"\xff" * 12  # ASCII, 0xFF padded
    assert payload[-2:] == bytes([0, 1])  # certification level 0, one load equivalency (50 mA)
    frames = n2k.product_information_frames(INFO, 0x12, sequence=3)
    assert len(frames) == 20 and all(len(f.data) == 8 for f in frames)  # 6 + 19 x 7 = 139 >= 134 bytes
    cid = n2k.parse_id(frames[0].arbitration_id)
    assert (cid.pgn, cid.source, cid.priority) == (126996, 0x12, 6)
    assert frames[0].data[:2] == bytes([3 << 5, 134])  # sequence 3, frame 0, the length
    assembler = n2k.FastPacketAssembler()
    done = [assembler.feed(0x12, 126996, f.data) for f in frames]
    assert done[:-1] == [None] * 19 and n2k.ProductInfo.from_bytes(done[-1]) == INFO


@pytest.mark.parametrize("bad", [dict(model_id="x" * 33), dict(serial_code="Nº1")])
def test_product_information_refuses_what_it_cannot_carry(bad):
    fields = {"model_id": "m", "software_version": "v", **bad}
    with pytest.raises(CodecError):
        n2k.ProductInfo(**fields).to_bytes()
    with pytest.raises(CodecError):
        n2k.ProductInfo.from_bytes(b"\x00" * 133)


def test_heartbeat_every_sixty_seconds_with_its_counter():
    frame = n2k.heartbeat_frame(0x14, sequence=254)
    assert frame.arbitration_id == 0x1DF01114  # priority 7, PGN 126993, from 0x14
    assert bytes(frame.data) == bytes.fromhex("701701CCFFFFFFFF")  # 60.00 s, counter 254 mod 253 = 1, controller 2 n/a
    assert n2k.parse_heartbeat(frame) == {"interval_s": 60.0, "sequence": 1, "controller1": 0, "controller2": 3,
                                          "equipment": 0}
    claimer = n2k.AddressClaimer(n2k.IsoName(unique_number=7), 0x14)
    sent = {t: claimer.heartbeat(t) for t in (0.0, 0.1, 59.9, 60.0, 60.1, 120.0, 400.0, 430.0, 460.0)}
    assert [t for t, frames in sent.items() if frames] == [0.0, 60.0, 120.0, 400.0, 460.0]  # a gap: afresh
    assert [n2k.parse_heartbeat(sent[t][0])["sequence"] for t in (0.0, 60.0, 120.0, 400.0)] == [0, 1, 2, 3]
    lost = n2k.AddressClaimer(n2k.IsoName(unique_number=9, arbitrary_address_capable=False), 0x14)
    lost.handle(n2k.address_claim_frame(n2k.IsoName(unique_number=1, arbitrary_address_capable=False), 0x14))
    assert not lost.claimed and lost.heartbeat(0.0) == []  # no address: nothing but its claims
    assert n2k.parse_heartbeat(n2k.iso_request_frame(126993, 0x20)) is None


def product_infos(frames) -> dict:
    """address -> ProductInfo of the 126996 messages among `frames`."""
    assembler, out = n2k.FastPacketAssembler(), {}
    for frame in frames:
        cid = n2k.parse_id(frame.arbitration_id)
        if cid.pgn == n2k.PGN_PRODUCT_INFORMATION:
            payload = assembler.feed(cid.source, cid.pgn, frame.data)
            if payload is not None:
                out[cid.source] = n2k.ProductInfo.from_bytes(payload)
    return out


def test_the_plant_devices_answer_iso_requests_on_a_real_bus():
    spec = f"udp_multicast:{random.randint(44000, 47999)}"
    plant = [d for d in PLANT_DEVICES if d.key != "compass"]
    node = WireNode.open("plant", bus=spec, mavlink_url="udpout:127.0.0.1:9", component=PLANT_COMPONENT,
                         can_profile="default", devices=[d.claimer() for d in plant])
    other = open_bus(spec)
    try:
        node.start()
        claims = dict(n2k.parse_address_claim(m) for m in recv_all(other, 0.3))
        expected = {d.address: (d.device_class, d.function) for d in plant}
        assert {a: (name.device_class, name.device_function) for a, name in claims.items()} == expected
        assert expected == {0x10: (40, 155), 0x12: (60, 140), 0x14: (60, 145), 0x00: (50, 140)}
        assert len({name.to_int() for name in claims.values()}) == 4  # a NAME each

        def answers(request):
            other.send(request)
            end = time.monotonic() + 0.3
            while time.monotonic() < end:
                frame = node.bus.recv(timeout=0.02)
                if frame is not None:
                    node.decode(frame)
            return recv_all(other, 0.2)

        to_all = answers(n2k.iso_request_frame(n2k.PGN_PRODUCT_INFORMATION, source=0x42))
        infos = product_infos(to_all)
        assert {a: info.model_id for a, info in infos.items()} == {d.address: d.model for d in plant}
        assert all(info.software_version.startswith("shiphil ") for info in infos.values())
        assert len(to_all) == 20 * len(plant)
        to_gyro = answers(n2k.iso_request_frame(n2k.PGN_PRODUCT_INFORMATION, source=0x42, destination=0x12))
        assert set(product_infos(to_gyro)) == {0x12} and len(to_gyro) == 20  # the others keep quiet
        claims_again = answers(n2k.iso_request_frame(n2k.PGN_ADDRESS_CLAIM, source=0x42))
        assert dict(n2k.parse_address_claim(m) for m in claims_again) == claims
        beats: list = []
        node.heartbeat(0.0, beats)
        node.heartbeat(1.0, beats)  # not due again for 60 s
        assert [n2k.parse_id(f.arbitration_id).source for f in beats] == [d.address for d in plant]
        # another device's heartbeat and product information are network management, not data
        assert node.decode(n2k.heartbeat_frame(0x42, 0)) is None and node.stats["heartbeats_received"] == 1
    finally:
        node.close()
        other.shutdown()


def test_the_profile_leaves_network_management_alone():
    # a 126996 or 126993 frame decodes to no semantic value: the programs never take data from them
    profile = CanProfile.load("default")
    for frame in n2k.product_information_frames(INFO, 0x12, 0) + [n2k.heartbeat_frame(0x12, 0)]:
        decoded = profile.decode(frame)
        assert decoded is None or decoded == {}
    assert AUTOPILOT_DEVICE.claimer().product.model_id == "shiphil track pilot"


@pytest.mark.skipif(__import__("shutil").which("analyzerjs") is None, reason="canboatjs analyzerjs not installed")
def test_canboat_decodes_every_device_s_product_information_heartbeat_and_nack():
    """CANboat's analyzer (canboatjs `analyzerjs`) reads each plant device's 126996 (a fast packet),
    126993, and the 59392 NACK it answers a request for 130306 Wind Data with (none of them sends
    it; a request for one it sends gets no NACK), as the bench means them."""
    import json
    import subprocess

    lines = []
    for device in PLANT_DEVICES:
        claimer = device.claimer()
        claimer.start()
        frames = (n2k.product_information_frames(claimer.product, device.address, 0) + [n2k.heartbeat_frame(device.address, 3)]
                  + claimer.handle(n2k.iso_request_frame(130306, 0x20, destination=device.address)))
        assert claimer.handle(n2k.iso_request_frame(127250 if device.key in ('gyro', 'compass') else 129025
                                                    if device.key == 'gnss' else 127245 if device.key == 'steering'
                                                    else 127488, 0x20, destination=device.address)) == []
        lines += [f"({1.0 + 0.001 * len(lines):.6f}) can0 {m.arbitration_id:08X}#{bytes(m.data).hex().upper()}"
                  for m in frames]
    out = subprocess.run(["analyzerjs"], input="\n".join(lines) + "\n", capture_output=True, text=True,
                         timeout=60).stdout
    decoded = {(d["pgn"], d["src"]): d["fields"] for d in map(json.loads, out.splitlines()) if d.get("pgn")}
    for device in PLANT_DEVICES:
        info, beat = decoded[(126996, device.address)], decoded[(126993, device.address)]
        product = device.claimer().product
        assert (info["Model ID"], info["Software Version Code"], info["Model Version"], info["Model Serial Code"],
                info["NMEA 2000 Version"], info["Load Equivalency"]) == (
            product.model_id, product.software_version, product.model_version, product.serial_code,
            pytest.approx(product.nmea2000_version), product.load_equivalency)
        assert (beat["Data transmit offset"], beat["Sequence Counter"], beat["Equipment Status"]) == (
            "00:01:00", 3, "Operational")
        assert decoded[(59392, device.address)] == {"Control": "NAK", "PGN": 130306}
