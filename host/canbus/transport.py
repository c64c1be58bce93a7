"""The transport under the host's CAN users, injected, in the manner of python-can's BusABC: the
plant node, the driver link and the fault injectors talk to a `Transport`, never to a socket, so the
same protocol code runs on SocketCAN, on any python-can interface, or on an in-memory bus with the
drivers' own C node layer behind it (host/hil/virtual.py), where a test needs no bus at all.

    RawCanBus(iface, rx_ids)      Python's own AF_CAN raw socket, the HIL's hot path
    PythonCanTransport(bus)       any python-can BusABC (socketcan, pcan, virtual...)
    MemoryBus().endpoint(rx_ids)  frames in memory, delivered synchronously to the attached nodes

Frames are (can_id, data) with 11-bit ids; `send(..., fd)` says whether it is a CAN FD frame (with
bit-rate switch). A send the medium refuses raises OSError (ENOBUFS on a flooded socket): the
caller counts it as a lost frame.
"""
from __future__ import annotations

import collections
import ctypes
import errno
import functools
import math
import socket
import struct
import time
from typing import Iterable, Protocol, runtime_checkable

import can


@runtime_checkable
class Transport(Protocol):
    def send(self, can_id: int, data: bytes, fd: bool) -> None: ...

    def recv(self, timeout_s: float | None) -> tuple[int, bytes] | None: ...

    def close(self) -> None: ...


_CANFD = struct.Struct("=IBBBB64s")      # struct canfd_frame
_CAN = struct.Struct("=IBBBB8s")         # struct can_frame
CANFD_BRS = 0x01
_EFF_RTR_ERR = 0x80000000 | 0x40000000 | 0x20000000


RCVTIMEO_STEP_S = 0.05
MSG_WAITFORONE = 0x10000        # recvmmsg: wait for the first frame only, then take what is queued


class _IoVec(ctypes.Structure):
    _fields_ = [("iov_base", ctypes.c_void_p), ("iov_len", ctypes.c_size_t)]


class _MsgHdr(ctypes.Structure):
    _fields_ = [("msg_name", ctypes.c_void_p), ("msg_namelen", ctypes.c_uint32),
                ("msg_iov", ctypes.POINTER(_IoVec)), ("msg_iovlen", ctypes.c_size_t),
                ("msg_control", ctypes.c_void_p), ("msg_controllen", ctypes.c_size_t),
                ("msg_flags", ctypes.c_int)]


class _MMsgHdr(ctypes.Structure):
    _fields_ = [("msg_hdr", _MsgHdr), ("msg_len", ctypes.c_uint)]


@functools.cache
def _libc() -> ctypes.CDLL:
    return ctypes.CDLL(None, use_errno=True)


class _MMsg:
    """Preallocated frames for sendmmsg/recvmmsg: n frames in one system call (inside UML every
    system call of any guest process costs the whole rig's rate)."""

    def __init__(self, n: int) -> None:
        self.n = n
        self.buf = ctypes.create_string_buffer(_CANFD.size * n)
        self.iov = (_IoVec * n)()
        self.msgs = (_MMsgHdr * n)()
        base = ctypes.addressof(self.buf)
        for i in range(n):
            self.iov[i].iov_base = base + i * _CANFD.size
            self.iov[i].iov_len = _CANFD.size
            self.msgs[i].msg_hdr.msg_iov = ctypes.pointer(self.iov[i])
            self.msgs[i].msg_hdr.msg_iovlen = 1


class RawCanBus:
    """A raw SocketCAN socket with CAN FD frames and kernel filters for exactly `rx_ids` (every frame
    when rx_ids is None)."""

    def __init__(self, iface: str, rx_ids: Iterable[int] | None) -> None:
        self.sock = socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW)
        try:
            self.sock.setsockopt(socket.SOL_CAN_RAW, socket.CAN_RAW_FD_FRAMES, 1)
            if rx_ids is not None:
                filt = b"".join(struct.pack("=II", i, 0x7FF | 0x80000000 | 0x40000000) for i in rx_ids)
                self.sock.setsockopt(socket.SOL_CAN_RAW, socket.CAN_RAW_FILTER, filt)
            self.sock.bind((iface,))
        except OSError:
            self.sock.close()
            raise
        self.sock.settimeout(None)          # blocking: the timeout is the kernel's (SO_RCVTIMEO)
        self._rcvtimeo_s: float | None = None
        self._mm: _MMsg | None = None

    def _batch(self, n: int) -> _MMsg:
        if self._mm is None or self._mm.n < n:
            self._mm = _MMsg(max(n, 8))
        return self._mm

    def send_many(self, frames: "list[tuple[int, bytes]]", fd: bool = False) -> int:
        """Every frame in one sendmmsg; how many went out (fewer: the socket refused the rest,
        ENOBUFS under a flood, lost as a refused send is)."""
        if not frames:
            return 0
        mm = self._batch(len(frames))
        for i, (cid, data) in enumerate(frames):
            if fd:
                _CANFD.pack_into(mm.buf, i * _CANFD.size, cid, len(data), CANFD_BRS, 0, 0, data)
            else:
                _CAN.pack_into(mm.buf, i * _CANFD.size, cid, len(data), 0, 0, 0, data)
            mm.iov[i].iov_len = _CANFD.size if fd else _CAN.size
        n = _libc().sendmmsg(self.sock.fileno(), mm.msgs, len(frames), 0)
        if n < 0:
            e = ctypes.get_errno()
            if e in (errno.ENOBUFS, errno.EAGAIN):
                return 0
            raise OSError(e, f"sendmmsg: {errno.errorcode.get(e, e)}")
        return n

    def recv_many(self, max_n: int, timeout_s: float | None) -> "list[tuple[int, bytes]]":
        """The next frame and every frame queued behind it, up to max_n, in one recvmmsg; [] on
        timeout (0: do not wait). The timeout as recv's. Extended, remote and error frames are
        skipped (recv returns an extended id masked; the HIL's sockets are filtered to standard ids)."""
        mm = self._batch(max_n)
        for i in range(max_n):
            mm.iov[i].iov_len = _CANFD.size
        if timeout_s is not None and timeout_s <= 0.0:
            flags = socket.MSG_DONTWAIT
        else:
            self._set_timeout(timeout_s)
            flags = MSG_WAITFORONE
        while True:
            n = _libc().recvmmsg(self.sock.fileno(), mm.msgs, max_n, flags, None)
            if n < 0:
                e = ctypes.get_errno()
                if e == errno.EINTR:
                    continue                # a signal is not the end of the wait (as Python's recv)
                if e in (errno.EAGAIN, errno.EWOULDBLOCK):
                    return []
                raise OSError(e, f"recvmmsg: {errno.errorcode.get(e, e)}")
            raw, out = mm.buf.raw, []
            for i in range(n):
                o = i * _CANFD.size
                can_id, ln = int.from_bytes(raw[o:o + 4], "little"), raw[o + 4]
                if can_id & _EFF_RTR_ERR:
                    continue                # not a standard data frame: not flexjoint's
                out.append((can_id & 0x7FF, raw[o + 8:o + 8 + ln]))
            if out or n == 0:
                return out
            # only frames that are not flexjoint's: not a timeout, wait on

    def _set_timeout(self, timeout_s: float | None) -> None:
        step = None if timeout_s is None else RCVTIMEO_STEP_S * math.ceil(timeout_s / RCVTIMEO_STEP_S)
        if step != self._rcvtimeo_s:
            sec, usec = (0, 0) if step is None else (int(step), int(round((step % 1.0) * 1e6)))
            self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVTIMEO, struct.pack("ll", sec, usec))
            self._rcvtimeo_s = step

    def send(self, can_id: int, data: bytes, fd: bool) -> None:
        if fd:
            self.sock.send(_CANFD.pack(can_id, len(data), CANFD_BRS, 0, 0, data))
        else:
            self.sock.send(_CAN.pack(can_id, len(data), 0, 0, 0, data))

    def recv(self, timeout_s: float | None) -> tuple[int, bytes] | None:
        """(can_id, data) of the next frame, None on timeout (0: do not wait).

        One system call per frame: a Python socket timeout is a poll() and then a recv(), and
        inside UML, which runs every guest process on one virtual CPU, each call costs the rig's
        rate. So the socket stays blocking with the kernel's own receive timeout, set again only
        when the wanted timeout moves to another 50 ms step (a deadline is then up to 50 ms late)."""
        try:
            if timeout_s is not None and timeout_s <= 0.0:
                raw = self.sock.recv(72, socket.MSG_DONTWAIT)
            else:
                self._set_timeout(timeout_s)
                raw = self.sock.recv(72)
        except (TimeoutError, BlockingIOError):   # EAGAIN: the timeout passed, or nothing queued
            return None
        can_id, n = raw[0] | raw[1] << 8 | raw[2] << 16 | raw[3] << 24, raw[4]
        return can_id & ~_EFF_RTR_ERR & 0x1FFFFFFF, raw[8:8 + n]

    def close(self) -> None:
        self.sock.close()

    def __enter__(self) -> "RawCanBus":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


class PythonCanTransport:
    """A python-can bus as a Transport (error, remote and extended frames are not flexjoint's and
    are skipped)."""

    def __init__(self, bus: can.BusABC) -> None:
        self.bus = bus

    def send(self, can_id: int, data: bytes, fd: bool) -> None:
        self.bus.send(can.Message(arbitration_id=can_id, data=data, is_extended_id=False, is_fd=fd,
                                  bitrate_switch=fd))

    def recv(self, timeout_s: float | None) -> tuple[int, bytes] | None:
        while True:
            m = self.bus.recv(timeout_s)
            if m is None:
                return None
            if not (m.is_error_frame or m.is_remote_frame or m.is_extended_id):
                return m.arbitration_id, bytes(m.data)

    def close(self) -> None:
        self.bus.shutdown()

    def __enter__(self) -> "PythonCanTransport":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


class BusNode(Protocol):
    """Something on a MemoryBus that answers frames at once (a virtual driver)."""

    def on_frame(self, can_id: int, data: bytes, fd: bool) -> list[tuple[int, bytes, bool]]: ...

    def poll(self) -> list[tuple[int, bytes, bool]]: ...


class MemoryBus:
    """A CAN bus in memory: every frame sent by an endpoint or an attached node reaches every other
    open endpoint whose filter passes it and every attached node, in send order, at once. A node's
    answers go on the bus in turn (no arbitration: the order is the order of sending). `recv` on
    an empty queue first lets the attached nodes run their timers (`poll`) once, so an endpoint
    waiting for a heartbeat gets it without threads; single-threaded and deterministic but for
    the nodes' own clocks. `record=True` keeps every frame in `frames` (for tests)."""

    def __init__(self, record: bool = False) -> None:
        self._endpoints: list[MemoryEndpoint] = []
        self._nodes: list[BusNode] = []
        self.record = record
        self.frames: list[tuple[int, bytes, bool]] = []

    def endpoint(self, rx_ids: Iterable[int] | None = None) -> "MemoryEndpoint":
        ep = MemoryEndpoint(self, None if rx_ids is None else set(rx_ids))
        self._endpoints.append(ep)
        return ep

    def attach(self, node: BusNode) -> None:
        self._nodes.append(node)

    def _detach(self, ep: "MemoryEndpoint") -> None:
        self._endpoints.remove(ep)

    def _put(self, frame: tuple[int, bytes, bool], origin: object) -> None:
        pending = collections.deque([(frame, origin)])
        while pending:
            (cid, data, fd), src = pending.popleft()
            if self.record:
                self.frames.append((cid, data, fd))
            for ep in self._endpoints:
                if ep is not src and (ep.rx_ids is None or cid in ep.rx_ids):
                    ep.queue.append((cid, data))
            for node in self._nodes:
                if node is not src:
                    pending.extend((f, node) for f in node.on_frame(cid, data, fd))

    def poll_nodes(self) -> None:
        for node in self._nodes:
            for f in node.poll():
                self._put(f, node)


class MemoryEndpoint:
    """One user's view of a MemoryBus, a Transport."""

    # an empty recv with a timeout waits this long (then the caller's loop asks again): a node's
    # timer is what it waits for, and spinning would only burn the CPU the nodes need
    IDLE_WAIT_S = 0.001

    def __init__(self, bus: MemoryBus, rx_ids: set[int] | None) -> None:
        self.bus, self.rx_ids = bus, rx_ids
        self.queue: collections.deque[tuple[int, bytes]] = collections.deque()
        self.open = True

    def send(self, can_id: int, data: bytes, fd: bool) -> None:
        if not self.open:
            raise OSError("send on a closed MemoryEndpoint")
        self.bus._put((can_id, bytes(data), fd), self)

    def recv(self, timeout_s: float | None) -> tuple[int, bytes] | None:
        if not self.queue:
            self.bus.poll_nodes()
        if not self.queue and (timeout_s is None or timeout_s > 0):
            time.sleep(self.IDLE_WAIT_S if timeout_s is None else min(timeout_s, self.IDLE_WAIT_S))
            self.bus.poll_nodes()
        return self.queue.popleft() if self.queue else None

    def close(self) -> None:
        if self.open:
            self.open = False
            self.bus._detach(self)

    def __enter__(self) -> "MemoryEndpoint":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
