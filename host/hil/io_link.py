"""The plant I/O link: the harness between the simulated robot and each drive's board, which is
not the control bus. The plant puts each cycle's encoder counts on it, each drive's board
(firmware/include/jfw_node.h jfw_board_t) reads its count from it and writes its torque command
to it, and the plant applies the torque it finds there (IO_TORQUE), as a motor applies what its
power stage drives; the control bus then carries only what a robot's bus carries (the bus
master's cycle, host/hil/master.py, and the drives' torque and status).

The plant's side has one interface, whatever carries it:
    publish(k, counts)            cycle k's counts, by node, before the master's cycle of k
    torques(k, nodes, timeout_s)  lockstep: each node's torque of its step k (IOLinkTimeout if one
                                  has none within the timeout), in `nodes` order
    poll()                        without blocking, what each power stage holds now (the newest
                                  torque per node: paced, or a period whose SYNC the master lost)
    held                          the torque each node's power stage holds, Q16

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
import time
from typing import Callable, Mapping, Sequence

import cantools

from host.canbus.transport import RawCanBus
from host.errors import RigError
from host.paths import IO_DBC

# IO_ENCODER's and IO_TORQUE's layout, little-endian: int32 (the count; the torque in Q16), uint32
# (the cycle index). One struct for the hot path (a cantools encode is ~20 us a frame, and the
# plant sends one per drive per cycle); tests/test_hil_io_link.py holds it to the DBC's encoding.
IO_FRAME = struct.Struct("<iI")
POLL_BATCH = 32          # IO_TORQUE frames taken by one recvmmsg of a poll


@functools.cache
def io_database() -> cantools.database.Database:
    """firmware/dbc/plant_io.dbc: the one description of the plant I/O link's frames."""
    return cantools.database.load_file(str(IO_DBC))


def io_can_id(name: str, node: int) -> int:
    """The CAN id of IO_ENCODER / IO_TORQUE for node (the DBC's base + node)."""
    return io_database().get_message_by_name(name).frame_id + node


class IOLinkTimeout(RigError):
    """A drive wrote no torque of the awaited cycle to its power stage within the timeout."""


def pack_io(count_or_tau_q16: int, k: int) -> bytes:
    """An IO_ENCODER (or IO_TORQUE) payload: the raw value and the cycle index k mod 2^32."""
    return IO_FRAME.pack(int(count_or_tau_q16), k & 0xFFFFFFFF)


class SocketIoLink:
    """The plant's side of the I/O link on `iface`: each cycle's counts sent as IO_ENCODER, one per
    drive, before the master's SYNC or CYCLE of that cycle (a vcan delivers at send, so a drive
    that steps on the SYNC has its count waiting); each drive's IO_TORQUE read back, the torque the
    plant applies."""

    def __init__(self, iface: str, nodes, drop: Callable[[int, int], bool] | None = None, bus=None) -> None:
        """drop(node, k): whether node's count of cycle k is lost on the link (the fault suite's);
        bus: what carries the link (send_many, recv_many, close), default a raw socket on iface
        kernel-filtered to the drives' IO_TORQUE."""
        self.iface = iface
        self.nodes = list(nodes)
        self._ids = {n: io_can_id("IO_ENCODER", n) for n in self.nodes}
        self._tq_ids = {io_can_id("IO_TORQUE", n): n for n in self.nodes}
        self.bus = bus if bus is not None else RawCanBus(iface, list(self._tq_ids))
        self._drop = drop
        self.frames_sent = 0
        self.dropped = 0
        self.tx_failed = 0                      # IO_ENCODER the socket refused (a flooded link)
        self.torque_frames = 0                  # every IO_TORQUE read, transitions' torque-off included
        self.torques_taken = 0                  # lockstep: the steps' torques applied, one per node and period
        self.torque_rejects = 0                 # IO_TORQUE of a wrong length: never applied
        self.held: dict[int, int] = {n: 0 for n in self.nodes}
        self.held_k: dict[int, int] = {}        # the cycle index of the held torque, per node

    def publish(self, k: int, counts: Mapping[int, int]) -> None:
        """One sendmmsg for every drive's IO_ENCODER (a system call per frame was a tenth of the
        lockstep rate inside UML)."""
        drop = self._drop
        frames = []
        for n, c in counts.items():
            if drop is not None and drop(n, k):
                self.dropped += 1
                continue
            frames.append((self._ids[n], pack_io(c, k)))
        sent = self.bus.send_many(frames)
        self.frames_sent += sent
        self.tx_failed += len(frames) - sent

    def _take(self, cid: int, data: bytes) -> int | None:
        n = self._tq_ids.get(cid)
        if n is None:
            return None
        self.torque_frames += 1
        if len(data) != IO_FRAME.size:
            self.torque_rejects += 1
            return None
        tau, k = IO_FRAME.unpack(data)
        self.held[n], self.held_k[n] = tau, k
        return n

    def torques(self, k: int, nodes: Sequence[int], timeout_s: float = 1.0) -> list[int]:
        """Lockstep: each node's IO_TORQUE of cycle k (frames of other cycles are a transition's
        torque-off or a step the plant no longer waits for: held, not taken for k)."""
        want, k32 = set(nodes), k & 0xFFFFFFFF
        got: dict[int, int] = {}
        deadline: float | None = None
        recv_many, batch = self.bus.recv_many, 2 * len(want) + 2
        while len(got) < len(want):
            # the first wait without a clock reading (a system call inside UML), as the master's;
            # one recvmmsg takes every frame queued (in lockstep all of them at once)
            frames = recv_many(batch, timeout_s if deadline is None else max(deadline - time.monotonic(), 0.0))
            if not frames:
                raise IOLinkTimeout(f"cycle {k}: no IO_TORQUE from node(s) {sorted(want - set(got))} "
                                    f"on the plant I/O link {self.iface} within {timeout_s} s")
            for cid, data in frames:
                # the step's torque of k, the first of k; a transition's torque-off of the same k
                # (a fault after the step) is held and applies from the next period on
                n = self._take(cid, data)
                if n is not None and n in want and n not in got and self.held_k[n] == k32:
                    got[n] = self.held[n]
            if len(got) < len(want) and deadline is None:
                deadline = time.monotonic() + timeout_s
        self.torques_taken += len(got)
        return [got[n] for n in nodes]

    def poll(self) -> dict[int, int]:
        """One recvmmsg, and another only after a full batch: a short batch is the queue's end (the
        paced plant polls every period, and inside UML each system call is the rig's time)."""
        got: dict[int, int] = {}
        while True:
            frames = self.bus.recv_many(POLL_BATCH, 0.0)
            for cid, data in frames:
                n = self._take(cid, data)
                if n is not None:
                    got[n] = self.held[n]
            if len(frames) < POLL_BATCH:
                return got

    def view(self) -> dict:
        return {"iface": self.iface, "counts_sent": self.frames_sent, "counts_dropped": self.dropped,
                "counts_tx_failed": self.tx_failed, "torques_taken": self.torques_taken,
                "torque_frames": self.torque_frames, "torque_rejects": self.torque_rejects}

    def close(self) -> None:
        self.bus.close()


class MemoryIoLink:
    """Counts per node for the current cycle; the torque each drive wrote, with its cycle. The
    drives are called synchronously (MemoryBus), so a torque of cycle k is there once the master's
    cycle of k returned."""

    def __init__(self, drop: Callable[[int, int], bool] | None = None) -> None:
        """drop(node, k): whether node's count of cycle k is lost on the link (a test's fault)."""
        self._k = -1
        self._counts: dict[int, int] = {}
        self._drop = drop
        self.torques_written: dict[int, tuple[int, int]] = {}     # node -> (k, tau_cmd_q16) written last
        self._step_torque: dict[int, tuple[int, int]] = {}        # node -> the first write of its newest k
        self.reads = 0
        self.lost = 0

    @property
    def held(self) -> dict[int, int]:
        return {n: tau for n, (_, tau) in self.torques_written.items()}

    def publish(self, k: int, counts: Mapping[int, int]) -> None:
        """The plant's counts of cycle k, by node."""
        self._k, self._counts = k, dict(counts)

    def torques(self, k: int, nodes: Sequence[int], timeout_s: float = 1.0) -> list[int]:
        # the step's torque of k, the first of k, as SocketIoLink's (a transition's torque-off of the
        # same k after it is held: it applies from the next period on)
        missing = [n for n in nodes if self._step_torque.get(n, (None,))[0] != k & 0xFFFFFFFF]
        if missing:
            raise IOLinkTimeout(f"cycle {k}: no torque of cycle {k} from node(s) {missing} on the I/O link")
        return [self._step_torque[n][1] for n in nodes]

    def poll(self) -> dict[int, int]:
        """What each power stage holds; the writes so far are taken, as a socket's queue is: none
        of them is a later cycle's step torque (the boot's torque-off has cycle 0, as the first
        step of a run)."""
        self._step_torque.clear()
        return self.held

    def view(self) -> dict:
        return {"iface": "memory", "reads": self.reads, "counts_lost": self.lost}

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
        link = self.link
        link.torques_written[self.node] = (k, tau_cmd_q16)
        if link._step_torque.get(self.node, (None,))[0] != k:
            link._step_torque[self.node] = (k, tau_cmd_q16)
