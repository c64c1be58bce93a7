"""The plant's side of the CAN bus (python-can, socketcan, CAN FD), and the host's handles on the
drivers (NMT, parameters, heartbeat). Skeleton of issue 4 item 3: the rig builds on this.

    with open_bus("vcan0") as bus:
        link = DriverLink(bus)
        link.wait_state(1, DriverState.PRE_OPERATIONAL)
        link.nmt(NmtCommand.START, 1); link.wait_state(1, DriverState.OPERATIONAL)
        plant = PlantNode(bus, nodes=[1, 2])
        torques = plant.lockstep_cycle(k, {1: c1, 2: c2}, {1: sp1, 2: sp2})

Lockstep period k on the bus (ARCHITECTURE.md "Timing of one control period"): the plant sends
ENCODER(k) per joint, the host SETPOINT(k) per joint, then SYNC(k); each driver runs one step and
answers TORQUE(k). The plant applies u_k from period k+d on (d = actuation_delay_periods), as the
in-process loop does. Errors are exceptions (NodeError, TimeoutError); nothing here exits.

CLI (inside a bus: python -m host.bus -- python -m sim_plant.node lockstep --help):
    python -m sim_plant.node lockstep [--nodes 1 2] [--cycles 2000] [--iface vcan0]
starts joint_fw per node, configures them over CAN, runs the plant in lockstep holding the start
pose with PD, and prints cycles/s, frames per cycle and the final state as JSON.
"""
from __future__ import annotations

import argparse
import collections
import json
import math
import os
import signal
import socket
import struct
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Iterable, Mapping, Sequence

import can

from host import wire
from host.wire import (DriverState, Emcy, Encoder, Heartbeat, NmtCommand, ParamOp, ParamRequest,
                       ParamResponse, ParamStatus, Setpoint, Sync, Torque, WireError)

REPO = Path(__file__).resolve().parent.parent
JOINT_FW = REPO / "firmware" / "build" / "linux" / "joint_fw"


class NodeError(RuntimeError):
    """A driver answered with an error (EMCY, a rejected parameter) or broke the protocol."""


def open_bus(iface: str | None = None, nodes: Iterable[int] | None = None) -> can.BusABC:
    """python-can socketcan Bus with CAN FD on; with `nodes`, kernel filters pass only the drivers'
    frames of those nodes (TORQUE, TELEMETRY, HEARTBEAT, EMCY, PARAM_RESPONSE)."""
    iface = iface or os.environ.get("FLEXJOINT_IFACE", "vcan0")
    filters = None
    if nodes is not None:
        filters = [{"can_id": wire.can_id(t, n), "can_mask": 0x7FF, "extended": False}
                   for n in nodes for t in (Torque, wire.Telemetry, Heartbeat, Emcy, ParamResponse)]
    return can.Bus(interface="socketcan", channel=iface, fd=True, can_filters=filters)


def send(bus: can.BusABC, msg: wire.WireMessage, node: int | None = None) -> None:
    f = wire.encode(msg, node)
    bus.send(can.Message(arbitration_id=f.can_id, data=f.data, is_extended_id=False,
                         is_fd=f.is_fd, bitrate_switch=f.brs))


def recv(bus: can.BusABC, timeout_s: float) -> tuple[int | None, wire.WireMessage] | None:
    """The next flexjoint frame, decoded; None on timeout. Frames that are not ours are skipped."""
    deadline = time.monotonic() + timeout_s
    while True:
        left = deadline - time.monotonic()
        m = bus.recv(max(left, 0.0))
        if m is None:
            return None
        if m.is_error_frame or m.is_remote_frame or m.is_extended_id:
            continue
        try:
            return wire.decode(m.arbitration_id, bytes(m.data))
        except WireError:
            if left <= 0:
                return None
            continue


class DriverLink:
    """The host's view of the drivers: NMT, parameters, the last heartbeat of each node."""

    def __init__(self, bus: can.BusABC) -> None:
        self.bus = bus
        self.state: dict[int, DriverState] = {}
        self.last_error: dict[int, int] = {}
        self.emcy: list[tuple[int, Emcy]] = []
        self._seq = 0

    def _note(self, got) -> None:
        node, msg = got
        if isinstance(msg, Heartbeat):
            self.state[node] = msg.hb_state
            self.last_error[node] = msg.hb_error_code
        elif isinstance(msg, Emcy):
            self.emcy.append((node, msg))

    def nmt(self, command: NmtCommand, node: int = 0) -> None:
        send(self.bus, wire.Nmt(command, node))

    def wait_state(self, node: int, state: DriverState, timeout_s: float = 5.0, check=None) -> None:
        """Wait for `node`'s heartbeat to report `state`; `check()` (if given) is called meanwhile
        and may raise, e.g. when the driver process has exited."""
        deadline = time.monotonic() + timeout_s
        while self.state.get(node) != state:
            if check is not None:
                check()
            left = deadline - time.monotonic()
            if left <= 0:
                raise TimeoutError(f"node {node}: state {self.state.get(node)!r}, waited for {state.name} "
                                   f"{timeout_s} s (EMCY: {self.emcy})")
            got = recv(self.bus, min(left, 0.1))
            if got is not None:
                self._note(got)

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


class PlantNode:
    """Lockstep exchange of one control period for the joints `nodes` (node i drives joint i)."""

    def __init__(self, bus: can.BusABC, nodes: Sequence[int]) -> None:
        self.bus = bus
        self.nodes = list(nodes)
        self._ctr = collections.defaultdict(int)
        self.frames_sent = 0
        self.frames_received = 0

    def _counter(self, key) -> int:
        c = self._ctr[key]
        self._ctr[key] = 0 if c >= wire.E2E_COUNTER_MAX else c + 1
        return c

    def lockstep_cycle(self, k: int, counts: Mapping[int, int], setpoints: Mapping[int, Setpoint] | None,
                       timeout_s: float = 1.0) -> dict[int, Torque]:
        """Send ENCODER(k) (and SETPOINT(k) if given) per node, then SYNC(k); return TORQUE(k) of
        every node. TimeoutError names the nodes that did not answer."""
        k16 = k & 0xFFFF
        for n in self.nodes:
            send(self.bus, Encoder(int(counts[n]), k16, self._counter(("enc", n))), n)
        if setpoints is not None:
            for n in self.nodes:
                sp = setpoints[n]
                send(self.bus, Setpoint(sp.pos_ref_rad, sp.vel_ref_rad_s, sp.tau_ff_nm, sp.mode, k16,
                                        self._counter(("sp", n))), n)
        send(self.bus, Sync(k & 0xFFFFFFFF, self._counter("sync")))
        self.frames_sent += len(self.nodes) * (2 if setpoints is not None else 1) + 1
        got: dict[int, Torque] = {}
        deadline = time.monotonic() + timeout_s
        while len(got) < len(self.nodes):
            left = deadline - time.monotonic()
            r = recv(self.bus, left) if left > 0 else None
            if r is None:
                missing = sorted(set(self.nodes) - set(got))
                raise TimeoutError(f"cycle {k}: no TORQUE from node(s) {missing} within {timeout_s} s")
            n, msg = r
            self.frames_received += 1
            if isinstance(msg, Torque) and n in self.nodes and msg.cycle_index_lo == k16:
                got[n] = msg
            elif isinstance(msg, Emcy):
                raise NodeError(f"cycle {k}: EMCY from node {n}: {msg}")
        return got


# ---------------------------------------------------------------------------------------------
# the fast path: Python's own AF_CAN raw socket and wire.pack_raw/unpack_raw (raw Q-format ints).
# Measured inside UML on this machine, two joint_fw processes and the plant in lockstep: python-can
# send/recv with cantools' encoding ~240 cycles/s, this path ~1,600 cycles/s.

_CANFD = struct.Struct("=IBBBB64s")      # struct canfd_frame
_CAN = struct.Struct("=IBBBB8s")         # struct can_frame
CANFD_BRS = 0x01
_EFF_RTR_ERR = 0x80000000 | 0x40000000 | 0x20000000


RCVTIMEO_STEP_S = 0.05


class RawCanBus:
    """A raw SocketCAN socket with CAN FD frames and kernel filters for exactly `rx_ids`."""

    def __init__(self, iface: str, rx_ids: Iterable[int]) -> None:
        self.sock = socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW)
        try:
            self.sock.setsockopt(socket.SOL_CAN_RAW, socket.CAN_RAW_FD_FRAMES, 1)
            ids = list(rx_ids)
            filt = b"".join(struct.pack("=II", i, 0x7FF | 0x80000000 | 0x40000000) for i in ids)
            self.sock.setsockopt(socket.SOL_CAN_RAW, socket.CAN_RAW_FILTER, filt)
            self.sock.bind((iface,))
        except OSError:
            self.sock.close()
            raise
        self.sock.settimeout(None)          # blocking: the timeout is the kernel's (SO_RCVTIMEO)
        self._rcvtimeo_s: float | None = None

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
                step = None if timeout_s is None else RCVTIMEO_STEP_S * math.ceil(timeout_s / RCVTIMEO_STEP_S)
                if step != self._rcvtimeo_s:
                    sec, usec = (0, 0) if step is None else (int(step), int(round((step % 1.0) * 1e6)))
                    self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVTIMEO, struct.pack("ll", sec, usec))
                    self._rcvtimeo_s = step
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


class FastPlantNode:
    """PlantNode's lockstep period on the fast path, in the wire's raw units (= the core's Q
    formats): counts, pos_ref Q24, vel_ref Q18, tau_ff Q16 in; tau_cmd Q16 out per node.

    What comes back is checked as the drivers check what they get: a TORQUE frame with a wrong
    length or E2E CRC is never applied as torque (counted in `torque_rejects`). EMCY and HEARTBEAT
    frames of the nodes are recorded (`emcy`, `hb_state`, `hb_time`), not raised: a driver in
    fault still answers every SYNC with torque 0, and the rig decides what a fault means.

    `injector` (optional, host/faults.py) sees the frames of each period before they go out and
    returns what actually goes on the wire: it may drop, hold back, duplicate or corrupt frames.
    The plant waits for TORQUE(k) only if SYNC(k) went out intact (a driver cannot answer a SYNC
    it never got): otherwise the last torques are held, as a drive's latched command is."""

    def __init__(self, iface: str, nodes: Sequence[int], injector=None) -> None:
        self.nodes = list(nodes)
        self._tq_id = {wire.can_id(Torque, n): n for n in self.nodes}
        self._emcy_id = {wire.can_id(Emcy, n): n for n in self.nodes}
        self._hb_id = {wire.can_id(Heartbeat, n): n for n in self.nodes}
        self._tm_id = {wire.can_id(wire.Telemetry, n): n for n in self.nodes}
        self.bus = RawCanBus(iface, list(self._tq_id) + list(self._emcy_id) + list(self._hb_id)
                             + list(self._tm_id))
        self._enc_id = {n: wire.can_id(Encoder, n) for n in self.nodes}
        self._sp_id = {n: wire.can_id(Setpoint, n) for n in self.nodes}
        self._sync_id = wire.can_id(Sync)
        self._ctr = 0
        self.injector = injector
        self.frames_sent = 0          # cyclic frames put on the wire by this node
        self.frames_received = 0      # TORQUE frames received (checked or not)
        self.tx_failed = 0            # sends the socket refused (ENOBUFS): the frame is lost
        self.torque_rejects = 0       # TORQUE frames not applied: wrong length or CRC
        self.last_torque: dict[int, tuple[int, ...]] = {}
        self.tau_held: dict[int, int] = {n: 0 for n in self.nodes}
        self.emcy: list[dict] = []    # {"k", "node", "code", "state", "detail"}
        self.hb_state: dict[int, int] = {}
        self.hb_error: dict[int, int] = {}
        self.hb_time: dict[int, float] = {}
        self.telemetry: dict[int, tuple[int, ...]] = {}
        self.replied = True           # whether the last lockstep period waited for TORQUE

    def _send(self, cid: int, data: bytes) -> bool:
        try:
            self.bus.send(cid, data, True)
        except OSError:               # ENOBUFS under a flood: lost like a dropped frame
            self.tx_failed += 1
            return False
        self.frames_sent += 1
        return True

    def period_frames(self, k: int, counts: Sequence[int],
                      setpoints: Sequence[tuple[int, int, int, int]] | None, sync: bool = True
                      ) -> list[tuple[str, int | None, int, bytes]]:
        """The frames of period k in bus order: (stream, node, can_id, data); stream is
        "ENCODER", "SETPOINT" or "SYNC" (node None)."""
        k16, c = k & 0xFFFF, self._ctr
        self._ctr = 0 if c >= wire.E2E_COUNTER_MAX else c + 1
        frames = []
        for i, n in enumerate(self.nodes):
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

    def send_period(self, k: int, counts: Sequence[int],
                    setpoints: Sequence[tuple[int, int, int, int]] | None, sync: bool = True) -> bool:
        """Put period k's frames on the wire (through the injector); True if SYNC(k) went out intact."""
        frames = self.period_frames(k, counts, setpoints, sync)
        sync_frame = next(((cid, d) for s, _, cid, d in frames if s == "SYNC"), None)
        out = [(cid, d) for _, _, cid, d in frames] if self.injector is None else self.injector.period(k, frames)
        sync_ok = False
        for cid, d in out:
            if self._send(cid, d) and (cid, d) == sync_frame:
                sync_ok = True
        return sync_ok

    def _take(self, cid: int, data: bytes, k: int) -> tuple[int, tuple[int, ...]] | None:
        """Book one received frame; (node, TORQUE raw) for a TORQUE that passed the checks."""
        n = self._tq_id.get(cid)
        if n is not None:
            self.frames_received += 1
            try:
                raw = wire.unpack_raw("TORQUE", data, cid)   # (crc, ctr, tau_cmd, tau_obs, torsion, k_lo, sat)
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
                self.telemetry[self._tm_id[cid]] = wire.unpack_raw("TELEMETRY", data, cid)
        except (WireError, ValueError):
            pass        # a malformed status frame (a flood): nothing to book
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
                got[t[0]] = t[1][2]
                self.last_torque[t[0]] = t[1]
                self.tau_held[t[0]] = t[1][2]

    def lockstep_cycle_raw(self, k: int, counts: Sequence[int],
                           setpoints: Sequence[tuple[int, int, int, int]] | None,
                           timeout_s: float = 1.0) -> list[int]:
        """tau_cmd_q16 of each node (in `nodes` order) for period k. `setpoints[i]` =
        (pos_ref_q24, vel_ref_q18, tau_ff_q16, mode); None sends no SETPOINT. TimeoutError names
        the nodes that did not answer SYNC(k)."""
        k16 = k & 0xFFFF
        if self.injector is None:
            # the hot path of `make hil` (~1,000+ cycles/s inside UML): no frame list, no copies
            c = self._ctr
            self._ctr = 0 if c >= wire.E2E_COUNTER_MAX else c + 1
            pack, send = wire.pack_raw, self._send
            for i, n in enumerate(self.nodes):
                cid = self._enc_id[n]
                send(cid, pack("ENCODER", (0, c, int(counts[i]), k16), cid))
            if setpoints is not None:
                for i, n in enumerate(self.nodes):
                    pos, vel, tff, mode = setpoints[i]
                    cid = self._sp_id[n]
                    send(cid, pack("SETPOINT", (0, c, pos, tff, vel, mode, k16), cid))
            self.replied = send(self._sync_id, pack("SYNC", (0, c, k & 0xFFFFFFFF), self._sync_id))
        else:
            self.replied = self.send_period(k, counts, setpoints)
        if not self.replied:
            self.poll_torques(k)
            return [self.tau_held[n] for n in self.nodes]
        tau: dict[int, int] = {}
        # The clock is read only once a frame other than TORQUE arrived (a clock reading is a
        # ~30 us system call inside UML): until then each wait is timeout_s; from then on one
        # deadline bounds the cycle, so a live node's heartbeats cannot keep a dead node's wait open.
        deadline: float | None = None
        tq_id, recv = self._tq_id, self.bus.recv
        while len(tau) < len(self.nodes):
            got = recv(timeout_s if deadline is None else max(deadline - time.monotonic(), 0.0))
            if got is None:
                raise TimeoutError(f"cycle {k}: no TORQUE from node(s) "
                                   f"{sorted(set(self.nodes) - set(tau))} within {timeout_s} s")
            cid, data = got
            n = tq_id.get(cid)
            if n is None:
                self._take(cid, data, k)            # EMCY, HEARTBEAT, TELEMETRY: booked
                if deadline is None:
                    deadline = time.monotonic() + timeout_s
                continue
            self.frames_received += 1
            try:
                raw = wire.unpack_raw("TORQUE", data, cid)
            except WireError:                       # wrong length or CRC: never applied as torque
                self.torque_rejects += 1
                continue
            if raw[5] == k16:
                tau[n] = raw[2]
                self.last_torque[n] = raw
                self.tau_held[n] = raw[2]
        return [tau[n] for n in self.nodes]

    def close(self) -> None:
        self.bus.close()


# ---------------------------------------------------------------------------------------------
# parameter files for joint_fw

# Lockstep: the driver supervises SYNC in wall time (it steps only on SYNC). UML stalls the whole
# machine for up to ~0.2 s now and then, and the Python plant pauses too (GC, a slow cycle), so a
# lockstep run gets 2 s (2000 periods) before a missing SYNC is a fault; ENCODER and SETPOINT are
# counted per SYNC (deterministic), they keep the core's default.
LOCKSTEP_LIMITS = {"wd_sync_timeout_periods": 2000}


def params_file_text(p, limits: Mapping[str, float] | None = None) -> str:
    """joint_fw's --params file for one joint (a host.reference_controller.JointControlParams):
    'name value' lines, the values exactly the micro-units the in-process core gets. `limits`
    adds limit/watchdog fields (jointfw.h names, values in their units); the others keep the
    core's defaults."""
    from host.fw import LIMIT_FIELDS, to_micro
    from host.reference_controller import JointControlParams
    import dataclasses

    def line(name: str, m: int) -> str:
        sign = "-" if m < 0 else ""
        return f"{name} {sign}{abs(m) // 1_000_000}.{abs(m) % 1_000_000:06d}"

    lines = ["# joint_fw parameters (micro-unit exact), written by sim_plant.node.params_file_text"]
    for f in dataclasses.fields(JointControlParams):
        lines.append(line(f.name, to_micro(getattr(p, f.name), f.name)))
    for name, value in (limits or {}).items():
        if name not in LIMIT_FIELDS:
            raise ValueError(f"params_file_text: unknown limit {name!r} (one of {LIMIT_FIELDS})")
        lines.append(line(name, round(value * 1_000_000)))
    return "\n".join(lines) + "\n"


# ---------------------------------------------------------------------------------------------
# lockstep demo

def lockstep_demo(iface: str, nodes: Sequence[int], cycles: int, fw: Path = JOINT_FW,
                  progress=None) -> dict:
    """joint_fw per node + the real plant in lockstep holding the start pose with PD."""
    import numpy as np

    from host.reference_controller import load_joint_params
    from sim_plant.params import load_plant_params
    from sim_plant.plant import Plant

    if not fw.exists():
        raise FileNotFoundError(f"{fw} missing: make -C firmware/port/linux")
    jparams = load_joint_params()
    plant = Plant(load_plant_params(), q0_rad=np.radians([-90.0, 0.0]))
    # Compile the integrator before the drivers run: a first-call JIT pause inside the lockstep
    # loop would look like a dead bus.
    Plant(load_plant_params(), q0_rad=np.radians([-90.0, 0.0])).advance(np.zeros(2), 1e-3)
    delay = jparams[0].actuation_delay_periods
    procs: list[subprocess.Popen] = []
    with tempfile.TemporaryDirectory(prefix="flexjoint-node-") as tmp:
        try:
            for i, n in enumerate(nodes):
                pf = Path(tmp) / f"node{n}.params"
                pf.write_text(params_file_text(jparams[i], LOCKSTEP_LIMITS))
                procs.append(subprocess.Popen([str(fw), "--iface", iface, "--node", str(n), "--params", str(pf)],
                                              stdin=subprocess.DEVNULL, start_new_session=True))
            def alive() -> None:
                for n, p in zip(nodes, procs):
                    if p.poll() is not None:
                        raise NodeError(f"joint_fw node {n} exited with {p.returncode}")

            with open_bus(iface, nodes) as bus:
                link = DriverLink(bus)
                for n in nodes:
                    link.wait_state(n, DriverState.PRE_OPERATIONAL, check=alive)
                    link.param(n, ParamOp.READ, 19)          # tau_max_nm: the link answers
                link.nmt(NmtCommand.START)
                for n in nodes:
                    link.wait_state(n, DriverState.OPERATIONAL)
            # The python-can socket is closed before the loop: an open socket whose filters pass
            # TORQUE frames costs the kernel a copy of each: inside UML the rate fell to a third.
            counts0 = plant.encoder_counts()
            # hold the start pose: pos_ref = the angle the start count decodes to, in Q24
            hold = [(round(int(counts0[i]) * 2 * math.pi / 16384 * (1 << 24)), 0, 0, int(wire.Mode.PD))
                    for i in range(len(nodes))]
            applied = [np.zeros(2) for _ in range(delay)]
            pnode = FastPlantNode(iface, nodes)
            try:
                t0 = time.perf_counter()
                for k in range(cycles):
                    tq = pnode.lockstep_cycle_raw(k, plant.encoder_counts(), hold)
                    u = np.zeros(2)
                    for i in range(len(nodes)):
                        u[i] = tq[i] / 65536.0
                    applied.append(u)
                    plant.advance(applied.pop(0), 1e-3)
                    if progress is not None and (k + 1) % 1000 == 0:
                        progress(k + 1, time.perf_counter() - t0)
                elapsed = time.perf_counter() - t0
                pnode.bus.send(wire.can_id(wire.Nmt), wire.pack_raw("NMT", (int(NmtCommand.STOP), 0)), False)
            finally:
                pnode.close()
            frames = pnode.frames_sent + pnode.frames_received
        finally:
            for p in procs:
                if p.poll() is None:
                    p.send_signal(signal.SIGTERM)
            rcs = []
            for p in procs:
                try:
                    rcs.append(p.wait(5))
                except subprocess.TimeoutExpired:
                    p.kill()
                    rcs.append(p.wait())
    return {"cycles": cycles, "elapsed_s": elapsed, "cycles_per_s": cycles / elapsed,
            "frames_per_cycle": frames / cycles, "nodes": list(nodes),
            "joint_fw_exit": rcs, "final_counts": [int(x) for x in plant.encoder_counts()],
            "transport": os.environ.get("FLEXJOINT_BUS", "existing")}


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m sim_plant.node")
    sub = ap.add_subparsers(dest="cmd", required=True)
    ls = sub.add_parser("lockstep", help="joint_fw processes + the plant in lockstep (run inside a bus)")
    ls.add_argument("--iface", default=os.environ.get("FLEXJOINT_IFACE", "vcan0"))
    ls.add_argument("--nodes", type=int, nargs="+", default=[1, 2])
    ls.add_argument("--cycles", type=int, default=2000)
    ns = ap.parse_args(argv)
    if not 1 <= len(ns.nodes) <= 2:
        ap.error("--nodes: one or two nodes (the plant has two joints)")

    def progress(k, t):
        print(f"lockstep: {k} cycles, {k / t:.0f} cycles/s", file=sys.stderr, flush=True)

    try:
        res = lockstep_demo(ns.iface, ns.nodes, ns.cycles, progress=progress)
    except (TimeoutError, NodeError, FileNotFoundError, OSError) as e:
        print(f"sim_plant.node: {e}", file=sys.stderr)
        return 1
    print(json.dumps(res, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
