"""The public Python API for flexjoint drives on any python-can bus: what a person or a tool does with
a drive (look at it, change a parameter, store it, start and stop it, clear a fault, stream what it
reports), as `moteus`' and `canopen`'s APIs do for theirs.

    import can
    from host.drive import DriveNetwork
    with DriveNetwork(can.Bus(interface="socketcan", channel="vcan0", fd=True)) as net:
        for info in net.scan():
            print(info)
        d = net.drive(1)
        d.write("kp_nm_per_rad", 300)        # refused here if outside [0, 2047] Nm/rad
        d.store()
        d.check_crc()                       # the block the drive holds is the one read back

One background reader (python-can's Notifier) books every frame: the last HEARTBEAT and every EMCY
of each node, the answers to this API's requests, and the frames of every open stream. Nothing waits
without a timeout; a wait that ends without its answer raises DriveTimeout naming what it waited
for. The bus is the caller's (any interface python-can supports, CAN FD as configured), passed in
and closed with the network only if `own_bus`.
"""
from __future__ import annotations

import collections
import random
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Iterable, Mapping

import can

from host.canbus.errors import AuthError
from host.canbus import dbc, wire
from host.canbus.wire import (DriverState, Emcy, Heartbeat, Mode, NmtCommand, ParamOp, ParamRequest, ParamResponse,
                              ParamStatus)
from host.control import fw
from host.control.params import PARAM_TABLE, block_crc32
from host.drive import params as P
from host.drive.errors import DriveError, DriveFaulted, DriveRefused, DriveTimeout, NoDrive
from host.hil.master import BusMaster

HEARTBEAT_PERIOD_S = 0.1          # a drive's HEARTBEAT period (jfw_node.h): what a scan listens for
SCAN_WINDOW_S = 0.35              # three heartbeat periods and a margin
STORE_TIMEOUT_S = 5.0             # a STORE writes the port's storage (Linux: temp file, fsync, rename)


def error_names() -> dict[int, str]:
    """jfw_err_t by value (the C enum, parsed by cffi from jointfw.h: one source)."""
    return fw.error_names()


def error_name(code: int) -> str:
    if code == 0:
        return "OK"
    return error_names().get(code, f"unknown error {code}")


@dataclass(frozen=True)
class DriveInfo:
    """What a drive's HEARTBEAT says, as `drive scan` prints it."""
    node: int
    state: DriverState
    error_code: int
    error_name: str
    param_crc32: int
    uptime_s: int
    cycle_index: int
    age_s: float                   # since its last HEARTBEAT was received

    def line(self) -> str:
        fault = "" if self.error_code == 0 else f"  {self.error_code} {self.error_name}"
        return (f"node {self.node:3d}  {self.state.name:<15} crc 0x{self.param_crc32:08X}  up {self.uptime_s:>6d} s  "
                f"k {self.cycle_index:>10d}{fault}")


@dataclass(frozen=True)
class Sample:
    t_s: float                     # the bus's receive time (python-can Message.timestamp)
    node: int | None
    msg: wire.WireMessage


@dataclass
class Batch:
    samples: list[Sample]
    missed: int                    # frames dropped since the previous batch: the consumer was slow


class Stream:
    """The frames of some message types from some nodes, in the order received, buffered up to
    `maxlen`; a consumer that falls behind loses the oldest, and is told how many (Batch.missed,
    `missed` in total), never silently."""

    def __init__(self, types: tuple[type, ...], nodes: frozenset[int] | None, maxlen: int) -> None:
        self.types, self.nodes = types, nodes
        self._q: collections.deque[Sample] = collections.deque()
        self._maxlen = maxlen
        self._cv = threading.Condition()
        self.missed = 0
        self._missed_unread = 0
        self.received = 0
        self.closed = False
        self.net_error: Callable[[], BaseException | None] | None = None

    def _offer(self, s: Sample) -> None:
        if not isinstance(s.msg, self.types) or (self.nodes is not None and s.node not in self.nodes):
            return
        with self._cv:
            self.received += 1
            if len(self._q) >= self._maxlen:
                self._q.popleft()
                self.missed += 1
                self._missed_unread += 1
            self._q.append(s)
            self._cv.notify_all()

    def get(self, timeout_s: float = 1.0, max_n: int = 100_000) -> Batch:
        """What arrived since the last call (waiting up to timeout_s for the first), and how many
        were lost meanwhile. DriveError once the bus under the network failed."""
        if self.net_error is not None and self.net_error() is not None:
            raise DriveError(None, f"the bus failed: {self.net_error()}")
        with self._cv:
            if not self._q:
                self._cv.wait(timeout_s)
            out = [self._q.popleft() for _ in range(min(max_n, len(self._q)))]
            missed, self._missed_unread = self._missed_unread, 0
        return Batch(out, missed)


@dataclass
class _NodeBook:
    heartbeat: Heartbeat | None = None
    hb_time: float = 0.0
    boots: int = 0                 # HEARTBEATs in BOOT seen: a reset is done when this moves
    emcy: list[tuple[float, Emcy]] = field(default_factory=list)


# What a tool listens to by default: the drives' status and answers, each at 10 Hz or on request,
# not the 1 kHz cyclic frames (CYCLE, TORQUE_SLIM, TORQUE), whose decoding would cost a busy robot's
# host the CPU the bus master needs (`drive monitor` attached to a lockstep run, README). The
# cycle rate is still seen: every HEARTBEAT carries the drive's cycle index.
STATUS_TYPES: tuple[type, ...] = (Heartbeat, Emcy, ParamResponse, wire.Telemetry, wire.TelemetryStep, wire.Trace)
CYCLIC_TYPES: tuple[type, ...] = (wire.Sync, wire.Cycle, wire.Setpoint, wire.Torque, wire.TorqueSlim, wire.Nmt,
                                  ParamRequest, wire.Encoder)


def receive_filters(types: Iterable[type]) -> list[dict]:
    """python-can filters (kernel filters on socketcan) passing `types` of every node: a per-node
    message by its function code (mask 0x780), a broadcast or group one by its id range."""
    out = []
    for t in types:
        base = wire.base_id(t)
        if t in wire.GROUP_TYPES:
            out += [{"can_id": base + g, "can_mask": 0x7FF, "extended": False}
                    for g in range(wire.GROUP_MAX - wire.GROUP_MIN + 1)]
        elif t.PER_NODE:
            out.append({"can_id": base, "can_mask": wire.FUNCTION_MASK, "extended": False})
        else:
            out.append({"can_id": base, "can_mask": 0x7FF, "extended": False})
    return out


class DriveNetwork:
    """The drives on one bus. `bus`: a python-can BusABC (socketcan, virtual, udp_multicast, pcan,
    ...), opened by the caller; closed by `close()` only if `own_bus`. `listen`: the message types
    received at all (the bus's filters: STATUS_TYPES by default; None: every frame). `clock`: the
    time base of the timeouts (monotonic seconds)."""

    def __init__(self, bus: can.BusABC, own_bus: bool = False, clock: Callable[[], float] = time.monotonic,
                 listen: Iterable[type] | None = STATUS_TYPES) -> None:
        self.bus, self.own_bus, self.clock = bus, own_bus, clock
        self.listen = None if listen is None else tuple(listen)
        if self.listen is not None:
            bus.set_filters(receive_filters(self.listen))
        self._cv = threading.Condition()
        self._nodes: dict[int, _NodeBook] = collections.defaultdict(_NodeBook)
        # every PARAM_RESPONSE by (node, seq): a list, as another tool's request may share the seq
        self._responses: dict[tuple[int, int], list[ParamResponse]] = {}
        self._streams: list[Stream] = []
        self._seq = random.randrange(256)      # two tools on one bus start apart; answers match op, index, seq
        self._req_lock = threading.Lock()
        self.frames_seen = 0
        self.frames_undecodable = 0
        self.error: BaseException | None = None
        self._notifier = can.Notifier(bus, [self._on_message], timeout=0.05)
        self._notifier.add_listener(_ErrorListener(self))

    # --- the reader thread --------------------------------------------------------------------
    def _on_message(self, m: can.Message) -> None:
        if m.is_error_frame or m.is_remote_frame or m.is_extended_id:
            return
        self.frames_seen += 1
        try:
            node, msg = wire.decode(m.arbitration_id, bytes(m.data))
        except wire.WireError:
            self.frames_undecodable += 1      # not ours, or corrupted: a tool books what it can read
            return
        t = self.clock()
        s = Sample(m.timestamp, node, msg)
        for st in list(self._streams):
            st._offer(s)
        if isinstance(msg, Heartbeat):
            with self._cv:
                b = self._nodes[node]
                b.heartbeat, b.hb_time = msg, t
                b.boots += msg.hb_state == DriverState.BOOT
                self._cv.notify_all()
        elif isinstance(msg, Emcy):
            with self._cv:
                self._nodes[node].emcy.append((t, msg))
                self._cv.notify_all()
        elif isinstance(msg, ParamResponse):
            with self._cv:
                self._responses.setdefault((node, msg.param_seq), []).append(msg)
                self._cv.notify_all()

    def _wait(self, done: Callable[[], object], timeout_s: float, what: Callable[[], DriveError]):
        deadline = self.clock() + timeout_s
        with self._cv:
            while True:
                if self.error is not None:
                    raise DriveError(None, f"the bus failed: {self.error}") from self.error
                got = done()
                if got:
                    return got
                left = deadline - self.clock()
                if left <= 0:
                    raise what()
                self._cv.wait(min(left, 0.05))

    # --- what the bus says ---------------------------------------------------------------------
    def send_raw(self, can_id: int, data: bytes, fd: bool) -> None:
        """One frame on the bus (CAN FD with bit-rate switch, as the DBC has them); can.CanError
        when the bus refuses it within 0.5 s."""
        self.bus.send(can.Message(arbitration_id=can_id, data=data, is_fd=fd, bitrate_switch=fd,
                                  is_extended_id=False), timeout=0.5)

    def send(self, msg: wire.WireMessage, node: int | None = None) -> None:
        f = wire.encode(msg, node)
        target = node if node is not None else getattr(msg, "nmt_node", None)
        try:
            try:
                self.send_raw(f.can_id, f.data, f.is_fd)
            except AuthError:
                # an authenticated bus (host/canbus/auth.py) seals a request with the session of
                # the drive's last HEARTBEAT: a command right after the network opened waits for one
                if not target:
                    raise
                self._wait(lambda: self.info(target) is not None, 1.0, lambda: DriveError(
                    target, "no authenticated HEARTBEAT within 1 s: the drive's session is not known"))
                self.send_raw(f.can_id, f.data, f.is_fd)
        except can.CanError as e:
            raise DriveError(target, f"sending {msg.DBC_NAME} failed: {e}") from e
        except AuthError as e:
            raise DriveError(target, f"cannot authenticate {msg.DBC_NAME}: {e}") from e

    def auth_note(self, node: int) -> str:
        """On an authenticated bus (host/canbus/auth.py's AuthenticatedBus): how many of the
        node's HEARTBEATs failed their MAC, "" when none did or the bus is not authenticated."""
        auth = getattr(self.bus, "auth", None)
        n = 0 if auth is None else auth.rejected.get(wire.can_id(wire.Heartbeat, node), 0)
        return (f"; {n} of its HEARTBEATs failed authentication (the keyring of another robot, or not this "
                f"drive's key?)") if n else ""

    def nodes_seen(self) -> list[int]:
        with self._cv:
            return sorted(n for n, b in self._nodes.items() if b.heartbeat is not None)

    def info(self, node: int) -> DriveInfo | None:
        with self._cv:
            b = self._nodes.get(node)
            if b is None or b.heartbeat is None:
                return None
            hb, age = b.heartbeat, self.clock() - b.hb_time
        return DriveInfo(node, hb.hb_state, hb.hb_error_code, error_name(hb.hb_error_code), hb.hb_param_crc32,
                         hb.hb_uptime_s, hb.hb_cycle_index, age)

    def scan(self, window_s: float = SCAN_WINDOW_S) -> list[DriveInfo]:
        """Every drive whose HEARTBEAT arrives within `window_s` (a drive sends one every 100 ms),
        by node id. DriveError if the bus failed meanwhile (not an empty bus)."""
        t0 = self.clock()
        time.sleep(max(0.0, window_s - (self.clock() - t0)))
        if self.error is not None:
            raise DriveError(None, f"the bus failed: {self.error}")
        out = []
        for n in self.nodes_seen():
            i = self.info(n)
            if i is not None and i.age_s <= window_s:
                out.append(i)
        return out

    def stream(self, types: Iterable[type] = (wire.TelemetryStep, wire.Telemetry, wire.Trace, Heartbeat, Emcy),
               nodes: Iterable[int] | None = None, maxlen: int = 100_000) -> Stream:
        """Every frame of `types` (from `nodes`, None: all) from now on, in order. DriveError for a
        type this network does not listen to (open it with `listen=` including it)."""
        types = tuple(types)
        if self.listen is not None:
            deaf = [t.DBC_NAME for t in types if t not in self.listen]
            if deaf:
                raise DriveError(None, f"this network does not listen to {', '.join(deaf)}: open it with "
                                       f"listen= including them (or None: every frame)")
        s = Stream(types, None if nodes is None else frozenset(nodes), maxlen)
        s.net_error = lambda: self.error
        self._streams.append(s)
        return s

    def close_stream(self, s: Stream) -> None:
        if s in self._streams:
            self._streams.remove(s)
        s.closed = True

    def commander(self, nodes: Iterable[int], grouped: bool = True) -> "Commander":
        """The bus master's cycle for `nodes` from this network (layout 2: one CYCLE per group;
        layout 1: SETPOINT per node and SYNC): what steps started lockstep drives."""
        return Commander(self, tuple(nodes), grouped)

    def drive(self, node: int, timeout_s: float = 1.0) -> "Drive":
        """The drive of `node`, once its HEARTBEAT is seen (NoDrive after timeout_s)."""
        wire.check_node(node)
        d = Drive(self, node)
        d.heartbeat(timeout_s=timeout_s, fresh=False)
        return d

    def next_seq(self) -> int:
        self._seq = (self._seq + 1) % 256
        return self._seq

    def close(self) -> None:
        self._notifier.stop(timeout=1.0)
        if self.own_bus:
            self.bus.shutdown()

    def __enter__(self) -> "DriveNetwork":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


class _ErrorListener(can.Listener):
    """A bus that fails under the reader (the interface went away) fails every wait at once."""

    def __init__(self, net: DriveNetwork) -> None:
        self.net = net

    def on_message_received(self, msg: can.Message) -> None:
        pass

    def on_error(self, exc: Exception) -> None:
        with self.net._cv:
            self.net.error = exc
            self.net._cv.notify_all()


_NMT_TARGET = {NmtCommand.START: DriverState.OPERATIONAL, NmtCommand.STOP: DriverState.PRE_OPERATIONAL,
               NmtCommand.ENTER_PRE_OPERATIONAL: DriverState.PRE_OPERATIONAL,
               NmtCommand.RESET_NODE: DriverState.PRE_OPERATIONAL, NmtCommand.RESET_FAULT: DriverState.PRE_OPERATIONAL}


class Drive:
    """One drive on a DriveNetwork: its state, its parameters by name, NMT, its faults."""

    def __init__(self, net: DriveNetwork, node: int) -> None:
        self.net, self.node = net, node

    # --- state -------------------------------------------------------------------------------
    def heartbeat(self, timeout_s: float = 1.0, fresh: bool = True) -> DriveInfo:
        """The drive's last HEARTBEAT; `fresh`: one received after this call. NoDrive if none comes."""
        t0 = self.net.clock()
        book = self.net._nodes

        def seen():
            b = book.get(self.node)
            return b is not None and b.heartbeat is not None and (not fresh or b.hb_time >= t0)

        self.net._wait(seen, timeout_s, lambda: NoDrive(
            self.node, f"no HEARTBEAT within {timeout_s:g} s: no drive with this id on the bus, or it is silent"
                       + self.net.auth_note(self.node)))
        info = self.net.info(self.node)
        assert info is not None
        return info

    @property
    def state(self) -> DriverState:
        return self.heartbeat(fresh=False).state

    def last_emcy(self) -> Emcy | None:
        with self.net._cv:
            e = self.net._nodes[self.node].emcy
            return e[-1][1] if e else None

    def emcy_text(self, e: Emcy | None) -> str:
        if e is None:
            return "none seen"
        return f"{e.emcy_error_code} {error_name(e.emcy_error_code)} (detail 0x{e.emcy_detail:X}, in {e.emcy_state.name})"

    def wait_state(self, state: DriverState, timeout_s: float = 2.0) -> DriveInfo:
        def there():
            b = self.net._nodes.get(self.node)
            return b is not None and b.heartbeat is not None and b.heartbeat.hb_state == state

        def what() -> DriveError:
            i = self.net.info(self.node)
            if i is None:
                return NoDrive(self.node, f"no HEARTBEAT while waiting {timeout_s:g} s for {state.name}")
            if i.state == DriverState.FAULT:
                return DriveFaulted(self.node, i.error_code, i.error_name, self.emcy_text(self.last_emcy()))
            why = f", error {i.error_code} {i.error_name}" if i.error_code else ""
            return DriveTimeout(self.node, f"still {i.state.name} after {timeout_s:g} s, waited for {state.name}{why} "
                                           f"(last EMCY: {self.emcy_text(self.last_emcy())})")

        self.net._wait(there, timeout_s, what)
        return self.net.info(self.node)

    def nmt(self, command: NmtCommand, timeout_s: float = 2.0) -> DriveInfo:
        """Send NMT `command` to this drive and wait for the state it leads to."""
        n_emcy = len(self.net._nodes[self.node].emcy)
        boots = self.net._nodes[self.node].boots
        self.net.send(wire.Nmt(command, self.node))
        target = _NMT_TARGET[command]
        if command == NmtCommand.START:
            try:
                return self.wait_state(target, timeout_s)
            except DriveTimeout as e:
                with self.net._cv:
                    new = self.net._nodes[self.node].emcy[n_emcy:]
                if new:
                    raise DriveRefused(self.node, f"START refused: EMCY {self.emcy_text(new[-1][1])}") from e
                raise
        if command == NmtCommand.RESET_NODE:
            # done once the drive has booted again (HEARTBEAT BOOT, then PRE_OPERATIONAL with the
            # stored block), not at the PRE_OPERATIONAL it reported before the command
            self.net._wait(lambda: self.net._nodes[self.node].boots > boots, timeout_s, lambda: DriveTimeout(
                self.node, f"no HEARTBEAT BOOT within {timeout_s:g} s of RESET_NODE"))
        return self.wait_state(target, timeout_s)

    def clear_fault(self, timeout_s: float = 2.0) -> DriveInfo:
        return self.nmt(NmtCommand.RESET_FAULT, timeout_s)

    # --- parameters ----------------------------------------------------------------------------
    def _request(self, op: ParamOp, index: int, value_micro: int = 0, timeout_s: float = 1.0) -> ParamResponse:
        with self.net._req_lock:
            seq = self.net.next_seq()
            key = (self.node, seq)
            with self.net._cv:
                self.net._responses.pop(key, None)
                n_emcy = len(self.net._nodes[self.node].emcy)
            self.net.send(ParamRequest(op, index, value_micro, seq), self.node)

            def answered():
                # another tool's request may have used this seq: its answer is for another op/index
                for r in self.net._responses.get(key, ()):
                    if r.param_op == op and (op in (ParamOp.STORE, ParamOp.RESTORE_DEFAULTS) or r.param_index == index):
                        return r
                return None

            name = PARAM_TABLE[index].name if 0 <= index < len(PARAM_TABLE) else f"index {index}"
            r = self.net._wait(answered, timeout_s, lambda: DriveTimeout(
                self.node, f"no PARAM_RESPONSE to {op.name} {name} within {timeout_s:g} s"))
        if r.param_status != ParamStatus.OK:
            why = ""
            if r.param_status == ParamStatus.WRONG_STATE:
                why = f": the drive is {self.state.name}; parameters change in PRE_OPERATIONAL only"
            with self.net._cv:
                # a refused derived check sends its EMCY before the response (one reader: booked first)
                new = self.net._nodes[self.node].emcy[n_emcy:]
            if r.param_status == ParamStatus.OUT_OF_RANGE and new:
                why = f": {self.emcy_text(new[-1][1])}"
            elif r.param_status == ParamStatus.OUT_OF_RANGE and 0 <= index < len(PARAM_TABLE):
                why = f": the drive's range is {P.range_text(PARAM_TABLE[index])}"
            raise DriveRefused(self.node, f"{op.name} {name}: {r.param_status.name}{why}", r.param_status.name)
        return r

    def read(self, name: str | int, timeout_s: float = 1.0) -> P.ParamValue:
        p = P.spec(name)
        return P.ParamValue(p, self._request(ParamOp.READ, p.index, timeout_s=timeout_s).param_value_micro)

    def write(self, name: str | int, value, timeout_s: float = 1.0) -> P.ParamValue:
        """Write one parameter (in its unit); checked against its range before anything is sent.
        Returns what the drive holds afterwards."""
        p = P.spec(name)
        micro = P.to_micro(p, value)
        return P.ParamValue(p, self._request(ParamOp.WRITE, p.index, micro, timeout_s).param_value_micro)

    def dump(self) -> dict[str, P.ParamValue]:
        return {p.name: self.read(p.index) for p in PARAM_TABLE}

    def load(self, values: Mapping[str, int] | str | Path) -> dict[str, P.ParamValue]:
        """Write a parameter file (host.drive.params.load_file) or a name -> micro-units mapping;
        every value is checked before the first is sent. Then the block's CRC is checked."""
        micro = P.load_file(values) if isinstance(values, (str, Path)) else dict(values)
        for name, m in micro.items():               # every value checked before the first is sent
            p = P.spec(name)
            if not p.min_micro <= m <= p.max_micro:
                raise P.ParameterError(f"{name}: {P.ParamValue(p, m).text()} is outside {P.range_text(p)}")
            if p.integer and m % P.MICRO:
                raise P.ParameterError(f"{name}: {m / P.MICRO!r} is not an integer")
        # the drive checks each write against the whole held block (theta_min < theta_max, the
        # derived formats): a value refused now may be accepted once the others are in, so the
        # refused ones are written again after the rest until a pass changes nothing
        out: dict[str, P.ParamValue] = {}
        pending = dict(micro)
        while pending:
            refused: dict[str, DriveRefused] = {}
            for name, m in pending.items():
                p = P.spec(name)
                try:
                    out[name] = P.ParamValue(p, self._request(ParamOp.WRITE, p.index, m).param_value_micro)
                except DriveRefused as e:
                    if e.status != ParamStatus.OUT_OF_RANGE.name:
                        raise
                    refused[name] = e
            if len(refused) == len(pending):
                left = "; ".join(str(e) for e in refused.values())
                raise DriveRefused(self.node, f"the block does not load as a whole: {len(out)} of {len(micro)} "
                                              f"written, refused: {left}", ParamStatus.OUT_OF_RANGE.name)
            pending = {n: micro[n] for n in refused}
        self.check_crc()
        return out

    def store(self, timeout_s: float = STORE_TIMEOUT_S) -> int:
        """STORE the held block in the drive's storage; returns its CRC-32."""
        return self._request(ParamOp.STORE, 0, 0, timeout_s).param_value_micro & 0xFFFFFFFF

    def restore_defaults(self) -> int:
        """The factory block becomes the held block (volatile until store()); returns its CRC-32."""
        return self._request(ParamOp.RESTORE_DEFAULTS, 0).param_value_micro & 0xFFFFFFFF

    def check_crc(self, timeout_s: float = 1.0) -> int:
        """Read the whole block back and check its CRC-32 against the drive's HEARTBEAT (a fresh
        one: the drive sends one at once when its block changes). DriveError if they differ."""
        values = [self._request(ParamOp.READ, p.index).param_value_micro for p in PARAM_TABLE]
        want = block_crc32(values)
        deadline = self.net.clock() + timeout_s
        while True:
            got = self.heartbeat(timeout_s=timeout_s).param_crc32
            if got == want:
                return want
            if self.net.clock() > deadline:
                raise DriveError(self.node, f"HEARTBEAT reports parameter CRC 0x{got:08X}, the block read back has "
                                            f"0x{want:08X}: the drive's block changed meanwhile (another tool?)")

    def raise_if_faulted(self) -> None:
        i = self.heartbeat(fresh=False)
        if i.state == DriverState.FAULT:
            raise DriveFaulted(self.node, i.error_code, i.error_name, self.emcy_text(self.last_emcy()))


@dataclass(frozen=True)
class JointSetpoint:
    """One joint's references for one cycle, in their units (the wire's resolution: SETPOINT's)."""
    pos_ref_rad: float = 0.0
    vel_ref_rad_s: float = 0.0
    tau_ff_nm: float = 0.0
    mode: Mode = Mode.PD


class Commander:
    """The bus master's cycle from a tool: `send(k, {node: JointSetpoint})` puts period k's frames on
    the bus (the E2E counter kept here), each value checked against its signal's range first
    (ParameterError naming it). Lockstep drives step on it; a robot has one master: a tool that
    commands beside a running one fights it (the drives see two streams: E2E errors)."""

    _FIELDS = ("pos_ref_rad", "vel_ref_rad_s", "tau_ff_nm")

    def __init__(self, net: DriveNetwork, nodes: tuple[int, ...], grouped: bool) -> None:
        for n in nodes:
            wire.check_node(n)
        self.net, self.nodes, self.grouped = net, nodes, grouped
        self._master = BusMaster(_SendOnly(net), nodes, grouped=grouped)
        self._lsb = {f: dbc.lsb_per_unit("SETPOINT", f) for f in self._FIELDS}
        self._range = {f: dbc.physical_range("SETPOINT", f) for f in self._FIELDS}

    def raw(self, sp: JointSetpoint, node: int) -> tuple[int, int, int, int]:
        for f in self._FIELDS:
            v, (lo, hi) = getattr(sp, f), self._range[f]
            if not (isinstance(v, (int, float)) and lo <= v <= hi):
                raise P.ParameterError(f"node {node}: {f} {v!r} is outside the wire's range [{lo:g}, {hi:g}]")
        return (round(sp.pos_ref_rad * self._lsb["pos_ref_rad"]), round(sp.vel_ref_rad_s * self._lsb["vel_ref_rad_s"]),
                round(sp.tau_ff_nm * self._lsb["tau_ff_nm"]), int(Mode(sp.mode)))

    def send(self, k: int, setpoints: Mapping[int, JointSetpoint]) -> None:
        missing = [n for n in self.nodes if n not in setpoints]
        if missing:
            raise P.ParameterError(f"cycle {k}: no setpoint for node(s) {missing}")
        raw = [self.raw(setpoints[n], n) for n in self.nodes]
        if not self._master.send_period(k, raw, sync=True):
            raise DriveError(None, f"cycle {k}: the bus refused a frame of the cycle")


class _SendOnly:
    """A Transport that sends through the network's bus and receives nothing (the network's reader
    has every frame)."""

    def __init__(self, net: DriveNetwork) -> None:
        self.net = net

    def send(self, can_id: int, data: bytes, fd: bool) -> None:
        try:
            self.net.send_raw(can_id, data, fd)
        except can.CanError as e:
            raise OSError(str(e)) from e        # a Transport's refusal: the master counts it lost

    def recv(self, timeout_s: float | None):
        return None

    def close(self) -> None:
        return None                # the network's bus, closed with the network
