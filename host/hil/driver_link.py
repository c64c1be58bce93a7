"""The host's handle on the drivers over a Transport: NMT, parameter access, heartbeats and EMCY.
Errors are exceptions (NodeError, TimeoutError); nothing here exits.

    with open_bus("vcan0", nodes=[1, 2]) as bus:
        link = DriverLink(bus)
        link.wait_state(1, DriverState.PRE_OPERATIONAL)
        link.param(1, ParamOp.WRITE, 19, 300_000_000)
        link.nmt(NmtCommand.START, 1); link.wait_state(1, DriverState.OPERATIONAL)
"""
from __future__ import annotations

import os
import time
from typing import Callable, Iterable

import can

from host.canbus import wire
from host.canbus.transport import PythonCanTransport, Transport
from host.canbus.wire import (DriverState, Emcy, Heartbeat, NmtCommand, ParamOp, ParamRequest, ParamResponse,
                              ParamStatus, Torque, WireError)


class NodeError(RuntimeError):
    """A driver answered with an error (EMCY, a rejected parameter) or broke the protocol."""


def open_bus(iface: str | None = None, nodes: Iterable[int] | None = None) -> PythonCanTransport:
    """python-can socketcan Bus with CAN FD on, as a Transport; with `nodes`, kernel filters pass
    only the drivers' frames of those nodes (TORQUE, TELEMETRY, HEARTBEAT, EMCY, PARAM_RESPONSE)."""
    iface = iface or os.environ.get("FLEXJOINT_IFACE", "vcan0")
    filters = None
    if nodes is not None:
        filters = [{"can_id": cid, "can_mask": 0x7FF, "extended": False} for cid in DriverLink.rx_ids(nodes)]
    return PythonCanTransport(can.Bus(interface="socketcan", channel=iface, fd=True, can_filters=filters))


def send(bus: Transport, msg: wire.WireMessage, node: int | None = None) -> None:
    f = wire.encode(msg, node)
    bus.send(f.can_id, f.data, f.is_fd)


def recv(bus: Transport, timeout_s: float) -> tuple[int | None, wire.WireMessage] | None:
    """The next flexjoint frame, decoded; None on timeout. Frames that are not ours, or that do not
    decode (a flood), are skipped: the host books what it can read, a bad frame is not an error
    of the link."""
    deadline = time.monotonic() + timeout_s
    while True:
        left = deadline - time.monotonic()
        got = bus.recv(max(left, 0.0))
        if got is None:
            return None
        try:
            return wire.decode(*got)
        except WireError:
            if left <= 0:
                return None


class DriverLink:
    """The host's view of the drivers: NMT, parameters, the last heartbeat of each node."""

    def __init__(self, bus: Transport) -> None:
        self.bus = bus
        self.state: dict[int, DriverState] = {}
        self.last_error: dict[int, int] = {}
        self.block_crc: dict[int, int] = {}     # hb_param_crc32 of the last HEARTBEAT
        self.emcy: list[tuple[int, Emcy]] = []
        self._seq = 0

    @staticmethod
    def rx_ids(nodes: Iterable[int]) -> list[int]:
        """What the host listens to: the drivers' HEARTBEAT, EMCY and PARAM_RESPONSE (and their
        TORQUE and TELEMETRY, so that open_bus's filter and this one are the same)."""
        return wire.can_ids((Torque, wire.Telemetry, Heartbeat, Emcy, ParamResponse), nodes)

    def _note(self, got) -> None:
        node, msg = got
        if isinstance(msg, Heartbeat):
            self.state[node] = msg.hb_state
            self.last_error[node] = msg.hb_error_code
            self.block_crc[node] = msg.hb_param_crc32
        elif isinstance(msg, Emcy):
            self.emcy.append((node, msg))

    def nmt(self, command: NmtCommand, node: int = 0) -> None:
        send(self.bus, wire.Nmt(command, node))

    def _wait(self, done: Callable[[], bool], timeout_s: float, check, timed_out: Callable[[], Exception]) -> None:
        """Book what arrives until done(); `check()` (if given) is called meanwhile and may raise;
        past timeout_s, raise timed_out()."""
        deadline = time.monotonic() + timeout_s
        while not done():
            if check is not None:
                check()
            left = deadline - time.monotonic()
            if left <= 0:
                raise timed_out()
            got = recv(self.bus, min(left, 0.1))
            if got is not None:
                self._note(got)

    def wait_state(self, node: int, state: DriverState, timeout_s: float = 5.0, check=None) -> None:
        """Wait for `node`'s heartbeat to report `state`; `check()` (if given) is called meanwhile
        and may raise, e.g. when the driver process has exited."""
        self._wait(lambda: self.state.get(node) == state, timeout_s, check,
                   lambda: TimeoutError(f"node {node}: state {self.state.get(node)!r}, waited for {state.name} "
                                        f"{timeout_s} s (EMCY: {self.emcy})"))

    def wait_emcy(self, node: int, timeout_s: float = 3.0) -> Emcy:
        """The last EMCY booked from `node`, waiting for one if none is yet (TimeoutError if none
        comes). An EMCY that arrived while waiting for another answer is already booked."""
        self._wait(lambda: any(n == node for n, _ in self.emcy), timeout_s, None,
                   lambda: TimeoutError(f"node {node}: no EMCY within {timeout_s} s"))
        return [e for n, e in self.emcy if n == node][-1]

    def wait_block(self, node: int, crc32: int, timeout_s: float = 1.0, check=None) -> None:
        """Wait for a HEARTBEAT of `node` reporting the held parameter block with this CRC-32
        (host.control.params.block_crc32 of the values the host means). A driver sends HEARTBEAT
        at once when its block changes, and every 100 ms. NodeError if it holds another block."""
        def wrong_block() -> NodeError:
            got = self.block_crc.get(node)
            return NodeError(f"node {node}: holds a parameter block with CRC-32 "
                             f"{'none seen' if got is None else f'0x{got:08X}'}, not the one meant (0x{crc32:08X})")

        self._wait(lambda: self.block_crc.get(node) == crc32, timeout_s, check, wrong_block)

    def param(self, node: int, op: ParamOp, index: int, value_micro: int = 0,
              timeout_s: float = 2.0) -> int:
        """Read or write one parameter (micro-units); the value the driver holds afterwards."""
        self._seq = (self._seq + 1) % 256
        send(self.bus, ParamRequest(op, index, value_micro, self._seq), node)
        deadline = time.monotonic() + timeout_s
        while True:
            left = deadline - time.monotonic()
            got = recv(self.bus, left) if left > 0 else None
            if got is None:
                raise TimeoutError(f"node {node}: no PARAM_RESPONSE to {op.name} index {index}")
            self._note(got)
            n, msg = got
            if n == node and isinstance(msg, ParamResponse) and msg.param_seq == self._seq:
                if msg.param_status != ParamStatus.OK:
                    raise NodeError(f"node {node}: {op.name} index {index}: {msg.param_status.name}")
                return msg.param_value_micro
