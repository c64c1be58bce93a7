"""The DBC (firmware/dbc/flexjoint.dbc) as Python: the database, the enums of its VAL_ tables, and
the binary point and range of every signal. Nothing here is typed twice: an enum member, a scale
or a range comes from the DBC, which the C side is generated from too (cantools)."""
from __future__ import annotations

import enum
import functools
import math

import cantools
from cantools.database.can import Database, Message, Signal

from host.paths import DBC


@functools.cache
def database() -> Database:
    return cantools.database.load_file(str(DBC), strict=True)


@functools.cache
def message(name: str) -> Message:
    return database().get_message_by_name(name)


def signal(msg: str, sig: str) -> Signal:
    return message(msg).get_signal_by_name(sig)


def _enum(name: str, msg: str, sig: str) -> type[enum.IntEnum]:
    choices = signal(msg, sig).choices or {}
    return enum.IntEnum(name, {str(label): int(value) for value, label in sorted(choices.items())})


# The VAL_ tables. The messages named are the ones whose table is the complete set (PARAM_REQUEST's
# param_op lacks NONE, which only a response carries).
NmtCommand = _enum("NmtCommand", "NMT", "nmt_command")
DriverState = _enum("DriverState", "HEARTBEAT", "hb_state")
Mode = _enum("Mode", "SETPOINT", "mode")
ParamOp = _enum("ParamOp", "PARAM_RESPONSE", "param_op")
ParamStatus = _enum("ParamStatus", "PARAM_RESPONSE", "param_status")


def frac_bits(msg: str, sig: str) -> int:
    """n where the signal's scale is exactly 2^-n (the Q format the wire carries). ValueError for
    a scale that is not a power of two."""
    s = signal(msg, sig)
    m, e = math.frexp(s.scale)
    if m != 0.5 or s.offset != 0:
        raise ValueError(f"{msg}.{sig}: scale {s.scale} offset {s.offset} is not a pure power of two")
    return 1 - e


def lsb_per_unit(msg: str, sig: str) -> int:
    """2^frac_bits: raw value per physical unit."""
    return 1 << frac_bits(msg, sig)


def physical_range(msg: str, sig: str) -> tuple[float, float]:
    """The DBC's [min, max] of a signal in its unit."""
    s = signal(msg, sig)
    return float(s.minimum), float(s.maximum)


def raw_range(msg: str, sig: str) -> tuple[int, int]:
    """The DBC's range as raw integers (the physical range times 2^frac_bits, inward)."""
    lo, hi = physical_range(msg, sig)
    s = signal(msg, sig)
    return math.ceil((lo - s.offset) / s.scale - 1e-9), math.floor((hi - s.offset) / s.scale + 1e-9)
