"""What the dashboard shows, without a browser: the drives' state from their HEARTBEAT and EMCY,
and per joint the samples of its TRACE frames (the step's count, torque command, torsion estimate,
observer torque and the reference it ran on), kept in order of arrival in a bounded history that
every page reads from its own cursor.

Everything here is listened to; nothing is sent. The link angle is the drive's own estimate,
theta - Delta~ (the virtual sensor's torsion of the same step), and the link error is the step's
reference minus it: what Control II's PD acts on (eq. (17)), the configuration the simulated
robot runs. Under Control I the reference is the motor angle's, theta_r, and this difference is
theta_r - theta + Delta~, the motor-side error plus the torsion: not a link error. Robot time, k Ts, is the
x axis: the cycle index orders the samples, not the host's clock.
"""
from __future__ import annotations

import collections
import itertools
import math
import threading
import time
from dataclasses import dataclass
from typing import Callable, Mapping, Sequence

import can

from host.canbus import wire
from host.canbus.wire import Emcy
from host.drive.api import DriveNetwork, error_name
from host.drive.errors import DriveError

# the history's columns per joint (one row per TRACE frame)
TRACE_GAP_S = 5.0        # a TRACE after a longer silence is placed by the HEARTBEAT's cycle index
COLUMNS = ("k", "t_s", "theta_deg", "q_hat_deg", "ref_deg", "err_deg", "tau_cmd_nm", "torsion_deg", "tau_obs_nm")


@dataclass(frozen=True)
class RobotScale:
    """What turns the bus's raw values into angles and times: counts per revolution per node, the
    drives' period. From the robot's setup (`--robot`, the sim's), or a drive's own block once a
    person reads it in the page."""
    counts_per_rev: Mapping[int, int]
    ts_s: float

    def cpr(self, node: int) -> int:
        return self.counts_per_rev.get(node, 16384)


@dataclass
class NodeRow:
    node: int
    state: str
    fault: str            # "" or "310 SYNC absent"
    last_emcy: str        # "" or "310 SYNC absent, 3.2 s ago"
    hb_age_s: float
    crc: str
    uptime_s: int


class History:
    """Rows of COLUMNS, appended in order, the newest `capacity` kept; `since(cursor)` returns the
    rows after a reader's cursor (or all that are left, if it fell behind) and its new cursor."""

    def __init__(self, capacity: int) -> None:
        self.capacity = capacity
        self._rows: collections.deque[tuple] = collections.deque(maxlen=capacity)
        self.appended = 0

    def append(self, row: tuple) -> None:
        self._rows.append(row)
        self.appended += 1

    def since(self, cursor: int, max_rows: int | None = None) -> tuple[int, dict[str, list]]:
        """Columns of the rows after `cursor`; decimated by taking every m-th (in order) if more
        than `max_rows` are new, so a slow page gets the shape of the stream, never a reordering."""
        new = min(self.appended - cursor, len(self._rows))
        # the newest `new` rows from the right end: every page's update takes ~16 of up to 20,000
        rows = list(itertools.islice(reversed(self._rows), max(new, 0)))[::-1]
        if max_rows is not None and len(rows) > max_rows:
            step = math.ceil(len(rows) / max_rows)
            rows = rows[::step]
        cols = {c: [r[i] for r in rows] for i, c in enumerate(COLUMNS)}
        return self.appended, cols


class LiveModel:
    """The dashboard's view of a bus (`net`, a DriveNetwork on its status frames: TRACE carries the
    step's reference too, so the master's 1 kHz cycle is not read), taken in by pump(), which every
    page's periodic update calls (one pump serves them all; the lock makes a second caller wait)."""

    def __init__(self, net: DriveNetwork, scale: RobotScale, capacity: int = 20_000,
                 clock: Callable[[], float] = time.monotonic) -> None:
        self.net, self.scale, self.capacity, self.clock = net, scale, capacity, clock
        self._stream = net.stream((wire.Trace, Emcy), maxlen=200_000)
        self.history: dict[int, History] = {}
        self._last_k: dict[int, int] = {}
        self._last_t: dict[int, float] = {}    # this host's clock at the node's last TRACE
        self.missed = 0
        self.error: str | None = None          # the bus failed: the page says so, the server goes on
        self._lock = threading.Lock()
        self.emcy: dict[int, tuple[float, Emcy]] = {}

    @classmethod
    def open_network(cls, bus: can.BusABC, scale: RobotScale, own_bus: bool = True) -> "LiveModel":
        return cls(DriveNetwork(bus, own_bus=own_bus), scale)

    def set_scale(self, scale: RobotScale) -> None:
        self.scale = scale

    def _unwrap(self, node: int, k_lo: int) -> int:
        """TRACE's 16-bit cycle index, full: the nearest to the node's last TRACE if that came within
        TRACE_GAP_S, else to its HEARTBEAT's 32-bit cycle index (10 Hz: within a few thousand
        cycles of any step). A drive sends TRACE only while OPERATIONAL: after a stop or a fault
        longer than 2^15 cycles its last TRACE would put the next in the wrong 2^16 window."""
        ref = self._last_k.get(node)
        if ref is None or self.clock() - self._last_t.get(node, -math.inf) > TRACE_GAP_S:
            info = self.net.info(node)
            ref = info.cycle_index if info is not None else (k_lo if ref is None else ref)
        return ref + ((k_lo - ref + 0x8000) & 0xFFFF) - 0x8000

    def pump(self) -> int:
        """Take what arrived into the history; the number of TRACE rows added."""
        with self._lock:
            try:
                batch = self._stream.get(timeout_s=0.0)
            except DriveError as e:
                self.error = str(e)
                return 0
            self.missed += batch.missed
            added = 0
            for s in batch.samples:
                if isinstance(s.msg, Emcy):
                    self.emcy[s.node] = (self.clock(), s.msg)
                    continue
                added += self._add_trace(s.node, s.msg)
            return added

    def _add_trace(self, node: int, t: wire.Trace) -> int:
        k = self._unwrap(node, t.cycle_index_lo)
        self._last_k[node], self._last_t[node] = k, self.clock()
        theta = 2.0 * math.pi * t.enc_count / self.scale.cpr(node)
        q_hat = theta - math.radians(t.torsion_est_deg)
        ref = t.pos_ref_rad
        ref_deg, err_deg = math.degrees(ref), math.degrees(ref - q_hat)
        h = self.history.get(node)
        if h is None:
            h = self.history[node] = History(self.capacity)
        h.append((k, k * self.scale.ts_s, math.degrees(theta), math.degrees(q_hat), ref_deg, err_deg,
                  t.tau_cmd_nm, t.torsion_est_deg, t.tau_obs_nm))
        return 1

    def nodes(self) -> list[NodeRow]:
        """Every drive whose HEARTBEAT was seen, by node id."""
        out = []
        now = self.clock()
        for n in self.net.nodes_seen():
            i = self.net.info(n)
            if i is None:
                continue
            fault = f"{i.error_code} {i.error_name}" if i.error_code else ""
            e = self.emcy.get(n)
            last = "" if e is None else (f"{e[1].emcy_error_code} {error_name(e[1].emcy_error_code)}, "
                                         f"{now - e[0]:.1f} s ago")
            out.append(NodeRow(n, i.state.name, fault, last, i.age_s, f"0x{i.param_crc32:08X}", i.uptime_s))
        return out

    def joints(self) -> Sequence[int]:
        return sorted(self.history)

    def close(self) -> None:
        self.net.close_stream(self._stream)
        self.net.close()
