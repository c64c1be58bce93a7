"""The bus master of the robot's control bus: each control period's cycle out (layout 1: SETPOINT
per joint and SYNC; layout 2: one CYCLE per group of 3 joints with each slot's references), the
drives' TORQUE (and EMCY, HEARTBEAT, TELEMETRY) in, over an injected Transport. It holds the
trajectory's setpoints and feed-forward and nothing of the plant: the same master runs against the
simulated robot and a real one. The simulated robot's plant is another role, on the drives' plant
I/O link (host/hil/io_link.py): it puts each period's encoder counts there and applies the torque
each drive's board writes there.

Lockstep period k (ARCHITECTURE.md "Timing of one control period"): the plant's counts of k on
the I/O link, the master's SETPOINT(k) per joint then SYNC(k) (or CYCLE(k) per group); each drive
reads its count on its board, runs one step, writes its torque to its power stage (IO_TORQUE) and
answers TORQUE(k) (layout 2: TORQUE_SLIM(k), its step telemetry in TELEMETRY_STEP at the decimated
rate, booked in `step_telemetry`). The values are the wire's raw integers, which are the core's Q
formats (the DBC). The plant applies u_k from period k+d on (d = actuation_delay_periods), as the
in-process loop does (host/loop/closed_loop.py runs both).

Encoder over CAN (`counts=` given to a period): the master's cycle also carries the plant's counts
(ENCODER frames in layout 1, CYCLE's encoder slots in layout 2), as the simulation did before the
drives had boards. Who uses it: the fault suite's cases that inject on the ENCODER stream, the
PIL's layout-1 node sessions (beside its sessions on the robot's bus); and a bench drive whose
encoder is another node's (an encoder read by a test stand and forwarded on the bus), which is
what the mode models. A robot's master sends no count. (Identification records the drives' own
TRACE on the robot's bus: host/ident/experiments.py.)

Measured inside UML on this machine, two joint_fw processes and the plant in lockstep: python-can
send/recv with cantools' encoding ~240 cycles/s, RawCanBus with wire.pack_raw ~1,600 cycles/s.
"""
from __future__ import annotations

import time
from typing import NamedTuple, Sequence

from host.canbus import dbc, wire
from host.canbus.transport import RawCanBus, Transport
from host.canbus.wire import Emcy, Encoder, Heartbeat, Setpoint, Sync, Torque, TorqueSlim, WireError, WireRangeError

TM_DEADLINE_MISSES = wire.layout("TELEMETRY").signals.index("deadline_misses")
TM_LATE_MAX = wire.layout("TELEMETRY").signals.index("late_max_us")
# the layout's torque and telemetry frames; both telemetry frames have TELEMETRY's signals at the
# same indices
_TQ = {False: ("TORQUE", Torque), True: ("TORQUE_SLIM", TorqueSlim)}
_TM = {False: ("TELEMETRY", wire.Telemetry), True: ("TELEMETRY_STEP", wire.TelemetryStep)}
# TORQUE's raw indices of its signals and the scales of its values (DriverReply.of_torque reads
# layout 1's last_torque with them)
TQ_TAU, TQ_TAU_OBS, TQ_TORSION, TQ_K, TQ_SAT = (
    wire.layout("TORQUE").signals.index(s)
    for s in ("tau_cmd_nm", "tau_obs_nm", "torsion_est_deg", "cycle_index_lo", "saturated"))
Q_TORQUE = dbc.lsb_per_unit("TORQUE", "tau_cmd_nm")
Q_TAU_OBS = dbc.lsb_per_unit("TORQUE", "tau_obs_nm")
Q_TORSION = dbc.lsb_per_unit("TORQUE", "torsion_est_deg")
assert wire.layout("TELEMETRY_STEP").signals[:len(wire.layout("TELEMETRY").signals)] == wire.layout("TELEMETRY").signals
TS_K, TS_TAU_OBS, TS_TORSION = (wire.layout("TELEMETRY_STEP").signals.index(s)
                                for s in ("cycle_index_lo", "tau_obs_nm", "torsion_est_deg"))


class DriverReply(NamedTuple):
    """One driver's TORQUE(k) as the closed loop takes it: the wire's values in their units (exact:
    the scales are powers of two). A NamedTuple, not a frozen dataclass: it is built per joint and
    period on the lockstep loop's hot path, and constructs in about half the time."""
    tau_cmd_nm: float
    tau_obs_nm: float
    torsion_est_deg: float
    cycle_index_lo: int             # k mod 2^16 of the step that computed it
    saturated: bool

    @classmethod
    def of_torque(cls, raw: Sequence[int]) -> "DriverReply":
        """The reply of a TORQUE frame's raw values (wire.unpack_raw order, as `last_torque` holds
        them in layout 1; layout 2's TORQUE_SLIM carries no step telemetry and is not one)."""
        return cls(raw[TQ_TAU] / Q_TORQUE, raw[TQ_TAU_OBS] / Q_TAU_OBS, raw[TQ_TORSION] / Q_TORSION,
                   raw[TQ_K], bool(raw[TQ_SAT]))


class BusMaster:
    """The master's side of the bus: one control period's frames, in the wire's raw units (= the core's Q
    formats): pos_ref Q24, vel_ref Q18, tau_ff Q16 (and in encoder-over-CAN mode the counts) out;
    tau_cmd Q16 in per node.

    What comes back is checked as the drivers check what they get: a TORQUE frame with a wrong
    length or E2E CRC is never applied as torque (counted in `torque_rejects`). EMCY and HEARTBEAT
    frames of the nodes are recorded (`emcy`, `hb_state`, `hb_time`), not raised: a driver in
    fault still answers every SYNC with torque 0, and the rig decides what a fault means.

    `injector` (optional, host/hil/faults) sees the frames of each period before they go out and
    returns what actually goes on the wire: it may drop, hold back, duplicate or corrupt frames.
    The master waits for a node's TORQUE(k) only if its trigger (SYNC(k), or its group's CYCLE(k))
    went out intact (a driver cannot answer a SYNC it never got): otherwise that node's last torque
    is held, as a drive's latched command is, and the other groups' are still waited for."""

    def __init__(self, bus: Transport, nodes: Sequence[int], injector=None, grouped: bool = False) -> None:
        self.nodes = list(nodes)
        self.grouped = grouped        # layout 2: CYCLE per group, TORQUE_SLIM (firmware/dbc/README.md)
        self._groups = _GroupFrames(self.nodes) if grouped else None
        self._tq_name, tq_type = _TQ[grouped]
        self._tm_name, tm_type = _TM[grouped]
        tq_lay = wire.layout(self._tq_name)
        self._i_tau, self._i_k = tq_lay.signals.index("tau_cmd_nm"), tq_lay.signals.index("cycle_index_lo")
        self._k_mask = (1 << tq_lay.widths[self._i_k]) - 1   # k mod 2^16, or 2
        self._tq_id = {wire.can_id(tq_type, n): n for n in self.nodes}
        self._emcy_id = {wire.can_id(Emcy, n): n for n in self.nodes}
        self._hb_id = {wire.can_id(Heartbeat, n): n for n in self.nodes}
        self._tm_id = {wire.can_id(tm_type, n): n for n in self.nodes}
        self.bus = bus
        self._enc_id = {n: wire.can_id(Encoder, n) for n in self.nodes}
        self._sp_id = {n: wire.can_id(Setpoint, n) for n in self.nodes}
        self._sync_id = wire.can_id(Sync)
        self._ctr = 0
        self.injector = injector
        self.frames_sent = 0          # cyclic frames put on the wire by this node
        self.frames_received = 0      # TORQUE frames received (checked or not)
        self.tx_failed = 0            # sends the socket refused (ENOBUFS): the frame is lost
        self.torque_rejects = 0       # TORQUE frames not applied: wrong length or CRC
        self.status_rejects = 0       # EMCY/HEARTBEAT/TELEMETRY frames that did not decode
        self.last_torque: dict[int, tuple[int, ...]] = {}   # raw, per node; DriverReply.of_torque reads it
        self.tau_held: dict[int, int] = {n: 0 for n in self.nodes}
        self.emcy: list[dict] = []    # {"k", "node", "code", "state", "detail"}
        self.hb_state: dict[int, int] = {}
        self.hb_error: dict[int, int] = {}
        self.hb_time: dict[int, float] = {}
        self.telemetry: dict[int, tuple[int, ...]] = {}
        self.late_max_us: dict[int, int] = {}  # the worst TELEMETRY late_max_us of this run, per node
        # layout 2: every TELEMETRY_STEP's (k of the plant's period it arrived in, k_lo of its step,
        # tau_obs raw Q13, torsion raw Q20), per node
        self.step_telemetry: dict[int, list[tuple[int, int, int, int]]] = {n: [] for n in self.nodes}
        self.replied = True           # whether every node got the last lockstep period's trigger
        self.triggered: list[int] = self.nodes   # the nodes that got it, and were waited for

    def _next_counter(self) -> int:
        """The E2E counter of this period's frames (one per period, shared by all of them)."""
        c = self._ctr
        self._ctr = 0 if c >= wire.E2E_COUNTER_MAX else c + 1
        return c

    def _send(self, cid: int, data: bytes) -> bool:
        try:
            self.bus.send(cid, data, True)
        except OSError:               # ENOBUFS under a flood: lost like a dropped frame
            self.tx_failed += 1
            return False
        self.frames_sent += 1
        return True

    def period_frames(self, k: int, setpoints: Sequence[tuple[int, int, int, int]] | None,
                      sync: bool = True, counts: Sequence[int] | None = None
                      ) -> list[tuple[str, int | None, int, bytes]]:
        """The frames of period k in bus order: (stream, node, can_id, data); stream is
        "ENCODER" (encoder over CAN only), "SETPOINT" or "SYNC" (node None); grouped, "CYCLE"
        (node: the group)."""
        k16, c = k & 0xFFFF, self._next_counter()
        if self._groups is not None:
            return self._groups.frames(k, c, counts, setpoints, sync)
        frames = []
        for i, n in enumerate(self.nodes if counts is not None else ()):
            cid = self._enc_id[n]
            frames.append(("ENCODER", n, cid, wire.pack_raw("ENCODER", (0, c, int(counts[i]), k16), cid)))
        if setpoints is not None:
            for i, n in enumerate(self.nodes):
                pos, vel, tff, mode = setpoints[i]
                cid = self._sp_id[n]
                frames.append(("SETPOINT", n, cid, wire.pack_raw("SETPOINT", (0, c, pos, tff, vel, mode, k16), cid)))
        if sync:
            frames.append(("SYNC", None, self._sync_id, wire.pack_raw("SYNC", (0, c, k & 0xFFFFFFFF), self._sync_id)))
        return frames

    def send_period(self, k: int, setpoints: Sequence[tuple[int, int, int, int]] | None,
                    sync: bool = True, counts: Sequence[int] | None = None) -> bool:
        """Put period k's frames on the wire (through the injector); True if every node's trigger
        (SYNC(k), or its group's CYCLE(k)) went out intact. `triggered` names the nodes that got it."""
        frames = self.period_frames(k, setpoints, sync, counts)
        triggers = {(cid, d): (self.nodes if s == "SYNC" else self._groups.members(g))
                    for s, g, cid, d in frames if s in ("SYNC", "CYCLE")}
        out = [(cid, d) for _, _, cid, d in frames] if self.injector is None else self.injector.period(k, frames)
        got: set[int] = set()
        for cid, d in out:
            if self._send(cid, d) and (cid, d) in triggers:
                got.update(triggers[cid, d])
        self.triggered = [n for n in self.nodes if n in got]
        return len(self.triggered) == len(self.nodes)

    def _take(self, cid: int, data: bytes, k: int) -> tuple[int, tuple[int, ...]] | None:
        """Book one received frame; (node, TORQUE raw) for a TORQUE that passed the checks."""
        n = self._tq_id.get(cid)
        if n is not None:
            self.frames_received += 1
            try:
                raw = wire.unpack_raw(self._tq_name, data, cid)
            except WireError:                                # wrong length or CRC: never applied
                self.torque_rejects += 1
                return None
            return n, raw
        try:
            if cid in self._emcy_id:
                _, m = wire.decode(cid, data)
                self.emcy.append({"k": k, "node": self._emcy_id[cid], "code": int(m.emcy_error_code),
                                  "state": int(m.emcy_state), "detail": int(m.emcy_detail)})
            elif cid in self._hb_id:
                _, m = wire.decode(cid, data)
                n = self._hb_id[cid]
                self.hb_state[n], self.hb_error[n] = int(m.hb_state), int(m.hb_error_code)
                self.hb_time[n] = time.monotonic()
            elif cid in self._tm_id:
                n = self._tm_id[cid]
                self.telemetry[n] = raw = wire.unpack_raw(self._tm_name, data, cid)
                self.late_max_us[n] = max(self.late_max_us.get(n, 0), raw[TM_LATE_MAX])
                if self.grouped:
                    self.step_telemetry[n].append((k, raw[TS_K], raw[TS_TAU_OBS], raw[TS_TORSION]))
        except (WireError, ValueError):
            self.status_rejects += 1     # a malformed status frame (a flood): counted, not booked
        return None

    def poll_torques(self, k: int) -> dict[int, int]:
        """Every frame waiting, without blocking; the latest valid tau_cmd_q16 per node."""
        got: dict[int, int] = {}
        while True:
            r = self.bus.recv(0.0)
            if r is None:
                return got
            t = self._take(r[0], r[1], k)
            if t is not None:
                got[t[0]] = t[1][self._i_tau]
                self.last_torque[t[0]] = t[1]
                self.tau_held[t[0]] = t[1][self._i_tau]

    def lockstep_cycle_raw(self, k: int, setpoints: Sequence[tuple[int, int, int, int]] | None,
                           timeout_s: float = 1.0, counts: Sequence[int] | None = None) -> list[int]:
        """tau_cmd_q16 of each node (in `nodes` order) for period k. `setpoints[i]` =
        (pos_ref_q24, vel_ref_q18, tau_ff_q16, mode); None sends no SETPOINT. `counts`: encoder
        over CAN (module doc). TimeoutError names the nodes that did not answer SYNC(k)."""
        k16 = k & 0xFFFF
        k_tq = k & self._k_mask
        if self.injector is None and self._groups is None:
            # the hot path of `make hil` (~1,000+ cycles/s inside UML): no frame list, no copies
            c = self._next_counter()
            pack, send = wire.pack_raw, self._send
            for i, n in enumerate(self.nodes if counts is not None else ()):
                cid = self._enc_id[n]
                send(cid, pack("ENCODER", (0, c, int(counts[i]), k16), cid))
            if setpoints is not None:
                for i, n in enumerate(self.nodes):
                    pos, vel, tff, mode = setpoints[i]
                    cid = self._sp_id[n]
                    send(cid, pack("SETPOINT", (0, c, pos, tff, vel, mode, k16), cid))
            self.replied = send(self._sync_id, pack("SYNC", (0, c, k & 0xFFFFFFFF), self._sync_id))
            self.triggered = self.nodes if self.replied else []
        elif self.injector is None:
            # layout 2's hot path: the CYCLE frames; a group is waited on if its CYCLE went out
            c = self._next_counter()
            lost = [g for g, cid, data in self._groups.packed(k, c, counts, setpoints) if not self._send(cid, data)]
            self.replied = not lost
            self.triggered = self.nodes if not lost else [
                n for g, _, m in self._groups.groups if g not in lost for n in self._groups.members(g)]
        else:
            self.replied = self.send_period(k, setpoints, counts=counts)
        if not self.replied:
            # the nodes whose trigger was lost hold their last torque (a drive's latched command);
            # the others answer k and are waited for below (not polled here: a poll would book
            # their TORQUE(k) as held and the wait would never see it), so no group is given k-1's
            # torque for k
            waited = self.triggered
            if not waited:
                self.poll_torques(k)
                return [self.tau_held[n] for n in self.nodes]
        else:
            waited = self.nodes
        tau: dict[int, int] = {}
        # The clock is read only once a frame other than TORQUE arrived (a clock reading is a
        # ~30 us system call inside UML): until then each wait is timeout_s; from then on one
        # deadline bounds the cycle, so a live node's heartbeats cannot keep a dead node's wait open.
        # On a raw socket one recvmmsg takes the first frame and every one queued behind it.
        deadline: float | None = None
        tq_id, i_tau, i_k = self._tq_id, self._i_tau, self._i_k
        recv, recv_many = self.bus.recv, getattr(self.bus, "recv_many", None)
        batch = 2 * len(self.nodes) + 4
        while len(tau) < len(waited):
            wait = timeout_s if deadline is None else max(deadline - time.monotonic(), 0.0)
            if recv_many is not None:
                frames = recv_many(batch, wait)
            else:
                r = recv(wait)
                frames = () if r is None else (r,)
            if not frames:
                raise TimeoutError(f"cycle {k}: no TORQUE from node(s) "
                                   f"{sorted(set(waited) - set(tau))} within {timeout_s} s")
            for cid, data in frames:
                n = tq_id.get(cid)
                if n is None:
                    self._take(cid, data, k)            # EMCY, HEARTBEAT, TELEMETRY: booked
                    if deadline is None:
                        deadline = time.monotonic() + timeout_s
                    continue
                self.frames_received += 1
                try:
                    raw = wire.unpack_raw(self._tq_name, data, cid)
                except WireError:                       # wrong length or CRC: never applied as torque
                    self.torque_rejects += 1
                    continue
                if raw[i_k] == k_tq:
                    tau[n] = raw[i_tau]
                    self.last_torque[n] = raw
                    self.tau_held[n] = raw[i_tau]
        return [tau[n] if n in tau else self.tau_held[n] for n in self.nodes]

    def send_nmt(self, command: int, node: int | None = None) -> None:
        """An NMT command on the master's own transport (a paced run's STOP, sent while the stream
        still runs), to `node` or to each of the master's nodes in turn (None): one per drive, as an
        authenticated bus needs (a broadcast NMT carries no drive's MAC)."""
        for n in (self.nodes if node is None else [node]):
            self.bus.send(wire.can_id(wire.Nmt), wire.encode(wire.Nmt(command, n)).data, True)

    def close(self) -> None:
        self.bus.close()

    @staticmethod
    def rx_ids(nodes: Sequence[int], grouped: bool = False) -> list[int]:
        """The CAN ids the master listens to: the drivers' TORQUE, EMCY, HEARTBEAT and TELEMETRY
        (grouped: TORQUE_SLIM and TELEMETRY_STEP)."""
        return wire.can_ids((_TQ[grouped][1], Emcy, Heartbeat, _TM[grouped][1]), nodes)

    @classmethod
    def on_iface(cls, iface: str, nodes: Sequence[int], injector=None, grouped: bool = False) -> "BusMaster":
        """The bus master on SocketCAN's raw socket, kernel-filtered to rx_ids(nodes, grouped)."""
        return cls(RawCanBus(iface, cls.rx_ids(nodes, grouped)), nodes, injector, grouped)


class _GroupFrames:
    """Layout 2's frames of one period: per group one CYCLE (the bus master's: the SYNC of the
    group, each node's references, and in encoder-over-CAN mode its count, in its slot with its
    valid bits). The bit positions,
    widths and raw ranges are taken once from the DBC (wire.layout), and a frame is packed from
    its members' fields alone: wire.pack_raw's loop over all 21 signals of CYCLE was ~6 us of the
    lockstep loop's per-period Python (tests/test_wire_fast.py checks these bytes against
    cantools' encoding of the same CYCLE)."""

    def __init__(self, nodes: Sequence[int]) -> None:
        lay = wire.layout("CYCLE")
        self.length = lay.length

        def field(name: str) -> tuple[int, int, int, int, str]:
            j = lay.signals.index(name)
            return lay.starts[j], (1 << lay.widths[j]) - 1, lay.raw_min[j], lay.raw_max[j], name

        self.s_ctr, self.s_ev, self.s_spv, self.s_k = (field(n)[0] for n in ("e2e_counter", "enc_valid", "sp_valid", "cycle_index"))
        members: dict[int, list[tuple[int, int, tuple, tuple]]] = {}
        for i, n in enumerate(nodes):
            g, slot = wire.group_slot(n)
            # setpoints[i] is (pos_ref_q24, vel_ref_q18, tau_ff_q16, mode)
            sp = tuple(field(f"{name}_{slot}") for name in ("pos_ref_rad", "vel_ref_rad_s", "tau_ff_nm", "mode"))
            members.setdefault(g, []).append((i, 1 << (slot - 1), field(f"enc_count_{slot}"), sp))
        self.groups = [(g, wire.can_id(wire.Cycle, g), m) for g, m in members.items()]
        self._members = {g: [nodes[i] for i, *_ in m] for g, m in members.items()}

    def packed(self, k: int, c: int, counts: Sequence[int],
               setpoints: Sequence[Sequence[int]] | None) -> list[tuple[int, int, bytes]]:
        """(group, can_id, data) per group; without `setpoints` every sp_valid bit is clear, without
        `counts` (the drives read their own encoders) every enc_valid bit. WireRangeError for a
        value outside its signal's DBC range, as wire.pack_raw."""
        out = []
        head = (c << self.s_ctr) | ((k & 0xFFFFFFFF) << self.s_k)
        for g, cid, members in self.groups:
            word, ev, spv = head, 0, 0
            for i, bit, (es, em, elo, ehi, ename), sp in members:
                if counts is not None:
                    v = int(counts[i])
                    if not elo <= v <= ehi:
                        raise WireRangeError(f"CYCLE.{ename} raw {v} outside [{elo}, {ehi}]")
                    word |= (v & em) << es
                    ev |= bit
                if setpoints is not None:
                    for v, (st, m, lo, hi, name) in zip(setpoints[i], sp):
                        if not lo <= v <= hi:
                            raise WireRangeError(f"CYCLE.{name} raw {v} outside [{lo}, {hi}]")
                        word |= (v & m) << st
                    spv |= bit
            data = (word | (ev << self.s_ev) | (spv << self.s_spv)).to_bytes(self.length, "little")
            out.append((g, cid, bytes((wire.e2e_crc(cid, data),)) + data[1:]))
        return out

    def members(self, g: int) -> list[int]:
        """The nodes of group g."""
        return self._members[g]

    def frames(self, k: int, c: int, counts: Sequence[int],
               setpoints: Sequence[Sequence[int]] | None, sync: bool
               ) -> list[tuple[str, int | None, int, bytes]]:
        """No CYCLE at all without `sync` (the SYNC is the frame)."""
        if not sync:
            return []
        return [("CYCLE", g, cid, data) for g, cid, data in self.packed(k, c, counts, setpoints)]
