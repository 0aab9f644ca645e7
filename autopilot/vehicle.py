"""The autopilot as the MAVLink vehicle a ground station expects, pure: the mode numbers, and the
answer to each command a ground station sends (`handle_command`: a COMMAND_LONG or COMMAND_INT ->
the MAV_RESULT of its COMMAND_ACK, acting on `autopilot.core.Autopilot`). No sockets: the process
shell (`autopilot.service`) passes the messages in and sends what comes back.

Modes: HEARTBEAT says MAV_TYPE_SURFACE_BOAT with MAV_MODE_FLAG_CUSTOM_MODE_ENABLED and, in
custom_mode, the number pymavlink and MAVProxy map for a surface boat
(`mavutil.mode_mapping_byname(MAV_TYPE_SURFACE_BOAT)`, ArduPilot Rover's numbers):

    STANDBY  MANUAL    0   the helm steers
    HEADING  STEERING  3   a heading held (Rover's mode where the pilot sets the course to steer)
    TRACK    AUTO     10   the route (mission)
    NAV      GUIDED   15   the chart plotter's leg

MAVProxy's `mode AUTO` sends SET_MODE (or MAV_CMD_DO_SET_MODE) with custom_mode 10; both are taken.
The armed flag (MAV_MODE_FLAG_SAFETY_ARMED) shows engaged: arm = engage (standby -> HEADING on the
present heading), disarm = standby. Any other custom mode is refused (MAV_RESULT_DENIED) with a
STATUSTEXT.

Alerts: MAV_CMD_USER_1 (31010) with param1 the alert's number acknowledges it (0: every alert
waiting for one), answered ACCEPTED, or DENIED when nothing waited (MAVLink's common set has no
acknowledge command; MAVProxy: `long USER_1 <number>`). The numbers are in each STATUSTEXT's stderr
line and docs/faults.md.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from hil.wire.codecs.mavlink import mavlink2

from autopilot.modes import HEADING, NAV, STANDBY, TRACK

CUSTOM_MODE = {STANDBY: 0, HEADING: 3, TRACK: 10, NAV: 15}  # MANUAL, STEERING, AUTO, GUIDED
MODE_OF_CUSTOM = {number: mode for mode, number in CUSTOM_MODE.items()}


def custom_mode_of(mode: str) -> int:
    return CUSTOM_MODE[mode]


def mode_of_custom(custom_mode) -> str | None:
    """The mode a custom_mode number names, or None (not one of ours, or not a whole number)."""
    try:
        number = float(custom_mode)
    except (TypeError, ValueError):
        return None
    if not math.isfinite(number) or number != int(number):
        return None
    return MODE_OF_CUSTOM.get(int(number))


ACCEPTED = mavlink2.MAV_RESULT_ACCEPTED
DENIED = mavlink2.MAV_RESULT_DENIED
UNSUPPORTED = mavlink2.MAV_RESULT_UNSUPPORTED
FAILED = mavlink2.MAV_RESULT_FAILED


def result_of(event) -> int:
    """MAV_RESULT of a request the mode machine answered."""
    return ACCEPTED if event.accepted else DENIED


# ------------------------------------------------------------------------------------------ commands
@dataclass
class CommandOutcome:
    """What a command asks of the shell besides its COMMAND_ACK."""

    result: int
    request_message: int | None = None         # MAV_CMD_REQUEST_MESSAGE: send this message id once
    interval: tuple[int, float | None] | None = None  # SET_MESSAGE_INTERVAL: (msg id, seconds; None = off)
    text: str | None = None                    # a STATUSTEXT for a refusal the machine did not say


def _finite(*values) -> bool:
    return all(isinstance(v, (int, float)) and math.isfinite(v) for v in values)


def set_mode_from(ap, base_mode, custom_mode, t: float):
    """SET_MODE / DO_SET_MODE: the mode a custom_mode number names (module doc)."""
    if not _finite(base_mode, custom_mode) or not int(base_mode) & mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
        return CommandOutcome(DENIED, text="Mode refused: custom mode expected")
    mode = mode_of_custom(custom_mode)
    if mode is None:
        return CommandOutcome(DENIED, text=f"Mode {custom_mode:g} not supported"[:50])
    return CommandOutcome(result_of(ap.set_mode(mode, t)))


# MAVLink's common set and ArduPilot have no command to acknowledge an alert: the vehicle takes the
# first user-defined command, param1 the alert's number (`autopilot.alarms.alert_number`, as
# NMEA 2000 126983 carries it; 0 = every alert waiting for an acknowledgement)
ACKNOWLEDGE_ALERT = mavlink2.MAV_CMD_USER_1


def acknowledge_from(ap, number, t: float) -> CommandOutcome:
    """MAV_CMD_USER_1 (ACKNOWLEDGE_ALERT): acknowledge alert `number` (0: all); DENIED when nothing
    waited for it or the number is none of ours."""
    from autopilot.alarms import alert_of_number

    if not _finite(number) or number != int(number) or not 0 <= number <= 0xFFFF:
        return CommandOutcome(DENIED, text="Acknowledge refused: bad alert number")
    alert_id = None if number == 0 else alert_of_number(int(number))
    if number != 0 and alert_id is None:
        return CommandOutcome(DENIED, text=f"Acknowledge refused: no alert {int(number)}"[:50])
    if not ap.acknowledge(alert_id, t):
        return CommandOutcome(DENIED, text="Nothing to acknowledge")
    return CommandOutcome(ACCEPTED)


def handle_command(ap, msg, t: float) -> CommandOutcome:
    """A COMMAND_LONG or COMMAND_INT on `ap` (an `autopilot.core.Autopilot`) at time `t`:

    DO_SET_MODE (param1 base mode with CUSTOM_MODE_ENABLED, param2 custom mode), MISSION_START (TRACK),
    COMPONENT_ARM_DISARM (param1 1 engage, 0 standby), DO_CHANGE_SPEED (param2 m/s), CONDITION_YAW
    (HEADING's set heading: param1 deg, param4 0 absolute / 1 relative with param3 -1 port, +1
    starboard), REQUEST_MESSAGE (param1 id), SET_MESSAGE_INTERVAL (param1 id, param2 us: -1 off, 0
    default), USER_1 (acknowledge alert param1, 0 all: `acknowledge_from`). Anything else:
    MAV_RESULT_UNSUPPORTED. NaN or out-of-range parameters: DENIED."""
    cmd = int(msg.command)
    p = [getattr(msg, f"param{i}", 0.0) for i in range(1, 5)]
    if cmd == mavlink2.MAV_CMD_DO_SET_MODE:
        return set_mode_from(ap, p[0], p[1], t)
    if cmd == mavlink2.MAV_CMD_MISSION_START:
        return CommandOutcome(result_of(ap.set_mode(TRACK, t)))
    if cmd == mavlink2.MAV_CMD_COMPONENT_ARM_DISARM:
        if not _finite(p[0]) or p[0] not in (0.0, 1.0):
            return CommandOutcome(DENIED, text="Arm refused: param1 must be 0 or 1")
        return CommandOutcome(result_of(ap.engage(t) if p[0] == 1.0 else ap.standby(t)))
    if cmd == mavlink2.MAV_CMD_DO_CHANGE_SPEED:
        return CommandOutcome(result_of(ap.set_speed(p[1], t)))
    if cmd == mavlink2.MAV_CMD_CONDITION_YAW:
        angle, direction, relative = p[0], p[2], p[3]
        if not _finite(angle, direction, relative) or not 0.0 <= angle <= 360.0 or relative not in (0.0, 1.0):
            return CommandOutcome(DENIED, text="Heading refused: bad parameters")
        if relative == 1.0:
            base = ap.modes.set_heading_rad
            if base is None:
                return CommandOutcome(DENIED, text="Heading refused: not in heading mode")
            target = base + math.radians(angle) * (-1.0 if direction < 0 else 1.0)
        else:
            target = math.radians(angle)
        return CommandOutcome(result_of(ap.set_heading(target, t)))
    if cmd == ACKNOWLEDGE_ALERT:
        return acknowledge_from(ap, p[0], t)
    if cmd == mavlink2.MAV_CMD_REQUEST_MESSAGE:
        if not _finite(p[0]) or p[0] not in STREAM_DEFAULTS and p[0] not in ONCE_MESSAGES:
            return CommandOutcome(DENIED, text="Message not available"[:50])
        return CommandOutcome(ACCEPTED, request_message=int(p[0]))
    if cmd == mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL:
        if not _finite(p[0], p[1]) or p[0] not in STREAM_DEFAULTS or not (p[1] == -1 or 0 <= p[1] <= 60e6):
            return CommandOutcome(DENIED, text="Interval refused"[:50])
        if p[1] == -1:
            return CommandOutcome(ACCEPTED, interval=(int(p[0]), None))
        seconds = STREAM_DEFAULTS[int(p[0])] if p[1] == 0 else max(p[1] * 1e-6, 0.1)
        return CommandOutcome(ACCEPTED, interval=(int(p[0]), seconds))
    return CommandOutcome(UNSUPPORTED)


# ------------------------------------------------------------------------------------------ streams
# The ground station's telemetry streams and their default intervals (seconds); MAV_CMD_SET_MESSAGE_INTERVAL
# changes them (at most 10 Hz: the control rate), -1 switches one off.
STREAM_DEFAULTS = {mavlink2.MAVLINK_MSG_ID_HEARTBEAT: 1.0, mavlink2.MAVLINK_MSG_ID_SYS_STATUS: 1.0,
                   mavlink2.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 1.0, mavlink2.MAVLINK_MSG_ID_ATTITUDE: 1.0,
                   mavlink2.MAVLINK_MSG_ID_VFR_HUD: 1.0, mavlink2.MAVLINK_MSG_ID_NAV_CONTROLLER_OUTPUT: 1.0,
                   mavlink2.MAVLINK_MSG_ID_MISSION_CURRENT: 1.0, mavlink2.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW: 1.0}
ONCE_MESSAGES = {mavlink2.MAVLINK_MSG_ID_AUTOPILOT_VERSION}


class Streams:
    """Which telemetry messages are due at time `t` (simulated seconds), by their intervals."""

    def __init__(self):
        self.interval: dict[int, float | None] = dict(STREAM_DEFAULTS)
        self.next_t: dict[int, float] = {}
        self.once: set[int] = set()

    def set(self, msg_id: int, seconds: float | None) -> None:
        self.interval[msg_id] = seconds
        self.next_t.pop(msg_id, None)

    def request(self, msg_id: int) -> None:
        self.once.add(msg_id)

    def due(self, t: float) -> list[int]:
        out = sorted(self.once)
        self.once.clear()
        for msg_id, seconds in self.interval.items():
            if seconds is None or msg_id in out:
                continue
            if t + 1e-9 >= self.next_t.get(msg_id, -math.inf):
                out.append(msg_id)
                self.next_t[msg_id] = t + seconds
        return out
