"""A jfw_node_t (firmware/include/jfw_node.h) driven through cffi as a port drives it: frames in,
time passed in, the outbox read and emptied after every call. Frames are built and read with
host.canbus.wire from the DBC (pack_raw / unpack_raw, can_id), never typed as bytes."""
from __future__ import annotations

import dataclasses

from host.control.params import load_joint_params
from host.canbus import wire
from host.canbus.auth import HostAuth, Keyring
from host.control.fw import load_library, node_board, node_storage, params_to_c

P = load_joint_params()[0]
NODE = 3
TS_US = round(P.ts_s * 1e6)


@dataclasses.dataclass(frozen=True)
class Sent:
    name: str                  # DBC message name
    node: int | None
    sig: dict                  # raw signal values by name
    fd: bool
    authentic: bool | None = None   # with keys: whether the host's HostAuth took it (None: no keys)
    data: bytes = b""


def is_fd(name: str) -> bool:
    """The DBC's frame type of message `name` (VFrameFormat): CAN FD or classic."""
    return bool(wire.database().get_message_by_name(name).is_fd)


def frame_data(name: str, node: int | None, **raw) -> tuple[int, bytes]:
    """(CAN id, payload) of DBC message `name` with raw signal values (CRC computed)."""
    msg_type = next(t for t in wire.MESSAGE_TYPES if t.DBC_NAME == name)
    cid = wire.can_id(msg_type, node)
    lay = wire.layout(name)
    values = [raw.get(s, 0) for s in lay.signals]
    return cid, wire.pack_raw(name, values, cid)


def with_raw(name: str, data: bytes, signal: str, value: int) -> bytes:
    """`data` with the bits of `signal` (the DBC's layout of `name`) set to `value`, unchecked
    against the DBC range: a value no well-behaved sender packs (e.g. an unknown param_op)."""
    lay = wire.layout(name)
    i = lay.signals.index(signal)
    start, width = lay.starts[i], lay.widths[i]
    word = int.from_bytes(data, "little")
    word = (word & ~(((1 << width) - 1) << start)) | ((value & ((1 << width) - 1)) << start)
    return word.to_bytes(len(data), "little")


class Node:
    def __init__(self, node_id: int = NODE, paced: bool = False, period_us: int = TS_US, grouped: bool = False,
                 storage=None, board=None, keys: Keyring | None = None, session_seed: int = 0x5E55_0001):
        """`storage`: an object with store(block) and load(block), each returning (jfw_err_t,
        detail), given to the node as its jfw_node_storage_t (None: the test answers STORE and
        RESET_NODE itself, through store_done and boot, as a port with slow storage does).
        `board`: an object with encoder_read(k) -> count or None and torque_write(k, tau_q16),
        the node's jfw_board_t (None: the encoder comes over the bus). `keys`: the node
        authenticates with its keys of this keyring (and its first session is session_seed), and
        `self.host` (a HostAuth of the same keyring) seals what rx sends unless told raw=True and
        checks what the node sends (Sent.authentic)."""
        self.ffi, self.lib = load_library()
        ffi = self.ffi
        self.id = node_id
        self.n = ffi.new("jfw_node_t *")
        fields = {"node_id": node_id, "paced": int(paced), "period_us": period_us, "grouped": int(grouped)}
        if storage is not None:
            def call(fn, block, detail) -> int:
                err, detail[0] = fn(block)
                return err
            self._storage = node_storage(ffi, self.lib, lambda ctx, b, d: call(storage.store, b, d),
                                         lambda ctx, b, d: call(storage.load, b, d))
            fields["storage"] = self._storage.struct
        if board is not None:
            self._board = node_board(ffi, board.encoder_read, board.torque_write)
            fields["board"] = self._board.struct
        self.host: HostAuth | None = None
        if keys is not None:
            self._keys = ffi.new("jfw_node_keys_t *", {"drive_key": list(keys.drive_keys[node_id]),
                                                        "cycle_key": list(keys.cycle_key)})
            fields["keys"] = self._keys
            fields["session_seed"] = session_seed
            self.host = HostAuth(keys)
        cfg = ffi.new("jfw_node_config_t *", fields)
        assert self.lib.jfw_node_init(self.n, cfg) == 0
        self._out = ffi.new("const jfw_frame_t **")
        self.t = 0
        self.counters: dict[str, int] = {}

    # --- the port's side ---------------------------------------------------------------------
    def outbox(self) -> list[Sent]:
        out = []
        n = self.lib.jfw_node_outbox(self.n, self._out)
        for f in self._out[0][0:n]:
            data = bytes(self.ffi.buffer(f.data, f.len))
            msg_type, node = wire.split_id(f.can_id)
            name = msg_type.DBC_NAME
            vals = wire.unpack_raw(name, data, f.can_id)     # checks the E2E CRC of cyclic frames
            authentic = None if self.host is None else self.host.incoming(f.can_id, data)
            out.append(Sent(name, node, dict(zip(wire.layout(name).signals, vals)), bool(f.fd), authentic, data))
        self.lib.jfw_node_outbox_done(self.n, 0)
        return out

    def block(self, **limits):
        return params_to_c(self.ffi, P, limits)

    def boot(self, block=None, err: int = 0, detail: int = 0) -> list[Sent]:
        scratch = self.ffi.NULL if block is None and err else (block if block is not None else self.block())
        assert self.lib.jfw_node_boot(self.n, scratch, err, detail, self.t) == 0
        return self.outbox()

    def rx(self, name: str, node: int | None = None, corrupt: bool = False, length: int | None = None,
           fd: bool | None = None, reserved: int = 0, unchecked: dict | None = None, raw_frame: bool = False,
           **raw) -> list[Sent]:
        """One frame of DBC message `name` into jfw_node_rx: the DBC's frame type unless `fd` says
        otherwise; `corrupt` breaks the CRC, `length` cuts or pads, `reserved` sets the high nibble
        of byte 1 (the CRC recomputed over it, so only the reserved-bit check can reject it),
        `unchecked` sets signals outside their DBC range (with_raw); with keys the frame is sealed by
        self.host (NMT, PARAM_REQUEST, CYCLE) unless `raw_frame` (an attacker's, without the keys)."""
        cid, data = frame_data(name, node, **raw)
        if self.host is not None and not raw_frame:
            data = self.host.outgoing(cid, data)
        for sig, v in (unchecked or {}).items():
            data = with_raw(name, data, sig, v)
        if reserved:
            d = bytearray(data)
            d[1] |= (reserved & 0xF) << 4
            d[0] = wire.e2e_crc(cid, bytes(d))
            data = bytes(d)
        if corrupt:
            data = bytes((data[0] ^ 0x5A,)) + data[1:]
        if length is not None:
            data = (data + bytes(64))[:length]
        fd = is_fd(name) if fd is None else fd
        f = self.ffi.new("jfw_frame_t *", {"can_id": cid, "len": len(data), "fd": int(fd)})
        self.ffi.memmove(f.data, data, len(data))
        self.lib.jfw_node_rx(self.n, f, self.t)
        return self.outbox()

    def rx_bytes(self, can_id: int, data: bytes, fd: bool = True) -> list[Sent]:
        """A frame as it is (a recorded one replayed, an attacker's)."""
        f = self.ffi.new("jfw_frame_t *", {"can_id": can_id, "len": len(data), "fd": int(fd)})
        self.ffi.memmove(f.data, data, len(data))
        self.lib.jfw_node_rx(self.n, f, self.t)
        return self.outbox()

    def sealed(self, name: str, node: int | None = None, **raw) -> tuple[int, bytes]:
        """(CAN id, data) of a frame as the host would send it now (its freshness taken): to send
        later, out of order, or twice."""
        cid, data = frame_data(name, node, **raw)
        return cid, self.host.outgoing(cid, data)

    def nmt(self, cmd: int, node: int | None = None) -> list[Sent]:
        return self.rx("NMT", None, nmt_command=int(cmd), nmt_node=self.id if node is None else node)

    def next_counter(self, stream: str) -> int:
        c = self.counters.get(stream, 0)
        self.counters[stream] = (c + 1) % 15
        return c

    def encoder(self, count: int, k: int, **kw) -> list[Sent]:
        return self.rx("ENCODER", self.id, e2e_counter=self.next_counter("enc"), enc_count=count,
                       cycle_index_lo=k & 0xFFFF, **kw)

    def setpoint(self, pos_q24: int, vel_q18: int, tau_q16: int, mode: int, k: int, **kw) -> list[Sent]:
        return self.rx("SETPOINT", self.id, e2e_counter=self.next_counter("sp"), pos_ref_rad=pos_q24,
                       vel_ref_rad_s=vel_q18, tau_ff_nm=tau_q16, mode=mode, cycle_index_lo=k & 0xFFFF, **kw)

    def sync(self, k: int) -> list[Sent]:
        return self.rx("SYNC", None, e2e_counter=self.next_counter("sync"), cycle_index=k)

    # layout 2: the group's CYCLE, this node's values in its slot, the other slots `enc_others`
    # {slot: count} and `sp_others` {slot: (pos_q24, vel_q18, tau_q16, mode)}
    def cycle_frame(self, k: int, count: int = 0, pos_q24: int = 0, vel_q18: int = 0, tau_q16: int = 0,
                    mode: int = 0, enc_valid: bool = True, sp_valid: bool = True,
                    enc_others: dict[int, int] | None = None,
                    sp_others: dict[int, tuple[int, int, int, int]] | None = None, **kw) -> list[Sent]:
        g, slot = wire.group_slot(self.id)
        counts = dict(enc_others or {})
        refs = dict(sp_others or {})
        if enc_valid:
            counts[slot] = count
        if sp_valid:
            refs[slot] = (pos_q24, vel_q18, tau_q16, mode)
        vals = {f"enc_count_{s}": c for s, c in counts.items()}
        for s, (p, v, t, m) in refs.items():
            vals.update({f"pos_ref_rad_{s}": p, f"vel_ref_rad_s_{s}": v, f"tau_ff_nm_{s}": t, f"mode_{s}": m})
        return self.rx("CYCLE", g, e2e_counter=self.next_counter("sync"), cycle_index=k,
                       enc_valid=sum(1 << (s - 1) for s in counts), sp_valid=sum(1 << (s - 1) for s in refs),
                       **vals, **kw)

    def param(self, op: int, index: int, value: int = 0, seq: int = 7, **kw) -> list[Sent]:
        return self.rx("PARAM_REQUEST", self.id, param_op=int(op), param_index=index, param_seq=seq,
                       param_value_micro=value, **kw)

    def process(self, t: int) -> list[Sent]:
        self.t = t
        self.lib.jfw_node_process(self.n, t)
        return self.outbox()

    def period(self, t: int, late_us: int = 0) -> list[Sent]:
        self.t = t
        self.lib.jfw_node_period(self.n, t, late_us)
        return self.outbox()

    def store_done(self, err: int = 0, detail: int = 0) -> list[Sent]:
        """The port's answer to a PARAM STORE (jfw_node_store_done)."""
        assert self.lib.jfw_node_store_done(self.n, err, detail, self.t) == 0
        return self.outbox()

    def params_crc(self) -> int:
        return int(self.lib.jfw_params_crc32(self.ffi.addressof(self.n, "params")))

    # --- what the node reports ---------------------------------------------------------------
    @property
    def state(self) -> int:
        return int(self.lib.jfw_node_state(self.n))

    @property
    def error_code(self) -> int:
        return int(self.lib.jfw_node_error_code(self.n))

    def started(self, block=None) -> "Node":
        """Booted with the project's parameters (or `block`) and NMT START accepted; outbox empty."""
        self.boot(block)
        sent = self.nmt(wire.NmtCommand.START)
        assert self.state == wire.DriverState.OPERATIONAL, sent
        return self

    def cycle(self, k: int, count: int = 0, pos_q24: int = 0, vel_q18: int = 0, tau_q16: int = 0,
              mode: int = 0) -> list[Sent]:
        """One lockstep period: ENCODER, SETPOINT, then SYNC; everything sent."""
        return self.encoder(count, k) + self.setpoint(pos_q24, vel_q18, tau_q16, mode, k) + self.sync(k)


def names(sent: list[Sent]) -> list[str]:
    return [s.name for s in sent]


def only(sent: list[Sent], name: str) -> list[dict]:
    return [s.sig for s in sent if s.name == name]
