"""Copies cantools' fj_can.c without the *_is_in_phys_range(double) functions.

cantools generate_c_source --no-floating-point-numbers drops the encode/decode helpers but still
defines one double-valued range check per signal; on a soft-float target they pull in the
__aeabi_d* routines (make cross rejects any). Nothing in the firmware calls them (the integer
*_is_in_range are kept), so the M4 build compiles this copy.

    python tools/strip_phys_range.py IN.c OUT.c
"""
from __future__ import annotations

import os
import re
import sys

FUNC = re.compile(r"^bool \w+_is_in_phys_range\(double value\)\n\{\n(?:.*\n)*?\}\n\n?", re.M)


def main(src: str, dst: str) -> None:
    text = open(src).read()
    out, n = FUNC.subn("", text)
    if re.search(r"\b(double|float)\b", out):
        sys.exit(f"strip_phys_range: {src} has floating point outside *_is_in_phys_range: cantools changed")
    tmp = f"{dst}.{os.getpid()}"
    with open(tmp, "w") as f:
        f.write(f"/* {os.path.basename(src)} without its {n} *_is_in_phys_range(double) functions"
                " (firmware/tools/strip_phys_range.py) */\n" + out)
    os.replace(tmp, dst)


if __name__ == "__main__":
    if len(sys.argv) != 3:
        sys.exit(__doc__)
    main(sys.argv[1], sys.argv[2])
