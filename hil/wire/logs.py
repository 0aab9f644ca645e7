"""Wire logs: CAN in candump format (.log) and MAVLink in pymavlink's telemetry-log format (.tlog).

CAN: `CandumpWriter(path)` writes through python-can's `CanutilsLogWriter` (``candump -L`` lines,
``(1702000000.123456) vcan0 09F10D10#00F9D10697FCFFFF R``). python-can appends a direction flag
(`` R``/`` T``) that can-utils' own ``canplayer``/``log2asc`` reject; `plain=True` writes the same lines
without it. `read_candump(path)` reads either form (python-can's `CanutilsLogReader`).

MAVLink: `TlogWriter(path)` writes what pymavlink's tools (``mavlogdump.py``, MAVExplorer) read: per
message an 8-byte big-endian timestamp in microseconds followed by the raw MAVLink packet.
`read_tlog(path)` reads it back through ``mavutil.mavlink_connection(path)``.
"""

from __future__ import annotations

import io
import re
import struct
import time
from pathlib import Path
from typing import Iterator

import can

from hil.wire.codecs import mavlink as mavcodec
from hil.wire.codecs.mavlink import mavutil
from hil.wire.errors import UserError


class _StripDirection(io.TextIOBase):
    """Text sink that drops python-can's trailing direction flag from each candump line."""

    def __init__(self, target):
        self._target = target

    def write(self, s: str) -> int:
        if s.endswith(" R\n") or s.endswith(" T\n"):
            s = s[:-3] + "\n"
        return self._target.write(s)

    def flush(self) -> None:
        self._target.flush()

    def close(self) -> None:
        if not self.closed:
            super().close()  # flushes the target first
            self._target.close()


class CandumpWriter:
    """candump-format CAN log. `write(msg, timestamp=None)` logs one frame (timestamp in s, default
    the message's own); `plain=True` omits the direction flag; `append=True` adds to an existing log
    (a restarted plant's). Use as a context manager or `close()`."""

    def __init__(self, path: str | Path, plain: bool = False, channel: str = "can0", append: bool = False):
        self.path = Path(path)
        self.plain = plain
        self._file = open(self.path, "a" if append else "w", encoding="ascii", newline="\n")
        target = _StripDirection(self._file) if plain else self._file
        self._writer = can.CanutilsLogWriter(target, channel=channel)
        self.count = 0

    def write(self, msg: can.Message, timestamp: float | None = None) -> None:
        """Log `msg` as it is; with `timestamp`, stamped with it instead of its own stamp (the frame
        itself is left as it was)."""
        if timestamp is not None and timestamp != msg.timestamp:
            # the frame as it went on the wire, only the stamp changed for the line: no new Message
            own = msg.timestamp
            msg.timestamp = timestamp
            try:
                self._writer.on_message_received(msg)
            finally:
                msg.timestamp = own
        else:
            self._writer.on_message_received(msg)
        self.count += 1

    def __call__(self, msg: can.Message) -> None:  # usable as a python-can Listener callback
        self.write(msg)

    def flush(self) -> None:
        self._file.flush()

    def close(self) -> None:
        if not self._file.closed:
            self._writer.stop()
            if not self._file.closed:
                self._file.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


# "(seconds) channel ID#DATA" with an optional " R"/" T" flag; ID 3 (11-bit) or 8 (29-bit) hex digits;
# DATA hex pairs, "R[dlc]" for a remote frame or "#<flags><hex>" for CAN FD
_CANDUMP_LINE = re.compile(
    r"^\(\d+(\.\d+)?\) \S+ ([0-9A-Fa-f]{3}|[0-9A-Fa-f]{8})#(##?[0-9A-Fa-f]([0-9A-Fa-f]{2})*|R\d*|([0-9A-Fa-f]{2})*)( [RTrt])?$")


def read_candump(path: str | Path) -> list[can.Message]:
    """All frames of a candump log (with or without direction flags), read by python-can.

    Raises hil.wire.errors.UserError naming the file and line for a line that is not candump format."""
    path = Path(path)
    try:
        lines = path.read_text(encoding="ascii").splitlines()
    except (OSError, UnicodeDecodeError) as exc:
        raise UserError(f"{path}: cannot read as a candump log ({exc})") from exc
    for number, line in enumerate(lines, 1):
        if line.strip() and not _CANDUMP_LINE.match(line.strip()):
            raise UserError(f"{path}:{number}: not a candump line: {line[:60]!r}; expected "
                            "'(seconds) channel ID#HEXDATA' with an optional R/T flag")
    return list(can.CanutilsLogReader(str(path)))


_STAMP = struct.Struct(">Q")  # a tlog entry's time stamp, microseconds


class TlogWriter:
    """MAVLink telemetry log. `write(msg_or_packet, time_usec=None)`: a pymavlink message that was
    sent or received (it carries its packed bytes) or raw packet bytes; the timestamp defaults to the
    wall clock (what mavlogdump prints); lockstep runs pass the simulated time. `append=True` adds to
    an existing log (a restarted plant's)."""

    def __init__(self, path: str | Path, append: bool = False):
        self.path = Path(path)
        self._file = open(self.path, "ab" if append else "wb")
        self.count = 0

    def write(self, msg_or_packet, time_usec: int | None = None) -> None:
        if isinstance(msg_or_packet, (bytes, bytearray, memoryview)):
            packet = msg_or_packet
        else:
            packet = msg_or_packet.get_msgbuf()  # the bytes it was sent or received as: never packed again
            if not packet:
                raise mavcodec.CodecError(
                    f"tlog: {msg_or_packet.get_type()} was never packed; pack it with a MavlinkCodec "
                    "or send it first")
        if time_usec is None:
            time_usec = int(time.time() * 1e6)
        self._file.write(_STAMP.pack(int(time_usec)))
        self._file.write(packet)
        self.count += 1

    def flush(self) -> None:
        self._file.flush()

    def close(self) -> None:
        if not self._file.closed:
            self._file.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def read_tlog(path: str | Path, dialect: str = mavcodec.DIALECT) -> Iterator[tuple[float, object]]:
    """(timestamp in s, message) for each message of a tlog, read by pymavlink."""
    conn = mavutil.mavlink_connection(str(path), dialect=dialect)
    try:
        while True:
            msg = conn.recv_match()
            if msg is None:
                break
            if msg.get_type() == "BAD_DATA":
                continue
            yield msg._timestamp, msg
    finally:
        conn.close()
