"""The wire node both programs stand on (`hil.wire.node.WireNode`): address claim and ISO request
answers, decoding with a source filter, the drain loop (BAD_DATA counted), the burst, frames streamed as encoded, a close that
never swallows a stop request, and an address contention resolved between two processes."""

import json
import random
import socket
import subprocess
import sys
import textwrap
import time

import pytest

from hil.wire.bus import open_bus
from hil.wire.codecs import mavlink as mv
from hil.wire.codecs import nmea2000 as n2k
from hil.wire.codecs.can import CanProfile
from hil.wire.links import open_mavlink
from hil.wire.node import AUTOPILOT_COMPONENT, PLANT_COMPONENT, WireNode, device_name
from hil.wire.process import StopRequested


def random_port():
    # other suites may use udp_multicast at the same time: keep each test on its own port
    return random.randint(44000, 47999)


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def recv_all(bus, wait_s=0.2) -> list:
    out, end = [], time.monotonic() + wait_s
    while time.monotonic() < end:
        msg = bus.recv(timeout=0.02)
        if msg is not None:
            out.append(msg)
    return out


@pytest.fixture
def wire():
    """A node (address 0x10, orders accepted from 0x20 only) on a private bus, a second device on
    that bus, and a MAVLink peer listening where the node sends."""
    spec, port = f"udp_multicast:{random_port()}", free_udp_port()
    peer = open_mavlink(f"udpin:127.0.0.1:{port}", 1, AUTOPILOT_COMPONENT)
    node = WireNode.open("test-node", bus=spec, mavlink_url=f"udpout:127.0.0.1:{port}", component=PLANT_COMPONENT,
                         can_profile="default", devices=[n2k.AddressClaimer(device_name(0x10, 155), 0x10)],
                         accept_sources=(0x20,))
    other = open_bus(spec)
    try:
        yield node, other, peer
    finally:
        node.close()
        other.shutdown()
        peer.close()


def test_claim_at_start_and_iso_requests_answered_global_and_direct(wire):
    node, other, _peer = wire
    node.on_can = node.decode
    node.start()
    claims = [n2k.parse_address_claim(m) for m in recv_all(other)]
    assert claims == [(0x10, device_name(0x10, 155))]
    other.send(n2k.iso_request_frame(n2k.PGN_ADDRESS_CLAIM, source=0x20))
    other.send(n2k.iso_request_frame(n2k.PGN_ADDRESS_CLAIM, source=0x20, destination=0x10))
    other.send(n2k.iso_request_frame(n2k.PGN_ADDRESS_CLAIM, source=0x20, destination=0x11))  # not us
    node.drain(0.5)
    time.sleep(0.05)
    node.drain(0.0)
    answers = [n2k.parse_address_claim(m) for m in recv_all(other)]
    assert answers == [(0x10, device_name(0x10, 155))] * 2


def test_decode_takes_the_accepted_source_only(wire):
    node, _other, _peer = wire
    profile = CanProfile.load("default")
    [heading] = profile.encode({"heading": 1.0}, 0x20)
    [stranger] = profile.encode({"heading": 1.0}, 0x21)
    assert node.decode(heading).values == {"heading": pytest.approx(1.0, abs=1e-4)}
    assert node.decode(stranger) is None and node.profile.stats["unexpected_source"] == 1


def test_a_device_that_lost_its_address_stays_silent(wire):
    node, _other, _peer = wire
    fixed = WireNode(node.program, node.profile, node.bus, node.link,
                     [n2k.AddressClaimer(n2k.IsoName(unique_number=9, arbitrary_address_capable=False), 0x10)],
                     PLANT_COMPONENT)
    winner = n2k.IsoName(unique_number=1, arbitrary_address_capable=False)
    sent = []
    fixed.on_sent = sent.append
    assert fixed.decode(n2k.address_claim_frame(winner, 0x10)) is None
    assert [f.arbitration_id for f in sent] == [0x18EEFFFE]  # "cannot claim", from the null address
    out = []
    fixed.encode({"rudder_order": 0.1}, out)
    assert out == [] and fixed.stats["no_address"] == 1 and fixed.address == n2k.NULL_ADDRESS


def test_drain_hands_on_frames_and_messages_and_counts_bad_data(wire):
    node, other, peer = wire
    got_can, got_mav, rounds = [], [], []
    node.on_can, node.on_mav = got_can.append, got_mav.append
    node.after_round = lambda: rounds.append(1)
    profile = CanProfile.load("default")
    other.send(profile.encode({"heading": 0.5}, 0x20)[0])
    node.burst([], [node.pack(mv.raw_rpm(mv.ShaftSpeed(1.0)))])  # the listening peer learns where we are
    assert peer.recv(timeout=2.0) is not None
    good = mv.MavlinkCodec(1, AUTOPILOT_COMPONENT).pack(mv.raw_rpm(mv.ShaftSpeed(42.0)))
    peer.conn.write(b"garbage-bytes" + good)
    deadline = time.monotonic() + 2.0
    while (not got_can or not got_mav) and time.monotonic() < deadline:
        node.drain(0.1)
    assert len(got_can) == 1 and [m.get_type() for m in got_mav] == ["RAW_RPM"]
    assert got_mav[0].frequency == 42.0 and node.stats["mav_bad_data"] >= 1 and rounds
    assert node.drain(0.0) is False


def test_burst_sends_the_frames_then_one_datagram(wire):
    node, other, peer = wire
    profile = CanProfile.load("default")
    frames = profile.encode({"rudder_order": 0.1}, 0x10) + profile.encode({"rpm_order": 50.0}, 0x10)
    node.burst(frames, [node.pack(mv.raw_rpm(mv.ShaftSpeed(k))) for k in (1.0, 2.0, 3.0)])
    assert [m.arbitration_id for m in recv_all(other)] == [f.arbitration_id for f in frames]
    data, _ = peer.conn.port.recvfrom(65536)  # one datagram holds all three
    assert [m.frequency for m in mv.MavlinkCodec(1, AUTOPILOT_COMPONENT).parse(data)] == [1.0, 2.0, 3.0]


def test_streamed_frames_go_out_as_they_are_encoded(wire):
    """`streaming`: each frame is on the bus the moment `encode` appends it (the peer can read it
    before the next is encoded), in order, and the list keeps them for the program's log."""
    node, other, _peer = wire
    node.start()
    recv_all(other, 0.1)  # the node's address claim
    out = node.streaming()
    node.encode({"rudder_position": 0.1}, out)
    first = other.recv(timeout=1.0)  # already sent: nothing else has been encoded yet
    assert first is not None and bytes(first.data) == bytes(out[0].data)
    node.encode({"heading": 1.0}, out)
    node.encode({"yaw_rate": 0.01}, out)
    later = recv_all(other)
    assert [m.arbitration_id for m in [first] + later] == [f.arbitration_id for f in out]
    assert len(out) == 3 and isinstance(out, list)


def test_close_closes_everything_and_raises_a_stop_that_landed_meanwhile(wire):
    node, _other, _peer = wire
    closed = []

    def stopped():
        raise StopRequested("SIGTERM")

    def broken():
        raise OSError("gone")

    with pytest.raises(StopRequested):
        node.close(stopped, broken, lambda: closed.append("log"))
    assert closed == ["log"] and node.link.conn.port.fileno() == -1


CLAIMANT = textwrap.dedent("""
    import json, sys, time
    from hil.wire.codecs import nmea2000 as n2k
    from hil.wire.node import PLANT_COMPONENT, WireNode
    node = WireNode.open("claimant", bus=sys.argv[1], mavlink_url=f"udpout:127.0.0.1:{sys.argv[2]}",
                         component=PLANT_COMPONENT, can_profile="default",
                         devices=[n2k.AddressClaimer(n2k.IsoName(unique_number=5, device_function=155), 0x10)])
    node.on_can = node.decode
    print("ready", flush=True)
    sys.stdin.readline()
    node.start()
    end = time.monotonic() + 1.5
    while time.monotonic() < end:
        node.drain(0.05)
    node.close()
    print(json.dumps({"address": node.address, "peers": {str(a): n.unique_number for a, n in node.peers.items()}}))
""")


def test_two_processes_resolve_an_address_claim_contention():
    spec = f"udp_multicast:{random_port()}"
    other = subprocess.Popen([sys.executable, "-c", CLAIMANT, spec, str(free_udp_port())], stdin=subprocess.PIPE,
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    node = WireNode.open("winner", bus=spec, mavlink_url=f"udpout:127.0.0.1:{free_udp_port()}",
                         component=PLANT_COMPONENT, can_profile="default",
                         devices=[n2k.AddressClaimer(n2k.IsoName(unique_number=1), 0x10)])  # lower NAME: wins
    node.on_can = node.decode
    try:
        assert other.stdout.readline().strip() == "ready"
        other.stdin.write("go\n")
        other.stdin.flush()
        node.start()
        end = time.monotonic() + 0.8
        while time.monotonic() < end:
            node.drain(0.05)
        answers = []
        node.on_can = lambda msg: answers.append(n2k.parse_address_claim(msg))
        node.bus.send(n2k.iso_request_frame(n2k.PGN_ADDRESS_CLAIM, source=node.address))
        end = time.monotonic() + 0.5
        while time.monotonic() < end:
            node.drain(0.05)
        out, err = other.communicate(timeout=10)
    finally:
        node.close()
        if other.poll() is None:
            other.kill()
            other.wait()
    assert other.returncode == 0, err
    result = json.loads(out.strip().splitlines()[-1])
    assert node.address == 0x10 and result["address"] == 0x11
    assert node.peers[0x11].unique_number == 5 and result["peers"] == {str(0x10): 1}
    assert (0x11, node.peers[0x11]) in answers  # the other device answers the ISO request from 0x11


def test_the_plant_plays_an_engine_controller_that_takes_the_tsc1_to_it(wire):
    # two devices on one node: the steering gear (0x10) and the J1939 engine controller (0x00) the
    # autopilot's TSC1 goes to; a TSC1 to another engine is not ours (counted), a request to 0x00 answered
    node, other, _peer = wire
    from hil.wire.node import ENGINE_ADDRESS

    engine_name = device_name(ENGINE_ADDRESS, n2k.DEVICE_FUNCTION_ENGINE, n2k.DEVICE_CLASS_PROPULSION)
    plant = WireNode(node.program, node.profile, node.bus, node.link,
                     [n2k.AddressClaimer(device_name(0x10, 155), 0x10), n2k.AddressClaimer(engine_name, ENGINE_ADDRESS)],
                     PLANT_COMPONENT, accept_sources=(0x20,))
    plant.start()
    claims = dict(n2k.parse_address_claim(m) for m in recv_all(other))
    assert claims == {0x10: device_name(0x10, 155), ENGINE_ADDRESS: engine_name}
    assert (engine_name.device_function, engine_name.device_class) == (140, 50)
    profile = CanProfile.load("default")
    [to_engine] = profile.encode({"rpm_order": 80.0}, 0x20, destination=ENGINE_ADDRESS)
    [elsewhere] = profile.encode({"rpm_order": 80.0}, 0x20, destination=0x05)
    assert plant.decode(to_engine).values == {"rpm_order": 80.0}
    assert plant.decode(elsewhere) is None and plant.stats["not_for_us"] == 1
    sent = []
    plant.on_sent = sent.append
    plant.decode(n2k.iso_request_frame(n2k.PGN_ADDRESS_CLAIM, source=0x20, destination=ENGINE_ADDRESS))
    assert [n2k.parse_address_claim(m) for m in sent] == [(ENGINE_ADDRESS, engine_name)]


def test_a_pgn_goes_out_at_most_at_its_rate():
    from hil.wire.node import PgnSchedule

    schedule = PgnSchedule({129026: 4.0, 129283: 1.0})
    sent = {129026: [], 129283: [], 127250: []}
    for k in range(31):  # readings at 10 Hz for 3 s
        t = k * 0.1
        for pgn, times in sent.items():
            if schedule.due(pgn, t):
                times.append(round(t, 3))
    assert sent[129026] == [0.0, 0.3, 0.5, 0.8, 1.0, 1.3, 1.5, 1.8, 2.0, 2.3, 2.5, 2.8, 3.0]  # 4 a second
    assert sent[129283] == [0.0, 1.0, 2.0, 3.0]
    assert len(sent[127250]) == 31  # not on the schedule: every reading
    slow = PgnSchedule({129026: 4.0})
    assert [t for t in (0.0, 1.0, 2.0, 3.0) if slow.due(129026, t)] == [0.0, 1.0, 2.0, 3.0]  # 1 Hz fixes: each


def test_node_encode_keeps_the_schedule_and_the_rates_are_checked(wire):
    from hil.wire.errors import UserError
    from hil.wire.node import PLANT_SCHEDULED_PGNS, pgn_schedule

    node, _other, _peer = wire
    node.schedule = pgn_schedule(PLANT_SCHEDULED_PGNS, {129026: 4.0, 61444: 5.0}, control_rate_hz=10.0)
    out = []
    for k in range(10):
        node.encode({"cog": 1.0, "sog": 3.0}, out, t=0.1 * k)
        node.encode({"heading": 1.0}, out, t=0.1 * k)
        node.encode({"rpm": 100.0}, out, t=0.1 * k)  # shaft speed: EEC1 (61444) on the default profile
    pgns = [n2k.parse_id(f.arbitration_id).pgn for f in out]
    assert pgns.count(129026) == 4 and pgns.count(127250) == 10 and pgns.count(61444) == 5
    assert 127488 not in pgns  # the default profile sends shaft speed once: the frame the autopilot reads
    with pytest.raises(UserError, match="129283: not a PGN this program sends"):
        pgn_schedule(PLANT_SCHEDULED_PGNS, {129283: 1.0})
    with pytest.raises(UserError, match="at least the control rate, 10 Hz"):
        pgn_schedule(PLANT_SCHEDULED_PGNS, {127250: 5.0}, control_rate_hz=10.0)
    assert pgn_schedule(PLANT_SCHEDULED_PGNS, control_rate_hz=20.0).periods[127250] == pytest.approx(0.05)


@pytest.mark.parametrize("text", ["129026", "129026=0", "129026=-1", "x=4", "129026=nan", "129026=1000"])
def test_a_bad_can_rate_flag_says_what_is_expected(text):
    import argparse

    from hil.wire.process import pgn_rate_arg

    assert pgn_rate_arg("129026=4") == (129026, 4.0) and pgn_rate_arg("0x1F802=2.5") == (129026, 2.5)
    with pytest.raises(argparse.ArgumentTypeError, match="PGN=HZ expected"):
        pgn_rate_arg(text)
