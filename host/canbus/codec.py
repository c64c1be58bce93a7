"""Typed messages to frames and back through cantools, from the DBC: `encode` checks every value
against its signal's range (WireRangeError, never clipped) and computes the E2E CRC; `decode`
checks length and CRC. Values are rounded to the signal's resolution (round half to even, as
cantools does). encode_raw/decode_raw: raw signal values, for comparison with the C pack functions.
The fast path of the lockstep loop is host/canbus/packing.py."""
from __future__ import annotations

import dataclasses
import enum
import math

from cantools.database.can import Database

from host.canbus import dbc
from host.canbus.dbc import message as _message
from host.canbus.e2e import E2E_COUNTER_MAX, e2e_crc
from host.canbus.errors import E2EError, WireError, WireRangeError
from host.canbus.ids import GROUP_MIN, NODE_ID_MIN, can_id, split_id
from host.canbus.messages import GROUP_TYPES, MESSAGE_TYPES, Frame, WireMessage
from host.paths import DBC

DBC_PATH = DBC


def database() -> Database:
    return dbc.database()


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
