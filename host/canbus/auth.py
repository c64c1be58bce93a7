"""The host's side of the authenticated bus (issue 23; firmware/dbc/README.md "Authentication"):
which key and which freshness each frame takes, as the drives' node layer (firmware/node/
node_auth.c, node_keys.c) checks and seals them.

    keys = Keyring.generate([1, 2])            # or Keyring.load("robot.keys.toml")
    keys.write(path); keys.write_drive_file(node, path)   # the host's keyring, a drive's key file
    auth = HostAuth(keys)                      # one per host process and bus
    bus = AuthTransport(RawCanBus(...), auth)  # a Transport that seals what it sends, checks what it gets
    bus = AuthenticatedBus(can.Bus(...), auth) # the same over a python-can bus (host/drive)

    NMT, PARAM_REQUEST to drive N   the session key of N (from its HEARTBEAT's secoc_session and
                                    N's key), secoc_fresh = the next request count (above the
                                    HEARTBEAT's secoc_req_fresh and every one this host sent)
    NMT START                       also nmt_run_id = this run's id (HostAuth.run_id; a second
                                    START to a drive is a new run)
    CYCLE                           the run key (the robot's cycle key and run_id), freshness its
                                    cycle_index
    HEARTBEAT, EMCY from N          N's session key, secoc_fresh above the last one taken from N
                                    (a count per message); a HEARTBEAT of a higher session is a
                                    boot if its MAC holds, one of a lower session a replay (a
                                    drive's sessions only go up)
    TORQUE_SLIM from N              the run key, freshness the cycle index of the last CYCLE the
                                    drive verified (lockstep: the step's k; paced: one the master
                                    sent before), taken with the frame's secoc_fresh_lo, only ahead
                                    of N's last one in the run

What fails is dropped and counted (`HostAuth.rejected`, per CAN id); it never raises on receive.
What this host cannot seal (a request to a drive whose session it has not seen, a broadcast NMT, a
node without a key) raises AuthError: a drive would drop it.
"""
from __future__ import annotations

import os
import secrets
import stat
import threading
import time
import tomllib
from collections import Counter
from dataclasses import dataclass
from pathlib import Path
from typing import Iterable, Mapping

import can

from host.canbus import wire
from host.canbus.errors import AuthError, WireError
from host.canbus.secoc import KEY_BYTES, LABEL_RUN, LABEL_SESSION, Key, check, derive, seal
from host.canbus.transport import Transport

NMT_ID = wire.can_id(wire.Nmt)
_U32 = 0xFFFFFFFF


def _le32(d: bytes, at: int) -> int:
    return int.from_bytes(d[at:at + 4], "little")


def _le16(d: bytes, at: int) -> int:
    return int.from_bytes(d[at:at + 2], "little")


def _put32(d: bytes, at: int, v: int) -> bytes:
    return d[:at] + (v & _U32).to_bytes(4, "little") + d[at + 4:]


def _byte(name: str, signal: str) -> int:
    """The byte a 32-bit secoc field starts at, from the DBC (every one is byte-aligned)."""
    lay = wire.layout(name)
    start = lay.starts[lay.signals.index(signal)]
    if start % 8:
        raise AuthError(f"{name}.{signal} is not byte-aligned in the DBC")
    return start // 8


@dataclass(frozen=True)
class Keyring:
    """The robot's keys as the host keeps them: the cycle key (the master's and every drive's) and
    each drive's own. Never on the bus; a drive gets its two in a key file of its own."""
    cycle_key: bytes
    drive_keys: Mapping[int, bytes]

    def __post_init__(self) -> None:
        for name, k in (("cycle_key", self.cycle_key), *((f"drive {n}", k) for n, k in self.drive_keys.items())):
            if len(k) != KEY_BYTES:
                raise AuthError(f"keyring: {name} is {len(k)} bytes, an AES-128 key is {KEY_BYTES}")

    @classmethod
    def generate(cls, nodes: Iterable[int]) -> "Keyring":
        """Fresh random keys (the operating system's generator) for these nodes."""
        return cls(secrets.token_bytes(KEY_BYTES), {int(n): secrets.token_bytes(KEY_BYTES) for n in nodes})

    @classmethod
    def load(cls, path: str | Path) -> "Keyring":
        """A keyring file: `cycle_key = "HEX"` and a [drive_keys] table of `N = "HEX"` (32 hex
        digits each). AuthError naming the problem."""
        p = Path(path)
        try:
            mode = p.stat().st_mode
        except FileNotFoundError as e:
            raise AuthError(f"keyring {p}: no such file") from e
        if mode & (stat.S_IRWXG | stat.S_IRWXO):
            raise AuthError(f"keyring {p}: readable by others (mode {mode & 0o777:03o}): chmod 600 it")
        try:
            doc = tomllib.loads(p.read_text())
            drives = {int(n): bytes.fromhex(v) for n, v in doc.get("drive_keys", {}).items()}
            return cls(bytes.fromhex(doc["cycle_key"]), drives)
        except FileNotFoundError as e:
            raise AuthError(f"keyring {p}: no such file") from e
        except (KeyError, ValueError, TypeError, AttributeError, tomllib.TOMLDecodeError) as e:
            raise AuthError(f"keyring {p}: {e} (expected cycle_key = \"32 hex digits\" and a [drive_keys] "
                            f"table of N = \"32 hex digits\")") from e

    def write(self, path: str | Path) -> Path:
        """The keyring file, readable by its owner only."""
        lines = ["# flexjoint keyring: the robot's keys (host side). Never on the bus; keep it private.",
                 f'cycle_key = "{self.cycle_key.hex()}"', "", "[drive_keys]",
                 *(f'{n} = "{k.hex()}"' for n, k in sorted(self.drive_keys.items()))]
        return _write_private(Path(path), "\n".join(lines) + "\n")

    def write_drive_file(self, node: int, path: str | Path) -> Path:
        """Drive `node`'s key file (joint_fw --keys, firmware/port/linux/key_file.h)."""
        if node not in self.drive_keys:
            raise AuthError(f"keyring: no key for node {node}")
        return _write_private(Path(path), f"# flexjoint drive {node}: its keys (joint_fw --keys)\n"
                                          f"drive_key = {self.drive_keys[node].hex()}\n"
                                          f"cycle_key = {self.cycle_key.hex()}\n")


def _write_private(path: Path, text: str) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "w") as f:
        f.write(text)
    os.chmod(path, 0o600)        # an existing file keeps its mode through O_CREAT: made private here
    return path


@dataclass
class _Drive:
    key: bytes
    session: int | None = None
    session_key: Key | None = None
    rx_fresh_hb: int = 0             # the last HEARTBEAT freshness taken in this session
    rx_fresh_emcy: int = 0           # the last EMCY freshness (a count of its own: a lower id may overtake)
    next_req: int = 1                # the next request freshness this host sends
    tq_fresh: int | None = None      # the last TORQUE_SLIM taken in this run: its freshness and E2E counter
    tq_ctr: int = 0


class HostAuth:
    """One host's authentication state on one bus: the drives' sessions, its request counts, the run.
    `lock` is held by outgoing() and incoming(), and by the wrappers below around a seal and its
    send (python-can's receive thread checks while the caller's thread seals)."""

    def __init__(self, keys: Keyring, run_id: int | None = None) -> None:
        self.keys = keys
        self.lock = threading.RLock()
        self._drives = {n: _Drive(k) for n, k in keys.drive_keys.items()}
        self._started: set[int] = set()              # the drives sent a START with this run id
        self.rejected: Counter[int] = Counter()      # frames dropped, per CAN id
        self.new_run(run_id)
        self._last_cycle_k: int | None = None
        self._fresh_nmt = _byte("NMT", "secoc_fresh")
        self._run_nmt = _byte("NMT", "nmt_run_id")
        self._fresh_param = _byte("PARAM_REQUEST", "secoc_fresh")
        self._hb = (_byte("HEARTBEAT", "secoc_session"), _byte("HEARTBEAT", "secoc_req_fresh"),
                    _byte("HEARTBEAT", "secoc_fresh"))
        self._fresh_emcy = _byte("EMCY", "secoc_fresh")
        self._tq_fresh_lo = _byte("TORQUE_SLIM", "secoc_fresh_lo")
        cyc = wire.layout("CYCLE")
        self._cycle_k_bit = cyc.starts[cyc.signals.index("cycle_index")]

    def new_run(self, run_id: int | None = None) -> int:
        """A new run: its id (random unless given) goes in the next START, its key seals the CYCLEs."""
        with self.lock:
            self.run_id = secrets.randbits(32) if run_id is None else run_id & _U32
            self._run_key = Key(derive(self.keys.cycle_key, LABEL_RUN, self.run_id))
            self._started = set()
            for d in self._drives.values():
                d.tq_fresh = None
            return self.run_id

    def session(self, node: int) -> int | None:
        d = self._drives.get(node)
        return None if d is None else d.session

    def _drive(self, node: int) -> _Drive:
        d = self._drives.get(node)
        if d is None:
            raise AuthError(f"no key for node {node} in the keyring")
        return d

    # --- what this host sends -------------------------------------------------------------------
    def outgoing(self, can_id: int, data: bytes) -> bytes:
        """`data` sealed for the bus: NMT, PARAM_REQUEST, CYCLE; any other frame as it is."""
        with self.lock:
            return self._outgoing(can_id, data)

    def _outgoing(self, can_id: int, data: bytes) -> bytes:
        try:
            t, node = wire.split_id(can_id) if can_id != NMT_ID else (wire.Nmt, None)
        except WireError:
            return data                         # not a flexjoint frame: nothing to seal
        if t is wire.Nmt:
            node = data[1]
            if node == 0:
                raise AuthError("a broadcast NMT cannot be authenticated (a MAC is one drive's): send one per node")
            if data[0] == int(wire.NmtCommand.START):
                # a second START to a drive in this run is a new run: the drive keeps a run's
                # freshness only under its id, and the run's recorded cycles must not verify again
                if node in self._started:
                    self.new_run()
                self._started.add(node)
                data = _put32(data, self._run_nmt, self.run_id)
            return self._request(node, can_id, data, self._fresh_nmt)
        if t is wire.ParamRequest:
            return self._request(node, can_id, data, self._fresh_param)
        if t is wire.Cycle:
            k = self._cycle_index(data)
            self._last_cycle_k = k
            return seal(self._run_key, can_id, data, k, True)
        return data

    def _cycle_index(self, data: bytes) -> int:
        return (int.from_bytes(data, "little") >> self._cycle_k_bit) & _U32

    def _request(self, node: int, can_id: int, data: bytes, at: int) -> bytes:
        d = self._drive(node)
        if d.session_key is None:
            raise AuthError(f"node {node}: no authenticated HEARTBEAT seen yet, its session is not known")
        fresh = d.next_req
        d.next_req = (fresh + 1) & _U32
        return seal(d.session_key, can_id, _put32(data, at, fresh), fresh, False)

    # --- what this host receives ----------------------------------------------------------------
    def incoming(self, can_id: int, data: bytes) -> bool:
        """Whether a received frame may be used: HEARTBEAT, EMCY, TORQUE_SLIM checked (a frame of the
        wrong length is left to the decoder, which refuses it); False: dropped, counted. Another
        host's requests it hears (NMT, PARAM_REQUEST) are taken in when their MAC holds: its next
        request count goes above theirs, and a START's run id becomes this host's run (the master
        streams the cycles of a run another tool of the robot's keyring started)."""
        with self.lock:
            return self._incoming(can_id, data)

    def _incoming(self, can_id: int, data: bytes) -> bool:
        if can_id > 0x7FF:
            return True
        if can_id == NMT_ID:
            self._heard_request(wire.Nmt, data[1] if len(data) > 1 else 0, can_id, bytes(data))
            return True
        try:
            t, node = wire.split_id(can_id)
        except WireError:
            return True                         # not a flexjoint frame: the decoder refuses it
        if t is wire.ParamRequest:
            self._heard_request(t, node, can_id, bytes(data))
            return True
        if t not in (wire.Heartbeat, wire.Emcy, wire.TorqueSlim) or len(data) != wire.layout(t.DBC_NAME).length:
            return True
        ok = self._check(t, node, can_id, bytes(data))
        if not ok:
            self.rejected[can_id] += 1
        return ok

    def _heard_request(self, t: type, node: int, can_id: int, data: bytes) -> None:
        d = self._drives.get(node)
        if d is None or d.session_key is None or len(data) != wire.layout(t.DBC_NAME).length:
            return
        at = self._fresh_nmt if t is wire.Nmt else self._fresh_param
        fresh = _le32(data, at)
        if fresh < d.next_req or not check(d.session_key, can_id, data, fresh, False):
            return                                   # one this host sent or knows of, or not genuine
        d.next_req = (fresh + 1) & _U32
        if t is wire.Nmt and data[0] == int(wire.NmtCommand.START):
            run_id = _le32(data, self._run_nmt)
            if run_id != self.run_id:
                self.new_run(run_id)
            self._started.add(node)

    def _check(self, t: type, node: int, can_id: int, data: bytes) -> bool:
        d = self._drives.get(node)
        if d is None:
            return False
        if t is wire.TorqueSlim:
            return self._check_torque(d, can_id, data)
        return self._check_status(t, d, can_id, data)

    def _check_torque(self, d: _Drive, can_id: int, data: bytes) -> bool:
        """The freshness is the cycle index of the last CYCLE the drive verified (lockstep: the
        step's k; paced: one the master sent some periods before): the one at or below this host's
        last CYCLE with the frame's low 16 bits. Taken only ahead of the node's last TORQUE_SLIM of
        the run, or (paced: several answers on one CYCLE) at the same freshness with the E2E
        counter 1..7 ahead; a replayed answer of the run is refused."""
        k = self._last_cycle_k
        if k is None:
            return False
        lo = _le16(data, self._tq_fresh_lo)
        fresh = (k - ((k - lo) & 0xFFFF)) & _U32
        ctr = data[1] & 0x0F
        if d.tq_fresh is not None and not (fresh > d.tq_fresh or
                                           (fresh == d.tq_fresh and 1 <= (ctr - d.tq_ctr) % 15 <= 7)):
            return False
        if not check(self._run_key, can_id, data, fresh, True):
            return False
        d.tq_fresh, d.tq_ctr = fresh, ctr
        return True

    def _check_status(self, t: type, d: _Drive, can_id: int, data: bytes) -> bool:
        if t is wire.Heartbeat:
            at_s, at_req, at_f = self._hb
            session, fresh = _le32(data, at_s), _le32(data, at_f)
            if session != d.session:
                # a drive's sessions only go up (the Linux port keeps them in a file, an MCU in its
                # flash): a session below the one followed is a recorded one, never a boot
                if d.session is not None and session < d.session:
                    return False
                key = Key(derive(d.key, LABEL_SESSION, session))
                if not check(key, can_id, data, fresh, True):
                    return False
                # a new session (a boot): its counts started again, under its own key
                d.session, d.session_key, d.rx_fresh_hb, d.rx_fresh_emcy = session, key, fresh, 0
                d.next_req = (_le32(data, at_req) + 1) & _U32
                return True
            if fresh <= d.rx_fresh_hb or not check(d.session_key, can_id, data, fresh, True):
                return False
            d.rx_fresh_hb = fresh
            d.next_req = max(d.next_req, (_le32(data, at_req) + 1) & _U32)
            return True
        fresh = _le32(data, self._fresh_emcy)                 # EMCY
        if d.session_key is None or fresh <= d.rx_fresh_emcy or not check(d.session_key, can_id, data, fresh, True):
            return False
        d.rx_fresh_emcy = fresh
        return True


class AuthTransport:
    """A Transport (host/canbus/transport.py) whose frames are sealed and checked by `auth`."""

    def __init__(self, inner: Transport, auth: HostAuth) -> None:
        self.inner, self.auth = inner, auth
        if hasattr(inner, "recv_many"):
            self.recv_many = self._recv_many
        if hasattr(inner, "send_many"):
            self.send_many = self._send_many

    def send(self, can_id: int, data: bytes, fd: bool) -> None:
        with self.auth.lock:             # sealed and sent in the order of the freshness
            self.inner.send(can_id, self.auth.outgoing(can_id, data), fd)

    def _send_many(self, frames: list[tuple[int, bytes]], fd: bool = False) -> int:
        with self.auth.lock:
            return self.inner.send_many([(c, self.auth.outgoing(c, d)) for c, d in frames], fd)

    def recv(self, timeout_s: float | None) -> tuple[int, bytes] | None:
        # the caller's timeout holds while frames are dropped (a flood of forged ones)
        deadline = None if timeout_s is None else time.monotonic() + timeout_s
        while True:
            left = None if deadline is None else max(deadline - time.monotonic(), 0.0)
            got = self.inner.recv(left)
            if got is None or self.auth.incoming(*got):
                return got
            if deadline is not None and time.monotonic() >= deadline:
                return None

    def _recv_many(self, n: int, timeout_s: float | None) -> list[tuple[int, bytes]]:
        return [f for f in self.inner.recv_many(n, timeout_s) if self.auth.incoming(*f)]

    def close(self) -> None:
        self.inner.close()

    def __enter__(self) -> "AuthTransport":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


class AuthenticatedBus(can.BusABC):
    """A python-can bus whose frames are sealed and checked by `auth` (host/drive's DriveNetwork and
    everything on python-can use it as they use any bus)."""

    def __init__(self, inner: can.BusABC, auth: HostAuth, **kwargs) -> None:
        self.inner, self.auth = inner, auth
        super().__init__(channel=getattr(inner, "channel_info", "authenticated"), **kwargs)
        self.channel_info = f"authenticated {getattr(inner, 'channel_info', '')}".strip()

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        if msg.is_extended_id or msg.is_remote_frame or msg.is_error_frame:
            self.inner.send(msg, timeout)
            return
        with self.auth.lock:             # sealed and sent in the order of the freshness
            sealed = self.auth.outgoing(msg.arbitration_id, bytes(msg.data))
            self.inner.send(can.Message(arbitration_id=msg.arbitration_id, data=sealed, is_extended_id=False,
                                        is_fd=msg.is_fd, bitrate_switch=msg.bitrate_switch,
                                        timestamp=msg.timestamp), timeout)

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        m = self.inner.recv(timeout)
        if m is None or m.is_extended_id or m.is_remote_frame or m.is_error_frame:
            return m, False
        return (m if self.auth.incoming(m.arbitration_id, bytes(m.data)) else None), False

    def shutdown(self) -> None:
        self.inner.shutdown()
        super().shutdown()
