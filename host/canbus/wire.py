"""The CAN wire of flexjoint in Python: typed messages encoded and decoded by cantools from
firmware/dbc/flexjoint.dbc, the one description of the wire (the C side is generated from it too).

    frame = encode(Setpoint(pos_ref_rad=0.1, vel_ref_rad_s=0.0, tau_ff_nm=2.0, mode=Mode.PD,
                            cycle_index_lo=7, e2e_counter=3), node=1)
    node, msg = decode(frame.can_id, frame.data)

Node addressing is CANopen's: CAN id = base id (the DBC's) + node id 1..127 for per-node messages;
NMT and SYNC are broadcast. Cyclic frames carry a CRC-8 (SAE J1850) over the CAN id and the payload
in byte 0 and a rolling counter 0..14 in byte 1 (AUTOSAR E2E profile 1 layout); `encode` computes
the CRC, the caller chooses the counter. Values are physical (units in the field names); on the
wire they are rounded to the signal's resolution (round half to even, as cantools does), and a value
outside the DBC's range raises WireRangeError instead of being clipped.

The enums (NmtCommand, DriverState, Mode, ParamOp, ParamStatus) are the DBC's VAL_ tables
(host/canbus/dbc.py); the bus-load arithmetic is host/canbus/busload.py.
"""
from __future__ import annotations

import dataclasses
import enum
import functools
import math
from typing import ClassVar, Iterable, Sequence, Union

from cantools.database.can import Database

from host.canbus import dbc
from host.paths import DBC

DBC_PATH = DBC
NmtCommand, DriverState, Mode = dbc.NmtCommand, dbc.DriverState, dbc.Mode
ParamOp, ParamStatus = dbc.ParamOp, dbc.ParamStatus
NODE_ID_MIN = 1
NODE_ID_MAX = 127
NODE_ID_MASK = 0x07F          # CAN id bits 6..0: node id
FUNCTION_MASK = 0x780         # CAN id bits 10..7: function code (cantools decode -m 0x780)
E2E_COUNTER_MAX = 14          # profile 1: 15 is not a valid counter value
GROUP_MIN = 1                 # group messages (CYCLE): CAN id = the DBC's + group - 1


class WireError(ValueError):
    """A frame or a value that the wire cannot carry."""


class WireRangeError(WireError):
    """A value outside its signal's range in the DBC (it would clip or wrap)."""


class E2EError(WireError):
    """A cyclic frame whose CRC does not match its content and CAN id."""


# ---------------------------------------------------------------------------------------------
# messages: one dataclass per DBC message, field names = signal names (e2e_crc8 is computed)

@dataclasses.dataclass(frozen=True)
class Nmt:
    DBC_NAME: ClassVar[str] = "NMT"
    PER_NODE: ClassVar[bool] = False
    nmt_command: NmtCommand
    nmt_node: int = 0                  # 0: every node


@dataclasses.dataclass(frozen=True)
class Sync:
    DBC_NAME: ClassVar[str] = "SYNC"
    PER_NODE: ClassVar[bool] = False
    cycle_index: int
    e2e_counter: int = 0


@dataclasses.dataclass(frozen=True)
class Emcy:
    DBC_NAME: ClassVar[str] = "EMCY"
    PER_NODE: ClassVar[bool] = True
    emcy_error_code: int
    emcy_state: DriverState
    emcy_detail: int = 0
    emcy_count: int = 0
    e2e_counter: int = 0


@dataclasses.dataclass(frozen=True)
class Encoder:
    DBC_NAME: ClassVar[str] = "ENCODER"
    PER_NODE: ClassVar[bool] = True
    enc_count: int
    cycle_index_lo: int
    e2e_counter: int = 0


@dataclasses.dataclass(frozen=True)
class Setpoint:
    DBC_NAME: ClassVar[str] = "SETPOINT"
    PER_NODE: ClassVar[bool] = True
    pos_ref_rad: float
    vel_ref_rad_s: float
    tau_ff_nm: float
    mode: Mode
    cycle_index_lo: int
    e2e_counter: int = 0


@dataclasses.dataclass(frozen=True)
class Torque:
    DBC_NAME: ClassVar[str] = "TORQUE"
    PER_NODE: ClassVar[bool] = True
    tau_cmd_nm: float
    tau_obs_nm: float
    torsion_est_deg: float
    cycle_index_lo: int
    saturated: bool = False
    e2e_counter: int = 0


@dataclasses.dataclass(frozen=True)
class Telemetry:
    DBC_NAME: ClassVar[str] = "TELEMETRY"
    PER_NODE: ClassVar[bool] = True
    omega_est_rad_s: float
    deadline_misses: int
    step_time_max_us: int
    e2e_error_count: int
    rx_reject_count: int
    cycle_index_lo: int
    late_max_us: int = 0
    e2e_counter: int = 0


@dataclasses.dataclass(frozen=True)
class ParamRequest:
    DBC_NAME: ClassVar[str] = "PARAM_REQUEST"
    PER_NODE: ClassVar[bool] = True
    param_op: ParamOp
    param_index: int
    param_value_micro: int = 0       # value in its unit * 10^6 (jfw_param_set)
    param_seq: int = 0


@dataclasses.dataclass(frozen=True)
class ParamResponse:
    DBC_NAME: ClassVar[str] = "PARAM_RESPONSE"
    PER_NODE: ClassVar[bool] = True
    param_op: ParamOp
    param_status: ParamStatus
    param_index: int
    param_value_micro: int           # value in its unit * 10^6 (jfw_param_get)
    param_seq: int = 0


@dataclasses.dataclass(frozen=True)
class Heartbeat:
    DBC_NAME: ClassVar[str] = "HEARTBEAT"
    PER_NODE: ClassVar[bool] = True
    hb_state: DriverState
    hb_error_code: int = 0
    hb_cycle_index: int = 0
    hb_param_crc32: int = 0          # CRC-32 of the held parameter block (host.control.params.block_crc32)
    e2e_counter: int = 0


# Layout 2 (issue 13, firmware/dbc/README.md "Layout 2"): group messages, one frame per group of
# group_size() joints, each driver reading its slot (joint_fw --grouped; layout 1 is the default).
# The slot fields are flat (the DBC's signals); enc_slot/sp_slot read one slot. Its drivers
# answer TORQUE_SLIM and send TELEMETRY_STEP in place of TELEMETRY.

@dataclasses.dataclass(frozen=True)
class Cycle:
    DBC_NAME: ClassVar[str] = "CYCLE"
    PER_NODE: ClassVar[bool] = False
    cycle_index: int
    enc_valid: int = 0                 # bit s-1: slot s carries an encoder count
    sp_valid: int = 0                  # bit s-1: slot s carries setpoints
    enc_count_1: int = 0
    pos_ref_rad_1: float = 0.0
    tau_ff_nm_1: float = 0.0
    vel_ref_rad_s_1: float = 0.0
    mode_1: int = 0
    enc_count_2: int = 0
    pos_ref_rad_2: float = 0.0
    tau_ff_nm_2: float = 0.0
    vel_ref_rad_s_2: float = 0.0
    mode_2: int = 0
    enc_count_3: int = 0
    pos_ref_rad_3: float = 0.0
    tau_ff_nm_3: float = 0.0
    vel_ref_rad_s_3: float = 0.0
    mode_3: int = 0
    e2e_counter: int = 0


@dataclasses.dataclass(frozen=True)
class TorqueSlim:
    DBC_NAME: ClassVar[str] = "TORQUE_SLIM"
    PER_NODE: ClassVar[bool] = True
    tau_cmd_nm: float
    cycle_index_lo: int                # k mod 2
    fault: bool = False
    e2e_counter: int = 0


@dataclasses.dataclass(frozen=True)
class TelemetryStep(Telemetry):
    """Layout 2's TELEMETRY: TELEMETRY's signals and the step telemetry of step cycle_index_lo."""
    DBC_NAME: ClassVar[str] = "TELEMETRY_STEP"
    tau_obs_nm: float = 0.0
    torsion_est_deg: float = 0.0


WireMessage = Union[Nmt, Sync, Emcy, Encoder, Setpoint, Torque, Telemetry, ParamRequest,
                    ParamResponse, Heartbeat, Cycle, TorqueSlim, TelemetryStep]
MESSAGE_TYPES: tuple[type, ...] = (Nmt, Sync, Emcy, Encoder, Setpoint, Torque, Telemetry,
                                   ParamRequest, ParamResponse, Heartbeat, Cycle, TorqueSlim, TelemetryStep)
GROUP_TYPES: frozenset[type] = frozenset((Cycle,))   # addressed by group, not node


@dataclasses.dataclass(frozen=True)
class Frame:
    """What goes on the bus: python-can's Message(arbitration_id=can_id, data=data, is_fd=is_fd,
    bitrate_switch=brs); host/canbus/canlog.py writes it as a candump line."""
    can_id: int
    data: bytes
    is_fd: bool
    brs: bool


# ---------------------------------------------------------------------------------------------
# the database (host/canbus/dbc.py) and the CAN ids

def database() -> Database:
    return dbc.database()


_message = dbc.message


@functools.cache
def _type_by_base_id() -> dict[int, type]:
    return {_message(t.DBC_NAME).frame_id: t for t in MESSAGE_TYPES}


def base_id(msg_type: type) -> int:
    return _message(msg_type.DBC_NAME).frame_id


def can_id(msg_type: type, node: int | None = None) -> int:
    """The CAN id of `msg_type` for `node` (None for the broadcast NMT and SYNC; for the group
    messages of GROUP_TYPES, `node` is the group 1..GROUP_MAX: the DBC's id is group 1's)."""
    if msg_type in GROUP_TYPES:
        return base_id(msg_type) + check_group(node) - GROUP_MIN
    if msg_type.PER_NODE:
        check_node(node)
        return base_id(msg_type) + node
    if node is not None:
        raise WireError(f"{msg_type.DBC_NAME} is broadcast and takes no node id (got {node})")
    return base_id(msg_type)


def can_ids(msg_types: Iterable[type], nodes: Iterable[int]) -> list[int]:
    """The CAN ids of these per-node messages of these nodes (a receive filter's list)."""
    nodes = list(nodes)
    return [can_id(t, n) for t in msg_types for n in nodes]


def split_id(can_id_: int) -> tuple[type, int | None]:
    """(message type, node id or None) of a CAN id; WireError for an id not in the DBC. For a
    group message the second value is its group."""
    for t in GROUP_TYPES:
        g = can_id_ - base_id(t) + GROUP_MIN
        if GROUP_MIN <= g <= GROUP_MAX:
            return t, g
    types = _type_by_base_id()
    if can_id_ in types and not types[can_id_].PER_NODE:
        return types[can_id_], None
    node = can_id_ & NODE_ID_MASK
    base = can_id_ & ~NODE_ID_MASK
    t = types.get(base)
    if t is None or not t.PER_NODE or not NODE_ID_MIN <= node <= NODE_ID_MAX:
        raise WireError(f"CAN id 0x{can_id_:03X} is not a flexjoint message")
    return t, node


def check_node(node: int | None) -> int:
    if not isinstance(node, int) or isinstance(node, bool) or not NODE_ID_MIN <= node <= NODE_ID_MAX:
        raise WireError(f"node id must be an int in {NODE_ID_MIN}..{NODE_ID_MAX}, got {node!r}")
    return node


def check_group(group: int | None) -> int:
    if not isinstance(group, int) or isinstance(group, bool) or not GROUP_MIN <= group <= GROUP_MAX:
        raise WireError(f"group must be an int in {GROUP_MIN}..{GROUP_MAX}, got {group!r}")
    return group


@functools.cache
def group_size() -> int:
    """Joints per group message: the DBC's slots of CYCLE (enc_count_1..)."""
    return sum(1 for s in _message("CYCLE").signals if s.name.startswith("enc_count_"))


def group_slot(node: int) -> tuple[int, int]:
    """(group, slot 1..group_size()) of a node: the frame it reads and its slice in it."""
    check_node(node)
    return (node - NODE_ID_MIN) // group_size() + GROUP_MIN, (node - NODE_ID_MIN) % group_size() + 1


GROUP_MAX = group_slot(NODE_ID_MAX)[0]    # the group of the last node id


def cycle(cycle_index: int, counts: dict[int, int], refs: dict[int, tuple[float, float, float, int]],
          e2e_counter: int = 0) -> Cycle:
    """A CYCLE with `counts` {slot: encoder count} and `refs` {slot: (pos_ref_rad, vel_ref_rad_s,
    tau_ff_nm, mode)}; the other slots are marked missing."""
    kw: dict[str, float | int] = {f"enc_count_{s}": int(c) for s, c in counts.items()}
    for s, (pos, vel, tau, mode) in refs.items():
        kw.update({f"pos_ref_rad_{s}": pos, f"vel_ref_rad_s_{s}": vel, f"tau_ff_nm_{s}": tau,
                   f"mode_{s}": int(mode)})
    return Cycle(cycle_index, sum(1 << (s - 1) for s in counts), sum(1 << (s - 1) for s in refs),
                 e2e_counter=e2e_counter, **kw)


def enc_slot(msg: Cycle, slot: int) -> int | None:
    """The count in `slot`, None when its valid bit is clear (that node's ENCODER stream missing)."""
    if not msg.enc_valid >> (slot - 1) & 1:
        return None
    return getattr(msg, f"enc_count_{slot}")


def sp_slot(msg: Cycle, slot: int) -> tuple[float, float, float, Mode] | None:
    """(pos_ref_rad, vel_ref_rad_s, tau_ff_nm, mode) of `slot`, None when its valid bit is clear.
    WireError for a mode outside SETPOINT.mode's table (the one table of modes)."""
    if not msg.sp_valid >> (slot - 1) & 1:
        return None
    mode = getattr(msg, f"mode_{slot}")
    try:
        m = Mode(mode)
    except ValueError as e:
        raise WireError(f"CYCLE slot {slot}: mode {mode} is not a Mode") from e
    return (getattr(msg, f"pos_ref_rad_{slot}"), getattr(msg, f"vel_ref_rad_s_{slot}"),
            getattr(msg, f"tau_ff_nm_{slot}"), m)


def is_cyclic(msg_type: type) -> bool:
    """Cyclic messages carry the E2E header (CRC-8 and counter)."""
    return "e2e_crc8" in _message(msg_type.DBC_NAME).signal_tree


# ---------------------------------------------------------------------------------------------
# E2E: CRC-8 SAE J1850

def _crc8_table() -> tuple[int, ...]:
    table = []
    for byte in range(256):
        crc = byte
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1D) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
        table.append(crc)
    return tuple(table)


_CRC8_TABLE = _crc8_table()      # immutable: a table-driven CRC is 8x faster in the lockstep loop


def crc8_j1850(data: bytes, crc: int = 0xFF) -> int:
    """CRC-8/SAE-J1850: polynomial 0x1D, initial 0xFF, final XOR 0xFF, not reflected.
    crc8_j1850(b"123456789") == 0x4B."""
    t = _CRC8_TABLE
    for b in data:
        crc = t[crc ^ b]
    return crc ^ 0xFF


def e2e_crc(can_id_: int, payload: bytes) -> int:
    """CRC of a cyclic frame: over the CAN id (data id: low byte, high byte) and payload[1:], so
    that a frame replayed under another id or node fails as surely as a corrupted one."""
    return crc8_j1850(bytes((can_id_ & 0xFF, (can_id_ >> 8) & 0xFF)) + payload[1:])


# ---------------------------------------------------------------------------------------------
# encode / decode

def _signal_values(msg: WireMessage) -> dict[str, int | float]:
    vals: dict[str, int | float] = {}
    for f in dataclasses.fields(msg):
        v = getattr(msg, f.name)
        if isinstance(v, bool):
            v = int(v)
        elif isinstance(v, enum.IntEnum):
            v = int(v)
        if not isinstance(v, (int, float)) or (isinstance(v, float) and not math.isfinite(v)):
            raise WireError(f"{msg.DBC_NAME}.{f.name}: not a finite number: {v!r}")
        vals[f.name] = v
    return vals


def encode(msg: WireMessage, node: int | None = None) -> Frame:
    """The frame for `msg` sent to or by `node`; WireRangeError for a value outside the DBC range."""
    t = type(msg)
    if t not in MESSAGE_TYPES:
        raise TypeError(f"not a flexjoint message: {msg!r}")
    cid = can_id(t, node)
    m = _message(t.DBC_NAME)
    vals = _signal_values(msg)
    cyclic = "e2e_crc8" in m.signal_tree
    if cyclic:
        vals["e2e_crc8"] = 0
    for s in m.signals:
        if s.name not in vals:
            raise WireError(f"{t.DBC_NAME}: no value for {s.name}")
        raw = s.conversion.numeric_scaled_to_raw(vals[s.name])
        lo_raw = -(1 << (s.length - 1)) if s.is_signed else 0
        hi_raw = (1 << (s.length - 1)) - 1 if s.is_signed else (1 << s.length) - 1
        lo = s.minimum if s.minimum is not None else lo_raw * s.scale + s.offset
        hi = s.maximum if s.maximum is not None else hi_raw * s.scale + s.offset
        # The value itself against the DBC range (the range is the contract), and the rounded raw
        # value against the field width (so nothing can wrap).
        if not (lo_raw <= raw <= hi_raw) or not (lo <= vals[s.name] <= hi):
            raise WireRangeError(f"{t.DBC_NAME}.{s.name} = {vals[s.name]!r} outside [{lo}, {hi}]")
    data = bytearray(m.encode(vals, scaling=True, padding=False, strict=False))
    if cyclic:
        if not 0 <= int(vals["e2e_counter"]) <= E2E_COUNTER_MAX:
            raise WireRangeError(f"{t.DBC_NAME}.e2e_counter = {vals['e2e_counter']} outside 0..{E2E_COUNTER_MAX}")
        data[0] = e2e_crc(cid, bytes(data))
    brs = bool(m.is_fd)   # CANFD_BRS defaults to 1 in the DBC: every FD frame switches bit rate
    return Frame(cid, bytes(data), bool(m.is_fd), brs)


def decode(can_id_: int, data: bytes, *, check_e2e: bool = True) -> tuple[int | None, WireMessage]:
    """(node id or None, message) of a received frame. WireError for an unknown id or a wrong length,
    E2EError for a cyclic frame whose CRC does not match (unless check_e2e is False)."""
    t, node = split_id(can_id_)
    m = _message(t.DBC_NAME)
    data = bytes(data)
    if len(data) != m.length:
        raise WireError(f"{t.DBC_NAME}: {len(data)} bytes, the DBC says {m.length}")
    vals = m.decode(data, decode_choices=False, scaling=True)
    if "e2e_crc8" in m.signal_tree:
        if check_e2e and vals["e2e_crc8"] != e2e_crc(can_id_, data):
            raise E2EError(f"{t.DBC_NAME} node {node}: CRC 0x{vals['e2e_crc8']:02X}, expected "
                           f"0x{e2e_crc(can_id_, data):02X}")
    kwargs = {}
    for f in dataclasses.fields(t):
        v = vals[f.name]
        ann = f.type if isinstance(f.type, str) else f.type.__name__
        if ann in ("int",):
            v = int(v)
        elif ann == "float":
            v = float(v)
        elif ann == "bool":
            v = bool(v)
        else:
            enum_t = getattr(dbc, ann)
            try:
                v = enum_t(int(v))
            except ValueError as e:
                raise WireError(f"{t.DBC_NAME}.{f.name}: {int(v)} is not a {ann}") from e
        kwargs[f.name] = v
    return node, t(**kwargs)


def quantize(msg: WireMessage) -> WireMessage:
    """`msg` as the receiver sees it: every value rounded to its wire resolution. The in-process
    reference loop uses this to feed the controller exactly what the bus delivers."""
    node = GROUP_MIN if type(msg) in GROUP_TYPES else (NODE_ID_MIN if type(msg).PER_NODE else None)
    return decode(*_id_data(encode(msg, node)))[1]


def _id_data(frame: Frame) -> tuple[int, bytes]:
    return frame.can_id, frame.data


def encode_raw(name: str, raw: dict[str, int]) -> bytes:
    """Pack raw (unscaled) signal values of DBC message `name`; no E2E CRC is computed. For
    byte-for-byte comparison with the generated C pack functions."""
    return bytes(_message(name).encode(raw, scaling=False, padding=False, strict=True))


def decode_raw(name: str, data: bytes) -> dict[str, int]:
    return {k: int(v) for k, v in _message(name).decode(bytes(data), decode_choices=False,
                                                          scaling=False).items()}


# ---------------------------------------------------------------------------------------------
# the fast path: raw integers in DBC signal order, packed with shifts laid out from the DBC
# (cantools' generic encode costs ~20 us a frame, too much for a 1 kHz lockstep loop in Python;
# tests/test_wire_fast.py checks these against cantools byte for byte)

@dataclasses.dataclass(frozen=True)
class _Layout:
    length: int
    signals: tuple[str, ...]
    starts: tuple[int, ...]
    widths: tuple[int, ...]
    signed: tuple[bool, ...]
    raw_min: tuple[int, ...]
    raw_max: tuple[int, ...]
    crc: bool


@functools.cache
def layout(name: str) -> _Layout:
    """Bit layout of DBC message `name` (little-endian signals only, as the flexjoint DBC has)."""
    m = _message(name)
    starts, widths, signed, lo, hi = [], [], [], [], []
    for s in m.signals:
        if s.byte_order != "little_endian":
            raise WireError(f"{name}.{s.name}: the fast path packs little-endian signals only")
        w_lo = -(1 << (s.length - 1)) if s.is_signed else 0
        w_hi = (1 << (s.length - 1)) - 1 if s.is_signed else (1 << s.length) - 1
        if s.minimum is not None:
            w_lo = max(w_lo, math.ceil((s.minimum - s.offset) / s.scale - 1e-9))
        if s.maximum is not None:
            w_hi = min(w_hi, math.floor((s.maximum - s.offset) / s.scale + 1e-9))
        starts.append(s.start)
        widths.append(s.length)
        signed.append(s.is_signed)
        lo.append(int(w_lo))
        hi.append(int(w_hi))
    return _Layout(m.length, tuple(s.name for s in m.signals), tuple(starts), tuple(widths),
                   tuple(signed), tuple(lo), tuple(hi), "e2e_crc8" in m.signal_tree)


def pack_raw(name: str, raw: Sequence[int], can_id_: int | None = None) -> bytes:
    """Pack raw signal values (DBC signal order, the CRC slot included) of message `name`;
    WireRangeError outside the DBC range. With `can_id_`, byte 0 becomes the E2E CRC."""
    lay = layout(name)
    if len(raw) != len(lay.signals):
        raise WireError(f"{name}: {len(raw)} values for {len(lay.signals)} signals")
    word = 0
    for v, start, width, lo, hi, sig in zip(raw, lay.starts, lay.widths, lay.raw_min, lay.raw_max, lay.signals):
        if not lo <= v <= hi:
            raise WireRangeError(f"{name}.{sig} raw {v} outside [{lo}, {hi}]")
        word |= (v & ((1 << width) - 1)) << start
    data = word.to_bytes(lay.length, "little")
    if can_id_ is not None and lay.crc:
        data = bytes((e2e_crc(can_id_, data),)) + data[1:]
    return data


def unpack_raw(name: str, data: bytes, can_id_: int | None = None) -> tuple[int, ...]:
    """Raw signal values (DBC signal order) of a frame of message `name`; WireError on a wrong
    length, E2EError when `can_id_` is given and the CRC does not match."""
    lay = layout(name)
    if len(data) != lay.length:
        raise WireError(f"{name}: {len(data)} bytes, the DBC says {lay.length}")
    if can_id_ is not None and lay.crc and data[0] != e2e_crc(can_id_, data):
        raise E2EError(f"{name}: CRC 0x{data[0]:02X}, expected 0x{e2e_crc(can_id_, data):02X}")
    word = int.from_bytes(data, "little")
    out = []
    for start, width, sgn in zip(lay.starts, lay.widths, lay.signed):
        v = (word >> start) & ((1 << width) - 1)
        if sgn and v >> (width - 1):
            v -= 1 << width
        out.append(v)
    return tuple(out)
