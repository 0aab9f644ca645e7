"""The autopilot's NMEA 0183 socket to a chart plotter (``--nmea0183 URL``), the shell around the pure
`autopilot.plotter`: it reads lines and writes sentences, nothing else, and never blocks.

- ``udpin:HOST:PORT`` (default port 10110): a UDP socket bound to HOST:PORT receives the plotter's UDP
  output, one or more sentences per datagram. Replies go to ``reply`` when given (the plotter's input
  port, ``--nmea0183-reply HOST:PORT``), else to the address the last datagram came from.
- ``tcp:HOST:PORT``: a TCP client to the plotter's TCP server (OpenCPN's "TCP" network connection);
  replies go back on the same connection. When the connection drops or cannot be made it is tried
  again every `retry_s` (wall seconds), counted ``nmea0183_connects`` / ``nmea0183_disconnects``.

`read()` returns the complete lines received since the last call (a partial line waits for its end;
a line longer than `MAX_LINE` characters is dropped, counted ``nmea0183_overlong``). `send(lines)`
is best effort: a plotter that is not there must not stop the steering (``nmea0183_not_sent``).
"""

from __future__ import annotations

import errno
import socket
import time
from collections import Counter

from hil.wire.errors import UserError

from autopilot.plotter import MAX_LINE, parse_plotter_url

_READ_BYTES = 4096
_MAX_DATAGRAMS = 50  # per read(): a flood waits for the next tick


def parse_reply_address(text: str) -> tuple:
    """``HOST:PORT`` of a plotter's NMEA 0183 input; UserError when malformed."""
    host, sep, port = str(text).rpartition(":")
    try:
        number = int(port)
    except ValueError:
        number = -1
    if not sep or not host or not 0 < number < 65536:
        raise UserError(f"--nmea0183-reply: expected HOST:PORT, got {text!r}")
    return host.strip("[]"), number


class PlotterLink:
    def __init__(self, url: str, reply: tuple | None = None, retry_s: float = 2.0, stats: Counter | None = None):
        try:
            self.url = parse_plotter_url(url)
        except ValueError as exc:
            raise UserError(f"--nmea0183: {exc}") from None
        self.reply = reply
        self.retry_s = retry_s
        self.stats = stats if stats is not None else Counter()
        self.sock: socket.socket | None = None
        self.peer = None  # udpin: where the last datagram came from
        self._buffer = b""
        self._next_try = 0.0
        self._connecting = False
        if self.url.kind == "udpin":
            family = socket.AF_INET6 if ":" in self.url.host else socket.AF_INET
            sock = socket.socket(family, socket.SOCK_DGRAM)
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            try:
                sock.bind((self.url.host, self.url.port))
            except OSError as exc:
                sock.close()
                raise UserError(f"--nmea0183 {url}: cannot listen on {self.url.host}:{self.url.port} ({exc})") from None
            sock.setblocking(False)
            self.sock = sock
        else:
            self._connect()

    # ------------------------------------------------------------------ tcp
    def _connect(self) -> None:
        now = time.monotonic()
        if now < self._next_try:
            return
        self._next_try = now + self.retry_s
        family = socket.AF_INET6 if ":" in self.url.host else socket.AF_INET
        sock = socket.socket(family, socket.SOCK_STREAM)
        sock.setblocking(False)
        code = sock.connect_ex((self.url.host, self.url.port))
        if code not in (0, errno.EINPROGRESS, errno.EWOULDBLOCK):
            sock.close()
            return
        self.sock, self._connecting, self._buffer = sock, True, b""

    def _drop(self) -> None:
        if self.sock is not None:
            self.sock.close()
        if not self._connecting:
            self.stats["nmea0183_disconnects"] += 1
        self.sock, self._connecting, self._buffer = None, False, b""

    def _tcp_ready(self) -> bool:
        if self.sock is None:
            self._connect()
        if self.sock is None:
            return False
        if self._connecting:
            code = self.sock.getsockopt(socket.SOL_SOCKET, socket.SO_ERROR)
            if code in (errno.EINPROGRESS, errno.EALREADY):
                return False
            try:
                self.sock.getpeername()
            except OSError:
                code = code or errno.ENOTCONN
            if code == errno.ENOTCONN and time.monotonic() < self._next_try:
                return False  # not yet: the connection is still being made
            if code:
                self._drop()  # refused, or not made within retry_s: tried again after retry_s
                return False
            self._connecting = False
            self.stats["nmea0183_connects"] += 1
        return True

    # ------------------------------------------------------------------ in and out
    def _lines(self, data: bytes) -> list[bytes]:
        self._buffer += data
        *lines, self._buffer = self._buffer.replace(b"\r", b"\n").split(b"\n")
        if len(self._buffer) > MAX_LINE:
            self.stats["nmea0183_overlong"] += 1
            self._buffer = b""
        return [line for line in lines if line]

    def read(self) -> list[bytes]:
        """The complete lines received since the last call (never blocks)."""
        out: list[bytes] = []
        if self.url.kind == "udpin":
            for _ in range(_MAX_DATAGRAMS):
                try:
                    data, self.peer = self.sock.recvfrom(_READ_BYTES)
                except (BlockingIOError, InterruptedError):
                    break
                except OSError:
                    self.stats["nmea0183_receive_errors"] += 1
                    break
                self._buffer = b""  # a datagram holds whole sentences: nothing carries over
                out += self._lines(data + b"\n")
            return out
        if not self._tcp_ready():
            return out
        for _ in range(_MAX_DATAGRAMS):
            try:
                data = self.sock.recv(_READ_BYTES)
            except (BlockingIOError, InterruptedError):
                break
            except OSError:
                self._drop()
                break
            if not data:  # the plotter closed the connection: try again later
                self._drop()
                break
            out += self._lines(data)
        return out

    def send(self, lines: list[str]) -> None:
        """Sentences to the plotter (module doc: where they go); best effort."""
        if not lines:
            return
        data = "".join(lines).encode("ascii", "replace")
        try:
            if self.url.kind == "udpin":
                target = self.reply or self.peer
                if target is None:
                    return  # nobody has spoken yet: nowhere to answer
                self.sock.sendto(data, target)
            elif self._tcp_ready():
                self.sock.send(data)
            else:
                return
            self.stats["nmea0183_sent"] += len(lines)
        except OSError:
            self.stats["nmea0183_not_sent"] += 1
            if self.url.kind == "tcp":
                self._drop()

    def close(self) -> None:
        if self.sock is not None:
            self.sock.close()
            self.sock = None
