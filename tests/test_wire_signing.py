"""MAVLink 2 signing on real loopback endpoints (`hil.wire.links`): the key file (a passphrase, the key
its SHA-256 as MAVProxy derives it; bad files refused with a clear error by every program), what may
come unsigned, each refusal classified (unsigned, another key, replayed), a forged timestamp that
cannot lock the genuine stream out, and the signing timestamp kept at the wall clock."""

import hashlib
from collections import Counter

import pytest

from hil.wire.codecs import mavlink as mv
from hil.wire.errors import UserError
from hil.wire.links import UNSIGNED_ALLOWED, open_mavlink, read_signing_key

from test_process_failures import free_udp4_port

L = mv.mavlink2


def test_the_key_is_the_passphrase_sha256_as_mavproxy_derives_it(tmp_path):
    from MAVProxy.modules.mavproxy_signing import SigningModule

    path = tmp_path / "key"
    path.write_text("  my-ship-passphrase \n")
    path.chmod(0o600)
    key = read_signing_key(path)
    assert key == SigningModule.passphrase_to_key(None, "my-ship-passphrase")   # MAVProxy's `signing key`
    assert key == hashlib.sha256(b"my-ship-passphrase").digest() and len(key) == 32


def test_bad_key_files_are_clear_errors_and_a_wide_one_warns(tmp_path, capsys):
    cases = {"missing": (None, "not found"), "empty": ("\n \n", "empty"), "two": ("a\nb\n", "more than one line"),
             "binary": (b"\xff\xfe\x00", "not UTF-8")}
    for name, (content, message) in cases.items():
        path = tmp_path / name
        if isinstance(content, bytes):
            path.write_bytes(content)
        elif content is not None:
            path.write_text(content)
        with pytest.raises(UserError, match=message):
            read_signing_key(path)
    with pytest.raises(UserError, match="a directory"):
        read_signing_key(tmp_path)
    wide = tmp_path / "wide"
    wide.write_text("passphrase\n")
    wide.chmod(0o644)
    assert read_signing_key(wide, "autopilot") == hashlib.sha256(b"passphrase").digest()
    err = capsys.readouterr().err
    assert "autopilot: warning:" in err and "mode 0644" in err and "chmod 600" in err


def test_each_program_refuses_a_bad_key_file_at_start_without_a_traceback(tmp_path, capsys):
    from autopilot.__main__ import main as autopilot_main
    from autopilot.config import autopilot_config_to_toml
    from hil.bench.closed_loop import autopilot_config_from_scenario
    from hil.cli import main as hil_main
    from hil.wire.scenario import load_scenario
    from plant_emulator.__main__ import main as plant_main

    from test_process_wire import write_scenario

    scenario_path = write_scenario(tmp_path)
    config = tmp_path / "autopilot.toml"
    config.write_text(autopilot_config_to_toml(autopilot_config_from_scenario(load_scenario(scenario_path))))
    empty = tmp_path / "empty.key"
    empty.write_text("")
    missing = tmp_path / "nowhere.key"
    runs = {"autopilot": lambda key: autopilot_main(["--config", str(config), "--signing-key", str(key)]),
            "plant-emulator": lambda key: plant_main([str(scenario_path), "--signing-key", str(key)]),
            "hil": lambda key: hil_main(["run", str(scenario_path), "--signing-key", str(key)])}
    for program, run in runs.items():
        for key, why in ((missing, "not found"), (empty, "empty")):
            assert run(key) == 2, program
            err = capsys.readouterr().err
            assert f"{program}" in err and "error:" in err and why in err and "Traceback" not in err, err
    assert hil_main(["run", str(scenario_path), "--in-process", "--signing-key", str(empty)]) == 2
    assert "two-process run" in capsys.readouterr().err


@pytest.fixture
def link():
    """A signing endpoint that lets HEARTBEAT/RADIO_STATUS/RADIO through unsigned and RAW_RPM until a
    signed message came, and three senders to it: the right key, another key, no key."""
    key = mv.passphrase_key("bench")
    port = free_udp4_port()
    rx = open_mavlink(f"udpin:127.0.0.1:{port}", 1, 1, signing_key=key, allow_unsigned=UNSIGNED_ALLOWED,
                      allow_unsigned_until_signed=(L.MAVLINK_MSG_ID_RAW_RPM,))
    senders = {"good": open_mavlink(f"udpout:127.0.0.1:{port}", 255, 190, signing_key=key),
               "other": open_mavlink(f"udpout:127.0.0.1:{port}", 255, 190,
                                     signing_key=mv.passphrase_key("not the bench")),
               "plain": open_mavlink(f"udpout:127.0.0.1:{port}", 255, 190)}
    stats = Counter()

    def received():
        got = []
        while (m := rx.conn.recv_match(blocking=True, timeout=0.3)) is not None:
            if not rx.refused(m, stats):
                got.append(m.get_type())
        return got

    yield senders, received, stats
    for endpoint in (rx, *senders.values()):
        endpoint.close()


def test_refusals_are_classified_and_only_the_allowed_messages_pass_unsigned(link):
    senders, received, stats = link
    good, other, plain = senders["good"], senders["other"], senders["plain"]
    plain.mav.heartbeat_send(L.MAV_TYPE_GCS, L.MAV_AUTOPILOT_INVALID, 0, 0, 0)
    plain.mav.radio_status_send(200, 190, 100, 10, 12, 0, 0)
    plain.send(mv.raw_rpm(mv.ShaftSpeed(40.0)))               # allowed until the link has seen a signature
    plain.mav.param_set_send(1, 1, b"SMC_K0", 0.01, L.MAV_PARAM_TYPE_REAL32)
    other.mav.param_set_send(1, 1, b"SMC_K0", 0.01, L.MAV_PARAM_TYPE_REAL32)
    command = good.mav.command_long_encode(1, 1, L.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
    good.send(command)
    assert received() == ["HEARTBEAT", "RADIO_STATUS", "RAW_RPM", "COMMAND_LONG"]
    good.conn.write(bytes(command.get_msgbuf()))               # the same signed bytes again
    plain.send(mv.raw_rpm(mv.ShaftSpeed(40.0)))               # now the peer is known to sign
    plain.mav.heartbeat_send(L.MAV_TYPE_GCS, L.MAV_AUTOPILOT_INVALID, 0, 0, 0)
    assert received() == ["HEARTBEAT"]
    assert stats == {"signing_refused": 4, "signing_refused_unsigned": 2, "signing_refused_wrong_key": 1,
                     "signing_refused_replayed": 1}


def test_a_forged_future_timestamp_does_not_lock_the_genuine_stream_out(link):
    senders, received, stats = link
    good, other = senders["good"], senders["other"]
    good.mav.param_request_list_send(1, 1)
    assert received() == ["PARAM_REQUEST_LIST"]
    # the forger uses the genuine stream's link id, system and component, a day ahead
    other.conn.mav.signing.link_id = good.conn.mav.signing.link_id
    other.conn.mav.signing.timestamp = good.conn.mav.signing.timestamp + 100_000 * 86_400
    other.mav.param_request_list_send(1, 1)
    good.mav.param_request_list_send(1, 1)
    assert received() == ["PARAM_REQUEST_LIST"]
    assert stats == {"signing_refused": 1, "signing_refused_wrong_key": 1}


def test_the_signing_timestamp_never_falls_behind_the_wall_clock():
    port = free_udp4_port()
    tx = open_mavlink(f"udpout:127.0.0.1:{port}", 1, 1, signing_key=mv.passphrase_key("bench"))
    try:
        tx.conn.mav.signing.timestamp = 0                      # as if it had fallen far behind
        before = mv.signing_timestamp_now()
        packed = tx.pack(mv.raw_rpm(mv.ShaftSpeed(1.0)))
        stamp = int.from_bytes(packed[-12:-6], "little")
        assert stamp >= before and stamp - before < 100_000 * 60   # within a minute of now
    finally:
        tx.close()
