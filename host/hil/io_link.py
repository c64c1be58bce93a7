"""The plant I/O link: the harness between the simulated robot and each drive's board, which is
not the control bus. The plant puts each cycle's encoder counts on it, each drive's board
(firmware/include/jfw_node.h jfw_board_t) reads its count from it and writes its torque command
to it; the control bus then carries only what a robot's bus carries (the master's cycle, the
drives' torque and status).

`SocketIoLink` is the link on a SocketCAN bus of its own (vcan1 inside User Mode Linux; joint_fw
--io-iface), in the frames of firmware/dbc/plant_io.dbc (IO_ENCODER from the plant, IO_TORQUE
from each drive); `MemoryIoLink` is the link in memory, for drivers that are the C node layer through cffi
(host/hil/virtual.py) on a MemoryBus: lockstep, the counts of cycle k are on the link before the
master's SYNC or CYCLE of k reaches a drive, as an MCU latches its timer-encoder at the cycle's
tick. A lost count (`drop`) is a cycle the board has none for: the drive bridges it and its
encoder watchdog counts, as for a lost ENCODER frame."""
from __future__ import annotations

import functools
import struct
from typing import Callable, Mapping

import cantools

from host.canbus.transport import RawCanBus
from host.paths import IO_DBC

# IO_ENCODER's and IO_TORQUE's layout, little-endian: int32 (the count; the torque in Q16), uint32
# (the cycle index). One struct for the hot path (a cantools encode is ~20 us a frame, and the
# plant sends one per drive per cycle); tests/test_hil_io_link.py holds it to the DBC's encoding.
IO_FRAME = struct.Struct("<iI")


@functools.cache
def io_database() -> cantools.database.Database:
    """firmware/dbc/plant_io.dbc: the one description of the plant I/O link's frames."""
    return cantools.database.load_file(str(IO_DBC))


def io_can_id(name: str, node: int) -> int:
    """The CAN id of IO_ENCODER / IO_TORQUE for node (the DBC's base + node)."""
    return io_database().get_message_by_name(name).frame_id + node


def pack_io(count_or_tau_q16: int, k: int) -> bytes:
    """An IO_ENCODER (or IO_TORQUE) payload: the raw value and the cycle index k mod 2^32."""
    return IO_FRAME.pack(int(count_or_tau_q16), k & 0xFFFFFFFF)


class SocketIoLink:
    """The plant's side of the I/O link on `iface`: each cycle's counts sent as IO_ENCODER, one per
    drive, before the master's SYNC or CYCLE of that cycle (a vcan delivers at send, so a drive
    that steps on the SYNC has its count waiting). The drives' IO_TORQUE are not read back here:
    the plant takes the same value from TORQUE on the control bus, for now."""

    def __init__(self, iface: str, nodes, drop: Callable[[int, int], bool] | None = None) -> None:
        """drop(node, k): whether node's count of cycle k is lost on the link (the fault suite's)."""
        self.iface = iface
        self._ids = {n: io_can_id("IO_ENCODER", n) for n in nodes}
        self.bus = RawCanBus(iface, [])          # sends only: no frame of the link is queued here
        self._drop = drop
        self.frames_sent = 0
        self.dropped = 0

    def publish(self, k: int, counts: Mapping[int, int]) -> None:
        send, drop = self.bus.send, self._drop
        for n, c in counts.items():
            if drop is not None and drop(n, k):
                self.dropped += 1
                continue
            send(self._ids[n], pack_io(c, k), False)
            self.frames_sent += 1

    def close(self) -> None:
        self.bus.close()


class MemoryIoLink:
    """Counts per node for the current cycle; the torque each drive wrote, with its cycle."""

    def __init__(self, drop: Callable[[int, int], bool] | None = None) -> None:
        """drop(node, k): whether node's count of cycle k is lost on the link (a test's fault)."""
        self._k = -1
        self._counts: dict[int, int] = {}
        self._drop = drop
        self.torques: dict[int, tuple[int, int]] = {}     # node -> (k, tau_cmd_q16) written last
        self.reads = 0
        self.lost = 0

    def publish(self, k: int, counts: Mapping[int, int]) -> None:
        """The plant's counts of cycle k, by node."""
        self._k, self._counts = k, dict(counts)

    def board(self, node: int) -> "_Board":
        """What node's board reads and writes (host.control.fw.node_board's callables)."""
        return _Board(self, node)

    def _read(self, node: int, k: int) -> int | None:
        self.reads += 1
        if k != self._k or node not in self._counts or (self._drop is not None and self._drop(node, k)):
            self.lost += 1
            return None
        return self._counts[node]


class _Board:
    def __init__(self, link: MemoryIoLink, node: int) -> None:
        self.link, self.node = link, node

    def encoder_read(self, k: int) -> int | None:
        return self.link._read(self.node, k)

    def torque_write(self, k: int, tau_cmd_q16: int) -> None:
        self.link.torques[self.node] = (k, tau_cmd_q16)
