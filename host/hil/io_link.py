"""The plant I/O link: the harness between the simulated robot and each drive's board, which is
not the control bus. The plant puts each cycle's encoder counts on it, each drive's board
(firmware/include/jfw_node.h jfw_board_t) reads its count from it and writes its torque command
to it; the control bus then carries only what a robot's bus carries (the master's cycle, the
drives' torque and status).

`MemoryIoLink` is the link in memory, for drivers that are the C node layer through cffi
(host/hil/virtual.py) on a MemoryBus: lockstep, the counts of cycle k are on the link before the
master's SYNC or CYCLE of k reaches a drive, as an MCU latches its timer-encoder at the cycle's
tick. A lost count (`drop`) is a cycle the board has none for: the drive bridges it and its
encoder watchdog counts, as for a lost ENCODER frame."""
from __future__ import annotations

from typing import Callable, Mapping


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
