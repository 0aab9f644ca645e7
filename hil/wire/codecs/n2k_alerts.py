"""NMEA 2000 alerts as pure functions: 126983 Alert, 126985 Alert Text and 126984 Alert Response,
encoded and decoded by cantools from the messages ``Alert``, ``AlertText`` and ``AlertResponse`` of
``hil/wire/dbc/nmea2000_shiphil.dbc`` (field layouts after CANboat's, which decodes them the same),
framed as fast packets by `hil.wire.codecs.nmea2000`. No I/O; the autopilot process sends and
receives them (`autopilot.service`), the alert states are `autopilot.alarms`.

An alert is named on the bus by (alert system, sub-system, alert id, data source NAME, occurrence
number); a response acknowledges the alert whose fields it repeats. The alert text travels as
STRING_LAU (length, control 1 = ASCII, the characters): the DBC gives 126985 a fixed 71 bytes, the
text (at most 50 characters) from byte 19, an empty location text (length 2, ASCII) right after it,
and 0xFF filling the rest (CANboat reads the strings by their lengths and ignores the fill).
"""

from __future__ import annotations

from dataclasses import dataclass

import can

from hil.wire.codecs import CodecError
from hil.wire.codecs import nmea2000 as n2k

PGN_ALERT, PGN_ALERT_RESPONSE, PGN_ALERT_TEXT = 126983, 126984, 126985
ALERT_PGNS = (PGN_ALERT, PGN_ALERT_RESPONSE, PGN_ALERT_TEXT)
PRIORITY = 2
# CANboat's lookups
TYPE_EMERGENCY_ALARM, TYPE_ALARM, TYPE_WARNING, TYPE_CAUTION = 1, 2, 5, 8
CATEGORY_NAVIGATIONAL, CATEGORY_TECHNICAL = 0, 1
STATE_DISABLED, STATE_NORMAL, STATE_ACTIVE, STATE_SILENCED, STATE_ACKNOWLEDGED, STATE_AWAITING_ACK = range(6)
RESPONSE_ACKNOWLEDGE, RESPONSE_TEMPORARY_SILENCE = 0, 1
TEXT_CHARS = 50
_TEXT_AT = 19  # first text byte of 126985


@dataclass(frozen=True)
class N2kAlert:
    """One alert as 126983/126985 carry it (CANboat's field names, in snake case)."""

    alert_type: int
    alert_category: int
    alert_system: int
    alert_sub_system: int
    alert_id: int
    source_name: int          # the data source's 64-bit ISO NAME
    occurrence: int           # 0..255, one more each time the alert is raised again
    alert_state: int = STATE_ACTIVE
    acknowledged: bool = False
    escalated: bool = False
    priority: int = 0
    threshold_status: int = 1
    text: str = ""
    source_instance: int = 0


@dataclass(frozen=True)
class N2kAlertResponse:
    """126984: the alert it names and the command (0 acknowledge, 1 temporary silence)."""

    alert_type: int
    alert_category: int
    alert_system: int
    alert_sub_system: int
    alert_id: int
    source_name: int
    occurrence: int
    acknowledge_source_name: int
    command: int = RESPONSE_ACKNOWLEDGE
    source_instance: int = 0


def _message(name):
    return n2k._network_db().get_message_by_name(name)


def _header(a) -> dict:
    return {"AlertType": a.alert_type, "AlertCategory": a.alert_category, "AlertSystem": a.alert_system,
            "AlertSubSystem": a.alert_sub_system, "AlertId": a.alert_id, "DataSourceName": a.source_name,
            "DataSourceInstance": a.source_instance, "DataSourceIndexSource": 0, "AlertOccurrenceNumber": a.occurrence}


def _frames(pgn: int, payload: bytes, source: int, sequence: int) -> list[can.Message]:
    arbitration = n2k.compose_id(pgn, source, PRIORITY)
    return [can.Message(arbitration_id=arbitration, is_extended_id=True, data=chunk)
            for chunk in n2k.fast_packet_frames(payload, sequence & 0x7)]


def alert_payload(a: N2kAlert) -> bytes:
    """The 28 bytes of 126983 (CodecError for a field out of its range)."""
    try:
        return _message("Alert").encode({
            **_header(a), "TemporarySilenceStatus": 0, "AcknowledgeStatus": int(a.acknowledged),
            "EscalationStatus": int(a.escalated), "TemporarySilenceSupport": 0, "AcknowledgeSupport": 1,
            "EscalationSupport": 1, "Reserved1": 3, "AcknowledgeSourceName": 0, "TriggerCondition": 1,
            "ThresholdStatus": a.threshold_status, "AlertPriority": a.priority, "AlertState": a.alert_state},
            scaling=False, strict=True)
    except Exception as exc:
        raise CodecError(f"126983: {exc}") from None


def alert_text_payload(a: N2kAlert) -> bytes:
    """The 71 bytes of 126985: the text (ASCII, at most 50 characters), an empty location, 0xFF fill."""
    text = a.text.encode("ascii", "replace")[:TEXT_CHARS]
    try:
        data = bytearray(_message("AlertText").encode({
            **_header(a), "LanguageId": 0, "TextLength": len(text) + 2, "TextControl": 1}, scaling=False, strict=True))
    except Exception as exc:
        raise CodecError(f"126985: {exc}") from None
    data[_TEXT_AT:] = (text + b"\x02\x01").ljust(len(data) - _TEXT_AT, b"\xff")
    return bytes(data)


def alert_response_payload(r: N2kAlertResponse) -> bytes:
    try:
        return _message("AlertResponse").encode({**_header(r), "AcknowledgeSourceName": r.acknowledge_source_name,
                                                 "ResponseCommand": r.command, "Reserved1": 63},
                                                scaling=False, strict=True)
    except Exception as exc:
        raise CodecError(f"126984: {exc}") from None


def alert_frames(a: N2kAlert, source: int, sequence: int = 0) -> list[can.Message]:
    """126983 then 126985 for one alert, as fast-packet frames from `source` (`sequence` 0..7 for both)."""
    return (_frames(PGN_ALERT, alert_payload(a), source, sequence)
            + _frames(PGN_ALERT_TEXT, alert_text_payload(a), source, sequence))


def alert_response_frames(r: N2kAlertResponse, source: int, sequence: int = 0) -> list[can.Message]:
    return _frames(PGN_ALERT_RESPONSE, alert_response_payload(r), source, sequence)


def _decode(name: str, payload: bytes) -> dict | None:
    m = _message(name)
    if len(payload) != m.length:
        return None
    try:
        return m.decode(payload, decode_choices=False, scaling=False)
    except Exception:
        return None


def parse_alert(payload: bytes) -> N2kAlert | None:
    """A reassembled 126983 payload (None when malformed)."""
    v = _decode("Alert", payload)
    if v is None:
        return None
    return N2kAlert(int(v["AlertType"]), int(v["AlertCategory"]), int(v["AlertSystem"]), int(v["AlertSubSystem"]),
                    int(v["AlertId"]), int(v["DataSourceName"]), int(v["AlertOccurrenceNumber"]),
                    alert_state=int(v["AlertState"]), acknowledged=bool(v["AcknowledgeStatus"]),
                    escalated=bool(v["EscalationStatus"]), priority=int(v["AlertPriority"]),
                    threshold_status=int(v["ThresholdStatus"]), source_instance=int(v["DataSourceInstance"]))


def parse_alert_text(payload: bytes) -> tuple[int, int, str] | None:
    """(alert id, occurrence, text) of a reassembled 126985 payload (None when malformed)."""
    v = _decode("AlertText", payload)
    if v is None or int(v["TextControl"]) != 1 or not 2 <= int(v["TextLength"]) <= TEXT_CHARS + 2:
        return None
    raw = payload[_TEXT_AT:_TEXT_AT + int(v["TextLength"]) - 2]
    return int(v["AlertId"]), int(v["AlertOccurrenceNumber"]), raw.decode("ascii", "replace")


def parse_alert_response(payload: bytes) -> N2kAlertResponse | None:
    """A reassembled 126984 payload (None when malformed)."""
    v = _decode("AlertResponse", payload)
    if v is None:
        return None
    return N2kAlertResponse(int(v["AlertType"]), int(v["AlertCategory"]), int(v["AlertSystem"]),
                            int(v["AlertSubSystem"]), int(v["AlertId"]), int(v["DataSourceName"]),
                            int(v["AlertOccurrenceNumber"]), int(v["AcknowledgeSourceName"]),
                            command=int(v["ResponseCommand"]), source_instance=int(v["DataSourceInstance"]))
