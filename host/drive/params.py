"""The drive's parameters by name, as the table firmware/include/jfw_params.def has them (index,
unit, range, integer, default): values in their units for a person, micro-units (value * 10^6, int64)
on the wire. Every value is checked here before it is sent: a value the drive would refuse is
refused with its allowed range and unit instead of a PARAM_RESPONSE OUT_OF_RANGE."""
from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass
from decimal import Decimal
from pathlib import Path
from typing import Mapping

from host.control.params import PARAM_TABLE, SPEC, ParamSpec
from host.drive.errors import ParameterError

MICRO = 1_000_000


@dataclass(frozen=True)
class ParamValue:
    spec: ParamSpec
    micro: int

    @property
    def value(self) -> int | float:
        return self.micro // MICRO if self.spec.integer else self.micro / MICRO

    def text(self) -> str:
        """The exact decimal of the micro-units (no float rounding): what a dump writes."""
        if self.spec.integer:
            return str(self.micro // MICRO)
        sign = "-" if self.micro < 0 else ""
        whole, frac = divmod(abs(self.micro), MICRO)
        return f"{sign}{whole}.{frac:06d}".rstrip("0").rstrip(".") if frac else f"{sign}{whole}.0"


def spec(name_or_index: str | int) -> ParamSpec:
    """The table's row of a parameter, by name or index; ParameterError naming the known ones."""
    if isinstance(name_or_index, int) and not isinstance(name_or_index, bool):
        if 0 <= name_or_index < len(PARAM_TABLE):
            return PARAM_TABLE[name_or_index]
        raise ParameterError(f"parameter index {name_or_index}: the table has 0..{len(PARAM_TABLE) - 1}")
    if name_or_index in SPEC:
        return SPEC[name_or_index]
    close = [p.name for p in PARAM_TABLE if str(name_or_index) in p.name or p.name in str(name_or_index)]
    hint = f" (did you mean {', '.join(close)}?)" if close else ""
    raise ParameterError(f"unknown parameter {name_or_index!r}{hint}; `drive params N dump` lists them")


def range_text(p: ParamSpec) -> str:
    lo, hi = ParamValue(p, p.min_micro).text(), ParamValue(p, p.max_micro).text()
    return f"[{lo}, {hi}] {p.unit}".rstrip() + (" (an integer)" if p.integer else "")


def _shown(value: object) -> str:
    r = repr(value)
    return r if len(r) <= 40 else r[:37] + "..."


def to_micro(p: ParamSpec, value: object) -> int:
    """`value` (a number, or its text) in micro-units, checked against the table: ParameterError
    naming the parameter, the allowed range and unit, for the wrong type or a value outside it."""
    if isinstance(value, bool) or not isinstance(value, (int, float, str, Decimal)):
        raise ParameterError(f"{p.name}: {_shown(value)} is not a number ({type(value).__name__}); "
                             f"allowed {range_text(p)}")
    try:
        d = Decimal(str(value).strip()) if not isinstance(value, float) else Decimal(repr(value))
    except (ArithmeticError, ValueError):
        raise ParameterError(f"{p.name}: {_shown(value)} is not a number; allowed {range_text(p)}") from None
    if not d.is_finite():
        raise ParameterError(f"{p.name}: {_shown(value)} is not finite; allowed {range_text(p)}")
    if abs(d) > Decimal(2) ** 63 / MICRO:
        raise ParameterError(f"{p.name}: {_shown(value)} is outside the allowed range {range_text(p)}")
    if p.integer and d != d.to_integral_value():
        raise ParameterError(f"{p.name}: {_shown(value)} is not an integer; allowed {range_text(p)}")
    scaled = d * MICRO
    if scaled != scaled.to_integral_value():
        raise ParameterError(f"{p.name}: {_shown(value)} has more than 6 decimals: the drive holds micro-units")
    micro = int(scaled)
    if not p.min_micro <= micro <= p.max_micro:
        raise ParameterError(f"{p.name}: {_shown(value)} is outside the allowed range {range_text(p)}")
    return micro


def dump_text(values: Mapping[str, ParamValue], header: str) -> str:
    """A TOML parameter file: one key per parameter, the unit and range in a comment, exact values."""
    lines = [f"# {line}" for line in header.splitlines()] + [""]
    for name, v in values.items():
        body = v.text() if v.spec.integer else v.text()
        lines.append(f"{name} = {body}    # {v.spec.unit or '1'}, {range_text(v.spec)}; index {v.spec.index}")
    return "\n".join(lines) + "\n"


def load_file(path: str | Path) -> dict[str, int]:
    """A parameter TOML (what dump_text writes, or a subset): name -> micro-units, every key and
    value checked. ParameterError names the file, the key and what is wrong (an unknown key too)."""
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text())
    except OSError as e:
        raise ParameterError(f"{path}: cannot read it ({e.strerror or e})") from None
    except tomllib.TOMLDecodeError as e:
        raise ParameterError(f"{path}: not TOML ({e})") from None
    out = {}
    for key, value in data.items():
        try:
            p = spec(key)
        except ParameterError as e:
            raise ParameterError(f"{path}: {e}") from None
        if isinstance(value, float) and not math.isfinite(value):
            raise ParameterError(f"{path}: {key}: {value!r} is not finite; allowed {range_text(p)}")
        try:
            out[key] = to_micro(p, value)
        except ParameterError as e:
            raise ParameterError(f"{path}: {e}") from None
    return out
