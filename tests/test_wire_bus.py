"""Bus factory and logs: spec strings, the SocketCAN refusal, echo-free udp_multicast, two OS processes
exchanging 1000 frames at 1 kHz, candump logs (both forms) and tlogs read by pymavlink's mavlogdump."""

import json
import math
import random
import re
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import can
import pytest

from hil.wire import bus as hbus
from hil.wire import logs
from hil.wire.codecs import mavlink as mv
from hil.wire.codecs.can import CanProfile
from hil.wire.node import PLANT_COMPONENT
from hil.wire.errors import UserError, WireSetupError


def random_port():
    # other suites may use udp_multicast at the same time: keep each test on its own port
    return random.randint(44000, 47999)


def test_socketcan_refused_here_with_advice():
    if hbus.socketcan_available("vcan0"):
        pytest.skip("this machine has vcan0")
    with pytest.raises(WireSetupError) as err:
        hbus.open_bus("socketcan:vcan0")
    assert "udp_multicast" in str(err.value) and "vcan0" in str(err.value)
    assert hbus.default_bus_spec() == "udp_multicast"


@pytest.mark.parametrize("spec", ["", "serial:/dev/ttyS0", "virtual", "udp_multicast:80", "udp_multicast:x"])
def test_bad_specs_refused(spec):
    with pytest.raises(WireSetupError):
        hbus.open_bus(spec)


def test_multicast_group_is_interface_local():
    assert hbus.MULTICAST_GROUP == "ff11:7079:7468:6f6e:6465:6d6f:6d63:6173"
    b = hbus.open_bus(f"udp_multicast:{random_port()}")
    try:
        assert b._multicast._send_destination[0] == hbus.MULTICAST_GROUP
    finally:
        b.shutdown()


def test_virtual_bus_between_two_handles():
    a, b = hbus.open_bus("virtual:wire_test"), hbus.open_bus("virtual:wire_test")
    try:
        a.send(can.Message(arbitration_id=0x09F11220, is_extended_id=True, data=b"\x01" * 8))
        got = b.recv(1.0)
        assert got is not None and got.arbitration_id == 0x09F11220
        assert a.recv(0.05) is None  # never our own frame back
    finally:
        a.shutdown()
        b.shutdown()


@pytest.mark.parametrize("kernel_filter", [True, False], ids=["kernel-filter", "userspace-filter"])
def test_udp_multicast_drops_own_frames_only(kernel_filter):
    port = random_port()
    a = hbus.EchoFreeUdpMulticastBus(channel=hbus.MULTICAST_GROUP, port=port, hop_limit=1,
                                     kernel_echo_filter=kernel_filter)
    b = hbus.open_bus(f"udp_multicast:{port}")
    try:
        # Linux: the own frames never reach the socket; elsewhere they are recognised and dropped
        expected = "kernel" if kernel_filter and sys.platform.startswith("linux") else "userspace"
        assert a.echo_filter == expected
        msg = can.Message(arbitration_id=0x09F11220, is_extended_id=True, data=b"\x02" * 8)
        a.send(msg)
        a.send(msg)  # identical frame twice: both must reach b, neither may come back to a
        assert b.recv(1.0) is not None and b.recv(1.0) is not None
        assert a.recv(0.2) is None
        assert a.own_frames_dropped == (0 if expected == "kernel" else 2)
        b.send(msg)
        got = a.recv(1.0)
        assert got is not None and bytes(got.data) == b"\x02" * 8
        assert abs(got.timestamp - time.time()) < 1.0  # the kernel's receive stamp, on time.time()'s clock
    finally:
        a.shutdown()
        b.shutdown()


def test_a_poll_reads_waiting_frames_in_order_with_their_kernel_stamps():
    """recv(0.0) on udp_multicast reads the socket at once (no select first): the frames waiting, in
    the order sent, each stamped by the kernel on arrival; None when nothing waits."""
    port = random_port()
    a, b = hbus.open_bus(f"udp_multicast:{port}"), hbus.open_bus(f"udp_multicast:{port}")
    try:
        assert b._poll_direct  # Linux: python-can asks the kernel for SO_TIMESTAMPNS stamps
        assert b.recv(0.0) is None
        before = time.time()
        for i in range(5):
            a.send(can.Message(arbitration_id=0x100 + i, is_extended_id=False, data=bytes([i] * 8)))
        after = time.time()
        got = []
        deadline = time.monotonic() + 2.0
        while len(got) < 5 and time.monotonic() < deadline:
            frame = b.recv(0.0)
            if frame is not None:
                got.append(frame)
        assert [f.arbitration_id for f in got] == [0x100 + i for i in range(5)]
        assert [bytes(f.data) for f in got] == [bytes([i] * 8) for i in range(5)]
        stamps = [f.timestamp for f in got]
        assert stamps == sorted(stamps) and before - 0.001 <= stamps[0] and stamps[-1] <= after + 0.5
        assert b.recv(0.0) is None
    finally:
        a.shutdown()
        b.shutdown()


def test_udp_multicast_talks_with_plain_python_can_programs():
    # a python-can program of the user's (can.viewer, a script) on the same group sends from the
    # group's port: the kernel filter must not drop it, and it must hear us
    port = random_port()
    ours = hbus.open_bus(f"udp_multicast:{port}")
    plain = can.Bus(interface="udp_multicast", channel=hbus.MULTICAST_GROUP, port=port, hop_limit=1)
    try:
        plain.send(can.Message(arbitration_id=0x123, is_extended_id=False, data=b"\x01"))
        got = ours.recv(1.0)
        assert got is not None and got.arbitration_id == 0x123
        ours.send(can.Message(arbitration_id=0x456, is_extended_id=False, data=b"\x02"))
        seen = [plain.recv(1.0), plain.recv(0.2)]  # its own frame comes back to it, then ours
        assert 0x456 in [m.arbitration_id for m in seen if m is not None]
        assert ours.recv(0.2) is None
    finally:
        ours.shutdown()
        plain.shutdown()


RECEIVER = textwrap.dedent("""
    import json, sys, time
    from hil.wire.bus import open_bus
    from hil.wire.codecs.can import CanProfile
    bus = open_bus(sys.argv[1]); n = int(sys.argv[2])
    profile = CanProfile.load("default")
    print("ready", flush=True)
    seqs, headings, last = [], [], time.monotonic()
    while len(seqs) < n and time.monotonic() - last < 3.0:
        msg = bus.recv(0.5)
        if msg is None:
            continue
        last = time.monotonic()
        values = profile.decode(msg, sources={0x21})
        if values is None:
            continue
        seqs.append(int.from_bytes(bytes(msg.data[3:7]), "little") >> 8)  # counter rides in Deviation/Variation
        headings.append(values["heading"])
    bus.shutdown()
    print(json.dumps({"seqs": seqs, "headings": headings, "stats": dict(profile.stats)}), flush=True)
""")


def test_two_processes_1000_frames_at_1khz_over_udp_multicast():
    n = 1000
    spec = f"udp_multicast:{random_port()}"
    receiver = subprocess.Popen([sys.executable, "-c", RECEIVER, spec, str(n)], stdout=subprocess.PIPE,
                                stderr=subprocess.PIPE, text=True)
    sender = hbus.open_bus(spec)
    profile = CanProfile.load("default")
    try:
        assert receiver.stdout.readline().strip() == "ready"
        start = time.perf_counter()
        for k in range(n):
            msg = profile.encode({"heading": (k * 0.001) % (2 * math.pi)}, source_address=0x21)[0]
            data = bytearray(msg.data)
            data[3:7] = (k << 8 | 0xFF).to_bytes(4, "little")  # frame counter in place of deviation/variation
            msg.data = data
            due = start + k * 1e-3
            while (now := time.perf_counter()) < due:
                time.sleep(min(due - now, 5e-4))
            sender.send(msg)
        elapsed = time.perf_counter() - start
        out, err = receiver.communicate(timeout=15)
    finally:
        sender.shutdown()
        if receiver.poll() is None:
            receiver.kill()
            receiver.wait()
    assert receiver.returncode == 0, err
    result = json.loads(out.strip().splitlines()[-1])
    seqs = result["seqs"]
    print(f"udp_multicast: {len(seqs)}/{n} frames arrived, sent in {elapsed:.3f} s")
    assert len(seqs) >= 0.999 * n
    assert seqs == sorted(seqs) and len(set(seqs)) == len(seqs)  # in order, no duplicates
    for k, heading in zip(seqs, result["headings"]):
        assert heading == pytest.approx(k * 0.001, abs=0.5e-4)


# ------------------------------------------------------------------------------------ candump
CANDUMP_PLAIN = re.compile(r"^\(\d+\.\d{6}\) \w+ ([0-9A-F]{3}|[0-9A-F]{8})#[0-9A-F]*$")


def sample_frames():
    profile = CanProfile.load("default")
    frames = profile.encode({"rudder_order": math.radians(10), "rudder_position": math.radians(-5),
                             "heading": 1.0, "heading_to_steer": 0.5}, source_address=0x10)
    frames.append(can.Message(arbitration_id=0x123, is_extended_id=False, data=b"\x01\x02"))
    return frames


@pytest.mark.parametrize("plain", [False, True])
def test_candump_round_trip(tmp_path, plain):
    frames = sample_frames()
    path = tmp_path / "bus.log"
    with logs.CandumpWriter(path, plain=plain, channel="vcan0") as w:
        for i, f in enumerate(frames):
            w.write(f, timestamp=100.0 + 0.01 * i)
    lines = path.read_text().splitlines()
    assert len(lines) == len(frames)
    assert lines[0] == "(100.000000) vcan0 09F10D10#00F9D10697FCFFFF" + ("" if plain else " R")
    if plain:
        assert all(CANDUMP_PLAIN.match(line) for line in lines), lines
    back = logs.read_candump(path)
    assert [(m.arbitration_id, m.is_extended_id, bytes(m.data)) for m in back] == \
           [(m.arbitration_id, m.is_extended_id, bytes(m.data)) for m in frames]
    assert back[1].timestamp == pytest.approx(100.01)


def test_candump_frames_decode_back_through_the_profile(tmp_path):
    path = tmp_path / "bus.log"
    with logs.CandumpWriter(path, plain=True) as w:
        for f in sample_frames():
            w.write(f, timestamp=1.0)
    profile = CanProfile.load("default")
    decoded = [v for v in (profile.decode(m) for m in logs.read_candump(path)) if v]
    assert decoded[0] == pytest.approx({"rudder_order": 0.1745, "rudder_position": -0.0873})
    assert decoded[1] == pytest.approx({"heading": 1.0})
    assert decoded[2]["heading_to_steer"] == pytest.approx(0.5)


# ------------------------------------------------------------------------------------ tlog
def test_tlog_read_by_pymavlink_and_mavlogdump(tmp_path):
    codec = mv.MavlinkCodec(1, PLANT_COMPONENT)
    path = tmp_path / "run.tlog"
    with logs.TlogWriter(path) as w:
        for k in range(5):
            msg = mv.hil_gps(mv.GpsFix(0.2 * k, 10.0, -20.0 + 1e-4 * k, 3.0, 1.0))
            w.write(codec.pack(msg), time_usec=1_700_000_000_000_000 + 200_000 * k)
        rpm = mv.raw_rpm(mv.ShaftSpeed(77.5))
        codec.pack(rpm)
        w.write(rpm, time_usec=1_700_000_001_000_000)  # a packed message object works as well
    assert path.stat().st_size > 0
    back = list(logs.read_tlog(path))
    assert [m.get_type() for _, m in back] == ["HIL_GPS"] * 5 + ["RAW_RPM"]
    assert back[0][0] == pytest.approx(1_700_000_000.0)
    assert mv.parse_hil_gps(back[3][1]).lon_deg == pytest.approx(-20.0 + 3e-4, abs=1e-7)
    tool = Path(sys.executable).parent / "mavlogdump.py"
    if not tool.exists():
        pytest.skip("mavlogdump.py not installed")
    run = subprocess.run([sys.executable, str(tool), "--types", "HIL_GPS,RAW_RPM", str(path)],
                         capture_output=True, text=True, timeout=30)
    assert run.returncode == 0, run.stderr
    out = run.stdout.splitlines()
    assert sum("HIL_GPS" in line for line in out) == 5
    assert any("RAW_RPM" in line and "77.5" in line for line in out)
    assert "-199997000" in out[3]  # lon of the 4th fix in 1e-7 deg, as mavlogdump prints raw fields


def test_tlog_refuses_unpacked_message(tmp_path):
    with logs.TlogWriter(tmp_path / "x.tlog") as w:
        with pytest.raises(ValueError, match="never packed"):
            w.write(mv.raw_rpm(mv.ShaftSpeed(1.0)))


def test_read_candump_names_file_and_line_of_a_bad_line(tmp_path):
    path = tmp_path / "bad.log"
    path.write_text("(1.000000) can0 09F10D10#00F9D10697FCFFFF\n(1.1) can0 09F10D10#00F9Z1\n")
    with pytest.raises(UserError, match=r"bad\.log:2"):
        logs.read_candump(path)
    path.write_text("(1.000000) can0 123#R\n(1.000000) can0 123#0102 T\n\n")
    assert [m.is_remote_frame for m in logs.read_candump(path)] == [True, False]
