"""Simulated drives on a python-can bus: the firmware's own node layer (host/hil/virtual.py, the C of
joint_fw through cffi) behind any python-can interface, served by one thread, as joint_fw serves its
SocketCAN socket: every received frame to the node, its timers run every millisecond of the wall
clock (HEARTBEAT at 10 Hz, TELEMETRY), its outbox sent in order.

It is what the drive API's tests talk to (python-can's `virtual` interface, no kernel), and what
`flexjoint sim` puts on a bus a user's tools can reach where the kernel has no CAN (python-can's
`udp_multicast`). Lockstep drives: a node steps on its group's CYCLE (or SYNC), reading its
encoder from the board it is given.
"""
from __future__ import annotations

import threading
import time
from typing import Callable, Sequence

import can

from host.control.params import JointControlParams
from host.canbus.auth import Keyring
from host.hil.virtual import VirtualDriver

POLL_PERIOD_S = 0.001


class SimDrives:
    """Drives of `nodes` (booted with `params[i]` and `limits` as their stored block, or out of the
    box when `params` is None) on `bus`, served by a thread until close(). `grouped`: layout 2.
    `boards`: node -> a board (host/hil/io_link.py's MemoryIoLink.board(node)) or None."""

    def __init__(self, bus: can.BusABC, nodes: Sequence[int], params: Sequence[JointControlParams] | None = None,
                 limits=None, grouped: bool = True, boards: Callable[[int], object] | None = None,
                 keys: Keyring | None = None) -> None:
        self.bus = bus
        # keys: the drives authenticate the bus with their keys of this keyring (issue 23)
        self.drivers = {n: VirtualDriver(n, None if params is None else params[i], limits=limits, grouped=grouped,
                                         board=None if boards is None else boards(n), keys=keys)
                        for i, n in enumerate(nodes)}
        self.lock = threading.Lock()       # held while a node runs: a caller may look at one between calls
        self.sent = 0
        self.received = 0
        self.lost = 0                      # frames the bus refused
        self.error: BaseException | None = None
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._serve, name="sim-drives", daemon=True)
        self._thread.start()

    def _send(self, frames) -> None:
        for cid, data, fd in frames:
            try:
                self.bus.send(can.Message(arbitration_id=cid, data=data, is_fd=fd, bitrate_switch=fd,
                                          is_extended_id=False), timeout=0.1)
                self.sent += 1
            except can.CanError:
                self.lost += 1              # a full queue: the frame is lost, as a real drive's would be

    def _serve(self) -> None:
        next_poll = time.monotonic()
        try:
            while not self._stop.is_set():
                m = self.bus.recv(timeout=POLL_PERIOD_S)
                with self.lock:
                    if m is not None and not m.is_error_frame and not m.is_extended_id:
                        self.received += 1
                        for d in self.drivers.values():
                            self._send(d.on_frame(m.arbitration_id, bytes(m.data), m.is_fd))
                    now = time.monotonic()
                    if now >= next_poll:
                        next_poll = now + POLL_PERIOD_S
                        for d in self.drivers.values():
                            self._send(d.poll())
        except Exception as e:               # the bus went away: kept for close() to report
            self.error = e

    def silence(self, node: int, silent: bool = True) -> None:
        """A test's drive that stops answering (receives nothing, sends nothing)."""
        with self.lock:
            self.drivers[node].silent = silent

    def close(self) -> None:
        """Stop serving and shut the bus down (it is the drives' own)."""
        self._stop.set()
        self._thread.join(timeout=2.0)
        self.bus.shutdown()

    def __enter__(self) -> "SimDrives":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
