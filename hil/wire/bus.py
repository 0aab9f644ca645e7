"""Bus factory: a python-can bus from a spec string, the only place the programs open a CAN bus.

Specs:
    socketcan:IFACE        SocketCAN interface (vcan0 on a bench, can0 on a ship); ``socketcan`` = vcan0
    udp_multicast[:PORT]   python-can's udp_multicast on the interface-local IPv6 group
                           ff11:7079:7468:6f6e:6465:6d6f:6d63:6173 (never leaves the host), port 43113
                           unless given: the default where SocketCAN is missing (macOS, containers, CI)
    virtual:NAME           python-can's in-process virtual bus (tests, one process)

Every bus returned behaves the same way for its owner: it never hands back the frames it sent itself
(python-can's udp_multicast loops them back; this module filters them), so a process sees only the
other devices on the bus. A bus that cannot exist here (SocketCAN without kernel support, a missing
interface) raises hil.wire.errors.WireSetupError at once, saying what to use instead.
"""

from __future__ import annotations

import collections
import os
import socket
import struct
import sys
import time

import can
from can.interfaces.udp_multicast import UdpMulticastBus
from can.interfaces.udp_multicast.utils import pack_message, unpack_message

from hil.wire.errors import WireSetupError

MULTICAST_GROUP = "ff11:7079:7468:6f6e:6465:6d6f:6d63:6173"  # interface-local scope: host only
DEFAULT_MULTICAST_PORT = 43113
DEFAULT_SOCKETCAN_INTERFACE = "vcan0"

_SPEC_HELP = "socketcan:IFACE (e.g. socketcan:vcan0), udp_multicast[:PORT] or virtual:NAME"


def socketcan_available(interface: str = DEFAULT_SOCKETCAN_INTERFACE) -> bool:
    """True when this kernel has SocketCAN and `interface` exists."""
    if not hasattr(socket, "AF_CAN"):
        return False
    if not os.path.exists(f"/sys/class/net/{interface}"):
        return False
    try:
        s = socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW)
    except OSError:
        return False
    s.close()
    return True


def default_bus_spec() -> str:
    """``socketcan:vcan0`` where that interface exists, else ``udp_multicast``."""
    return f"socketcan:{DEFAULT_SOCKETCAN_INTERFACE}" if socketcan_available() else "udp_multicast"


# Linux socket filter (classic BPF): drop a UDP datagram whose source port is K, accept any other.
# A UDP socket's filter sees the datagram from its UDP header on, so the source port is the half-word
# at offset 0.
_SO_ATTACH_FILTER = 26
_BPF_LD_H_ABS, _BPF_JEQ_K, _BPF_RET_K = 0x28, 0x15, 0x06


def _drop_source_port_filter(port: int) -> tuple[bytes, object]:
    """`struct sock_fprog` for SO_ATTACH_FILTER, and the buffer it points to (keep it alive until
    the setsockopt call returns; the kernel copies the program)."""
    import ctypes

    program = [(_BPF_LD_H_ABS, 0, 0, 0),         # A = UDP source port
               (_BPF_JEQ_K, 0, 1, port),          # A == port ? next : skip one
               (_BPF_RET_K, 0, 0, 0),             # drop
               (_BPF_RET_K, 0, 0, 0xFFFFFFFF)]    # accept the whole datagram
    code = ctypes.create_string_buffer(b"".join(struct.pack("HBBI", *insn) for insn in program))
    return struct.pack("HL", len(program), ctypes.addressof(code)), code


class EchoFreeUdpMulticastBus(UdpMulticastBus):
    """python-can's udp_multicast bus without the loop-back of its own frames.

    Multicast loop-back hands every datagram sent to the group to every member socket on the host, the
    sender's own included. Two ways to keep a process from seeing its own frames (`echo_filter` says
    which one is in use):

    - ``"kernel"`` (Linux): frames go out, packed by python-can, from a second socket with a port of
      its own, and a socket filter on the receiving socket drops datagrams from that port in the
      kernel, so the process is never woken for them (a lockstep tick sends 3-6 frames, and each echo
      cost a wake-up, a `recvmsg` and a look-up, about 15-20 us);
    - ``"userspace"`` (elsewhere, or where the filter cannot be attached, or with
      ``kernel_echo_filter=False``): python-can's own socket sends, we remember the packed bytes of
      what we sent (each stamped with a unique send time) and drop them when they come back;
      `own_frames_dropped` counts them.

    Frames from other python-can udp_multicast programs (sent from the group's port) arrive either way."""

    _MEMORY = 4096

    def __init__(self, *args, kernel_echo_filter: bool = True, **kwargs):
        super().__init__(*args, **kwargs)
        self._sent: collections.Counter = collections.Counter()
        self._sent_order: collections.deque = collections.deque()
        self._last_stamp = 0.0
        self.own_frames_dropped = 0
        self._tx: socket.socket | None = None
        self.echo_filter = "kernel" if kernel_echo_filter and self._attach_echo_filter() else "userspace"
        # a poll reads the socket at once where python-can stamps datagrams from the kernel (Linux)
        self._poll_direct = bool(getattr(self._multicast, "timestamp_nanosecond", False)
                                 and hasattr(getattr(self._multicast, "_socket", None), "recvmsg"))

    def _attach_echo_filter(self) -> bool:
        """Open the sending socket and filter its port out of the receiving one; False (nothing
        changed) where the system or python-can's internals do not allow it."""
        multicast = self._multicast
        rx = getattr(multicast, "_socket", None)
        destination = getattr(multicast, "_send_destination", None)
        if rx is None or destination is None or not sys.platform.startswith("linux"):
            return False
        tx = None
        try:
            tx = socket.socket(rx.family, socket.SOCK_DGRAM)
            hops = struct.pack("@I", multicast.hop_limit)
            if rx.family == socket.AF_INET6:
                tx.setsockopt(socket.IPPROTO_IPV6, socket.IPV6_MULTICAST_HOPS, hops)
                tx.bind(("::", 0))
            else:
                tx.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_TTL, hops)
                tx.bind(("", 0))
            fprog, _code = _drop_source_port_filter(tx.getsockname()[1])
            rx.setsockopt(socket.SOL_SOCKET, _SO_ATTACH_FILTER, fprog)
        except (OSError, AttributeError, ValueError):
            if tx is not None:
                tx.close()
            return False
        self._tx, self._tx_destination = tx, destination
        return True

    @staticmethod
    def _pack(msg: can.Message, stamp: float) -> bytes:
        """`msg` as python-can's udp_multicast datagram, stamped `stamp` (the stamp makes it unique)."""
        return pack_message(can.Message(
            timestamp=stamp, arbitration_id=msg.arbitration_id, is_extended_id=msg.is_extended_id,
            is_remote_frame=msg.is_remote_frame, is_error_frame=msg.is_error_frame,
            dlc=msg.dlc, data=msg.data, is_fd=msg.is_fd, bitrate_switch=msg.bitrate_switch,
            error_state_indicator=msg.error_state_indicator, channel=msg.channel))

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        if self._tx is not None:
            data = pack_message(msg)
            try:
                sent = self._tx.sendto(data, self._tx_destination)
            except OSError as exc:
                raise can.CanOperationError(f"udp_multicast: sending a frame failed ({exc})") from exc
            if sent < len(data):
                raise can.CanOperationError("udp_multicast: a frame was sent only in part")
            return
        stamp = max(time.time(), self._last_stamp + 1e-6)
        self._last_stamp = stamp
        data = self._pack(msg, stamp)
        self._sent[data] += 1
        self._sent_order.append(data)
        if len(self._sent_order) > self._MEMORY:
            old = self._sent_order.popleft()
            self._sent[old] -= 1
            if self._sent[old] <= 0:
                del self._sent[old]
        self._multicast.send(data, timeout)

    def rehearse(self, msg: can.Message) -> None:
        """The code `send` and `recv` run for `msg`, without any I/O or change of state: the frame packed
        as `send` packs it, looked up among our own frames (userspace filter) and unpacked as `recv`
        unpacks it. Realtime loops call it (through `rehearse_frame`) just before a frame is due, so
        that this code is in the CPU caches when the frame comes (docs/bench.md, cache warming)."""
        if self._tx is not None:
            data = pack_message(msg)
        else:
            data = self._pack(msg, time.time())
            self._sent.get(data)
        unpack_message(data, replace={"timestamp": 0.0}, check=True)

    def _read_now(self):
        """(datagram, sender, kernel receive stamp) waiting on the socket, or None: one non-blocking
        ``recvmsg`` with the stamp python-can's own receive asks for (SO_TIMESTAMPNS), without the
        ``select`` python-can makes first, which a poll (time-out 0) does not need."""
        multicast = self._multicast
        try:
            data, ancillary, _flags, sender = multicast._socket.recvmsg(
                multicast.max_buffer, multicast.received_ancillary_buffer_size, socket.MSG_DONTWAIT)
        except (BlockingIOError, InterruptedError):
            return None
        except OSError as exc:
            raise can.CanOperationError(f"udp_multicast: receiving failed ({exc})") from exc
        if len(ancillary) != 1:
            raise can.CanOperationError("udp_multicast: a datagram without its receive time stamp")
        seconds, nanoseconds = struct.unpack(multicast.received_timestamp_struct, ancillary[0][2])
        return data, sender, seconds + nanoseconds * 1.0e-9

    def _recv_internal(self, timeout):
        if timeout == 0 and self._poll_direct:
            result = self._read_now()
        else:
            result = self._multicast.recv(timeout)
        if not result:
            return None, False
        data, _, timestamp = result
        if self._sent and self._sent.get(data):
            self._sent[data] -= 1
            if self._sent[data] <= 0:
                del self._sent[data]
            self.own_frames_dropped += 1
            return None, False
        try:
            msg = unpack_message(data, replace={"timestamp": timestamp}, check=True)
        except Exception:
            return None, False  # not a python-can datagram: ignore, as a CAN controller ignores noise
        return msg, False

    def shutdown(self) -> None:
        if self._tx is not None:
            self._tx.close()
            self._tx = None
        super().shutdown()


def rehearse_frame(bus: can.BusABC, msg: can.Message) -> None:
    """Warm the CPU caches with the code the bus runs to send and receive `msg`, without sending it
    (udp_multicast: python-can's packing and unpacking; other buses do that work in the kernel, so
    this does nothing for them)."""
    rehearse = getattr(bus, "rehearse", None)
    if rehearse is not None:
        rehearse(msg)


def open_bus(spec: str) -> can.BusABC:
    """Open the bus named by `spec` (see the module docstring). Raises WireSetupError."""
    if not isinstance(spec, str) or not spec.strip():
        raise WireSetupError(f"bus spec {spec!r}: expected {_SPEC_HELP}")
    kind, _, arg = spec.strip().partition(":")
    if kind == "socketcan":
        interface = arg or DEFAULT_SOCKETCAN_INTERFACE
        if not socketcan_available(interface):
            why = ("this system has no SocketCAN support" if not hasattr(socket, "AF_CAN")
                   else f"there is no network interface {interface!r} (create it with "
                        f"'sudo ip link add dev {interface} type vcan && sudo ip link set up {interface}')"
                   if not os.path.exists(f"/sys/class/net/{interface}")
                   else "the kernel refuses CAN sockets (no can/can_raw module)")
            raise WireSetupError(
                f"bus {spec!r} cannot be opened: {why}; use 'udp_multicast' (host-local, between "
                "processes) or 'virtual:NAME' (inside one process) instead")
        try:
            return can.Bus(interface="socketcan", channel=interface, receive_own_messages=False)
        except (OSError, can.CanError) as exc:
            raise WireSetupError(f"bus {spec!r} cannot be opened ({exc}); use 'udp_multicast' instead") from exc
    if kind == "udp_multicast":
        port = DEFAULT_MULTICAST_PORT
        if arg:
            if not arg.isdigit() or not 1024 <= int(arg) <= 65535:
                raise WireSetupError(f"bus spec {spec!r}: the port after udp_multicast: must be 1024..65535")
            port = int(arg)
        try:
            return EchoFreeUdpMulticastBus(channel=MULTICAST_GROUP, port=port, hop_limit=1, fd=False)
        except (OSError, can.CanError) as exc:
            raise WireSetupError(
                f"bus {spec!r} cannot be opened ({exc}); it needs IPv6 multicast on the loopback "
                "interface (and the msgpack package); use 'virtual:NAME' inside one process") from exc
    if kind == "virtual":
        if not arg:
            raise WireSetupError(f"bus spec {spec!r}: virtual needs a channel name, e.g. virtual:bench")
        return can.Bus(interface="virtual", channel=arg, receive_own_messages=False)
    raise WireSetupError(f"bus spec {spec!r}: unknown kind {kind!r}; expected {_SPEC_HELP}")
