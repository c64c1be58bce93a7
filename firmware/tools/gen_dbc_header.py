"""Writes build/gen/fj_dbc.h: per signal of dbc/flexjoint.dbc its raw range (the DBC's [min|max]
in raw units: (phys - offset) / scale, rounded) and, for a power-of-two scale 2^-n, its binary point
n, and its start bit (little endian, as the DBC's every signal: FJ_DBC_<MSG>_<SIG>_START), as
integer #defines, and the slot count of each group message (FJ_DBC_<MSG>_SLOTS). cantools' generated fj_can.h has the pack/unpack, the VAL_ tables
(*_CHOICE) and *_is_in_range, but no constant a static assertion or a shift could use: this header
is the DBC's numbers for the C side, so that nothing there retypes them.

    python tools/gen_dbc_header.py DBC OUT
"""
from __future__ import annotations

import os
import sys
from fractions import Fraction

import cantools


def main(dbc: str, out: str) -> None:
    db = cantools.database.load_file(dbc)
    lines = ["/* fj_dbc.h - generated from flexjoint.dbc by firmware/tools/gen_dbc_header.py: do not edit. */",
             "#ifndef FJ_DBC_H", "#define FJ_DBC_H", ""]
    for msg in sorted(db.messages, key=lambda m: m.frame_id):
        for sig in msg.signals:
            name = f"FJ_DBC_{msg.name}_{sig.name}".upper()
            scale = Fraction(sig.scale)   # the float itself: a power of two is exact in it
            offset = Fraction(str(sig.offset))
            for tag, phys in (("RAW_MIN", sig.minimum), ("RAW_MAX", sig.maximum)):
                if phys is None:
                    continue
                # rounded to nearest as cantools' *_is_in_range rounds (6.3 rad in Q24 is not
                # whole): the two C views of the range agree to the LSB
                raw = (Fraction(str(phys)) - offset) / scale
                v = int(raw.numerator * 2 + raw.denominator) // (2 * raw.denominator) if raw >= 0 \
                    else -((-raw.numerator * 2 + raw.denominator) // (2 * raw.denominator))
                # INT64_MIN has no literal form; write it as an expression
                lit = f"({v + 1}LL - 1)" if v == -(1 << 63) else (f"{v}LL" if abs(v) >= 1 << 31 else str(v))
                lit = f"({lit})" if v < 0 and not lit.startswith("(") else lit
                if v >= 1 << 63:
                    lit = f"{v}ULL"
                lines.append(f"#define {name}_{tag} {lit}")
            if scale.numerator == 1 and scale.denominator & (scale.denominator - 1) == 0:
                lines.append(f"#define {name}_BP {scale.denominator.bit_length() - 1}   /* scale 2^-n */")
            if sig.byte_order == "little_endian":
                lines.append(f"#define {name}_START {sig.start}")
        # a group message's slots (signals named <name>_1.._n, layout 2): the slot count the
        # node's slot tables are checked against
        slots = {int(sig.name.rsplit("_", 1)[1]) for sig in msg.signals if sig.name.rsplit("_", 1)[-1].isdigit()}
        if slots:
            lines.append(f"#define FJ_DBC_{msg.name.upper()}_SLOTS {max(slots)}")
        lines.append("")
    lines += ["#endif /* FJ_DBC_H */", ""]
    tmp = f"{out}.{os.getpid()}"
    with open(tmp, "w") as f:
        f.write("\n".join(lines))
    os.replace(tmp, out)


if __name__ == "__main__":
    if len(sys.argv) != 3:
        sys.exit(__doc__)
    main(sys.argv[1], sys.argv[2])
