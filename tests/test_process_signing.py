"""MAVLink 2 signing on a two-process run started by the real CLI (`hil run --gcs URL --signing-key
FILE`, accelerated): the test plays the ground station with pymavlink, signing with the passphrase's
SHA-256 as MAVProxy does. An unsigned PARAM_SET, one signed with another key and a replayed signed
COMMAND_LONG have no effect and are counted by reason in the autopilot's stats; correctly signed
ones work; the telemetry comes signed, and the HIL link is signed both ways with nothing refused on
it. One run is shared by all the assertions."""

import hashlib
import json
import signal
import subprocess
import sys
import time

import pytest
from hil.wire.codecs.mavlink import mavutil  # MAVLink 2 (signing needs it) before pymavlink picks a dialect

from hil.wire.logs import read_tlog

from test_process_failures import free_udp4_port
from test_process_wire import write_scenario

pytestmark = pytest.mark.slow

PASSPHRASE = "correct-horse-battery-staple"
L = mavutil.mavlink
MANUAL, AUTO = 0, 10  # custom modes: STANDBY, TRACK


TEXTS: list[str] = []  # every STATUSTEXT the ground station got, whatever it waited for


def recv(gcs, mtype, timeout=5.0, cond=lambda m: True):
    """The next `mtype` for which `cond` holds within `timeout` s, else None."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        m = gcs.recv_match(blocking=True, timeout=0.1)
        if m is None:
            continue
        if m.get_type() == "STATUSTEXT":
            TEXTS.append(m.text)
        if m.get_type() == mtype and cond(m):
            return m
    return None


def smc_k0(gcs):
    gcs.mav.param_request_read_send(1, 1, b"SMC_K0", -1)
    m = recv(gcs, "PARAM_VALUE", cond=lambda m: m.param_id == "SMC_K0")
    assert m is not None, "no PARAM_VALUE for a signed PARAM_REQUEST_READ"
    return m.param_value


@pytest.fixture(scope="module")
def signed_run(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("signing")
    key_file = tmp / "signing.key"
    key_file.write_text(PASSPHRASE + "\n")
    key_file.chmod(0o600)
    key = hashlib.sha256(PASSPHRASE.encode()).digest()
    path = write_scenario(tmp, duration=24.0)
    port = free_udp4_port()
    gcs = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=255, source_component=190)
    gcs.setup_signing(key, sign_outgoing=True)  # no unsigned message passes to the test either
    proc = subprocess.Popen([sys.executable, "-m", "hil.cli", "run", str(path), "--mode", "accelerated", "--speed", "4",
                             "--gcs", f"udpout:127.0.0.1:{port}", "--signing-key", str(key_file),
                             "--out", str(tmp / "run"), "--json"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    seen = {}
    try:
        seen["heartbeat"] = recv(gcs, "HEARTBEAT", timeout=60)
        assert seen["heartbeat"] is not None, "no signed HEARTBEAT from the autopilot"
        started = time.monotonic()
        seen["k0"] = smc_k0(gcs)
        # an unsigned PARAM_SET, then one signed with another key: no answer, no change
        gcs.mav.signing.sign_outgoing = False
        gcs.mav.param_set_send(1, 1, b"SMC_K0", 0.0125, L.MAV_PARAM_TYPE_REAL32)
        gcs.mav.signing.sign_outgoing = True
        gcs.mav.signing.secret_key = hashlib.sha256(b"another passphrase").digest()
        gcs.mav.param_set_send(1, 1, b"SMC_K0", 0.0125, L.MAV_PARAM_TYPE_REAL32)
        gcs.mav.signing.secret_key = key
        seen["answer_to_bad_sets"] = recv(gcs, "PARAM_VALUE", timeout=1.0, cond=lambda m: m.param_id == "SMC_K0")
        seen["k0_after_bad_sets"] = smc_k0(gcs)
        # a signed standby, then TRACK again, then the standby's bytes replayed: refused, TRACK stays
        standby = gcs.mav.command_long_encode(1, 1, L.MAV_CMD_DO_SET_MODE, 0,
                                              L.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, MANUAL, 0, 0, 0, 0, 0)
        gcs.mav.send(standby)
        seen["standby_ack"] = recv(gcs, "COMMAND_ACK", cond=lambda m: m.command == L.MAV_CMD_DO_SET_MODE)
        seen["standby_beat"] = recv(gcs, "HEARTBEAT", cond=lambda m: m.custom_mode == MANUAL)
        gcs.mav.command_long_send(1, 1, L.MAV_CMD_DO_SET_MODE, 0, L.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, AUTO,
                                  0, 0, 0, 0, 0)
        seen["track_ack"] = recv(gcs, "COMMAND_ACK", cond=lambda m: m.command == L.MAV_CMD_DO_SET_MODE)
        seen["track_beat"] = recv(gcs, "HEARTBEAT", cond=lambda m: m.custom_mode == AUTO)
        gcs.write(bytes(standby.get_msgbuf()))
        seen["replay_ack"] = recv(gcs, "COMMAND_ACK", timeout=1.5, cond=lambda m: m.command == L.MAV_CMD_DO_SET_MODE)
        seen["beats_after_replay"] = [recv(gcs, "HEARTBEAT", timeout=3.0) for _ in range(2)]
        # correctly signed: it works
        gcs.mav.param_set_send(1, 1, b"SMC_K0", 0.0125, L.MAV_PARAM_TYPE_REAL32)
        seen["good_set"] = recv(gcs, "PARAM_VALUE", cond=lambda m: m.param_id == "SMC_K0")
        seen["exchange_s"] = time.monotonic() - started
        seen["texts"] = list(TEXTS)
        out, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:  # SIGINT: the bench stops both programs (a SIGKILL would orphan them)
            proc.send_signal(signal.SIGINT)
            try:
                proc.communicate(timeout=30)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.communicate()
        gcs.close()
    assert proc.returncode == 0, err
    run = tmp / "run"
    return {"seen": seen, "metrics": json.loads(out), "run": run,
            "autopilot": json.loads((run / "autopilot_stats.json").read_text()),
            "plant": json.loads((run / "plant_stats.json").read_text())}


def test_unsigned_wrongly_signed_and_replayed_messages_have_no_effect_and_are_counted(signed_run):
    seen, stats = signed_run["seen"], signed_run["autopilot"]
    assert seen["answer_to_bad_sets"] is None                          # never reached the parameters
    assert seen["k0_after_bad_sets"] == pytest.approx(seen["k0"])
    assert seen["standby_ack"].result == L.MAV_RESULT_ACCEPTED and seen["standby_beat"] is not None
    assert seen["track_ack"].result == L.MAV_RESULT_ACCEPTED and seen["track_beat"] is not None
    assert seen["replay_ack"] is None                                  # the replayed standby: no answer
    assert all(m is not None and m.custom_mode == AUTO for m in seen["beats_after_replay"])  # still TRACK
    assert stats["signing"] is True
    assert (stats["signing_refused_unsigned"], stats["signing_refused_wrong_key"],
            stats["signing_refused_replayed"]) == (1, 1, 1)
    assert stats["signing_refused"] == 3                               # nothing refused on the HIL link
    assert any(text.startswith("Signing: ") for text in seen["texts"])  # the operator is told


def test_a_correctly_signed_message_works_and_telemetry_is_signed(signed_run):
    seen = signed_run["seen"]
    assert seen["heartbeat"].get_signed() and seen["heartbeat"].type == L.MAV_TYPE_SURFACE_BOAT
    assert seen["good_set"].param_value == pytest.approx(0.0125) and seen["good_set"].get_signed()
    assert signed_run["metrics"]["duration_s"] == pytest.approx(24.0, abs=0.2)  # the run went on to its end


def test_the_hil_link_is_signed_both_ways(signed_run):
    plant = signed_run["plant"]
    assert plant.get("signing_refused", 0) == 0 and plant["ticks"] > 200
    # the plant's tlog holds what it sent and received, signature flag in the incompat flags byte
    signed = {}
    for _t, m in read_tlog(signed_run["run"] / "mavlink.tlog"):
        signed.setdefault(m.get_srcComponent(), set()).add(bool(m.get_msgbuf()[2] & L.MAVLINK_IFLAG_SIGNED))
    assert signed == {1: {True}, 220: {True}}   # the autopilot (component 1) and the plant (220)
