"""The fast path: raw integers in DBC signal order, packed with shifts laid out from the DBC
(cantools' generic encode costs ~20 us a frame, too much for a 1 kHz lockstep loop in Python;
tests/test_wire_fast.py checks these against cantools byte for byte)."""
from __future__ import annotations

import dataclasses
import functools
import math
from typing import Sequence

from host.canbus.dbc import message as _message
from host.canbus.e2e import e2e_crc
from host.canbus.errors import E2EError, WireError, WireRangeError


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
