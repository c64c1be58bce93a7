"""joint_fw's parameter files: every parameter of a joint as 'name value' lines, micro-unit exact.

The watchdog timeouts are left to the drivers' own defaults for their timing mode (the node's factory
block, firmware/dbc/README.md "Protocol"): 1000 periods for the SYNC a lockstep driver supervises in
wall time (UML stalls for up to ~0.2 s, the Python plant pauses for its GC), 10 for ENCODER and
SETPOINT counted per SYNC in lockstep, and a longer one in paced mode, where the driver counts them
on its own clock against a plant that is late by tens of periods now and then. A rig that wants
other values passes them as `limits`."""
from __future__ import annotations

import dataclasses
from typing import Mapping

from host.control.fw import to_micro
from host.control.params import LIMIT_FIELDS, JointControlParams

def params_file_text(p, limits: Mapping[str, float] | None = None) -> str:
    """joint_fw's --params file for one joint (a JointControlParams):
    'name value' lines, the values exactly the micro-units the in-process core gets. `limits`
    adds limit/watchdog fields (jointfw.h names, values in their units); the others keep the
    core's defaults."""
    def line(name: str, m: int) -> str:
        sign = "-" if m < 0 else ""
        return f"{name} {sign}{abs(m) // 1_000_000}.{abs(m) % 1_000_000:06d}"

    lines = ["# joint_fw parameters (micro-unit exact), written by host.hil.params_file"]
    for f in dataclasses.fields(JointControlParams):
        lines.append(line(f.name, to_micro(getattr(p, f.name), f.name)))
    for name, value in (limits or {}).items():
        if name not in LIMIT_FIELDS:
            raise ValueError(f"params_file_text: unknown limit {name!r} (one of {LIMIT_FIELDS})")
        lines.append(line(name, round(value * 1_000_000)))
    return "\n".join(lines) + "\n"

