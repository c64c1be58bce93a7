"""What the bus authentication (issue 23) costs the Cortex-M4: firmware/port/cortex-m4/secoc_cost.c
in QEMU (mps2-an386, -icount), the instructions of the key set-up and of a MAC and its check per
frame length, to out/bench/secoc.json (`make bench`'s secoc part). Instructions, not cycles (see
host/pil/cost.py); the estimate at 170 MHz uses its CPI.

    python -m host.pil.secoc_cost [--out out/bench/secoc.json]
"""
from __future__ import annotations

import argparse
import json
import re
import subprocess
import sys
from pathlib import Path

from host.errors import PilError
from host.paths import FW_BUILD
from host.pil.cost import CPI_ASSUMED, CYCLE_ASSUMPTION, F_CLK_HZ
from host.pil.target import find_emulator

IMAGE = FW_BUILD / "m4pil" / "secoc_cost.elf"
LINE = re.compile(r"^secoc: (cmac_init|mac|verify)(?: len=(\d+))? instructions=(\d+)$")
AES_BLOCK_BYTES, AUTH_OVERHEAD_BYTES = 16, 6      # the MAC's input: data id (2) + payload + freshness (4)


def measure(timeout_s: float = 120.0) -> dict:
    """The figures of one run of the image; PilError when it is missing or fails."""
    if not IMAGE.exists():
        raise PilError(f"{IMAGE} is missing: run `make pil` (or make -C firmware/port/cortex-m4)")
    emu = find_emulator(IMAGE)
    try:
        r = subprocess.run(emu.command(), capture_output=True, text=True, timeout=timeout_s)
    except subprocess.TimeoutExpired as e:
        raise PilError(f"the SecOC cost image did not finish within {timeout_s:g} s") from e
    if r.returncode != 0 or "secoc: done" not in r.stdout:
        raise PilError(f"the SecOC cost image failed (exit {r.returncode}): {(r.stdout + r.stderr).strip()[-400:]}")
    out: dict = {"cmac_init": None, "mac": {}, "verify": {}}
    for ln in r.stdout.splitlines():
        m = LINE.match(ln.strip())
        if m is None:
            continue
        what, length, n = m.group(1), m.group(2), int(m.group(3))
        if what == "cmac_init":
            out["cmac_init"] = n
        else:
            out[what][int(length)] = n
    return out


def report(fig: dict) -> dict:
    blocks = {n: -(-(n + AUTH_OVERHEAD_BYTES) // AES_BLOCK_BYTES) for n in fig["mac"]}
    us = {n: v * CPI_ASSUMED / F_CLK_HZ * 1e6 for n, v in fig["verify"].items()}
    return {"what": "Cortex-M4 instructions (QEMU mps2-an386, -icount shift=0, mean of 200 calls) of the key "
                    "set-up (jfw_cmac_init, once per key) and per frame of jfw_secoc_mac (a sender) and "
                    "jfw_secoc_verify (a receiver) at the payload lengths of the frames it protects; "
                    "AES-128 blocks per MAC = ceil((len + 6) / 16)",
            "cmac_init_instructions": fig["cmac_init"],
            "mac_instructions_by_payload_bytes": fig["mac"], "verify_instructions_by_payload_bytes": fig["verify"],
            "aes_blocks_by_payload_bytes": blocks,
            "verify_us_at_170mhz_estimate": {n: round(v, 2) for n, v in us.items()},
            "cycle_assumption": CYCLE_ASSUMPTION}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m host.pil.secoc_cost", description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", default="out/bench/secoc.json")
    ns = ap.parse_args(argv)
    try:
        res = report(measure())
    except PilError as e:
        print(f"error: {e}", file=sys.stderr)
        return 1
    Path(ns.out).parent.mkdir(parents=True, exist_ok=True)
    Path(ns.out).write_text(json.dumps(res, indent=1))
    print(json.dumps({k: v for k, v in res.items() if k != "cycle_assumption"}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
