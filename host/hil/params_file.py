"""joint_fw's parameter files, and the limit/watchdog fields a rig writes per timing mode."""
from __future__ import annotations

import dataclasses
from typing import Mapping

from host.control.fw import to_micro
from host.control.params import LIMIT_FIELDS, JointControlParams

# Lockstep: the driver supervises SYNC in wall time (it steps only on SYNC). UML stalls the whole
# machine for up to ~0.2 s now and then, and the Python plant pauses too (GC, a slow cycle), so a
# lockstep run gets 2 s (2000 periods) before a missing SYNC is a fault; ENCODER and SETPOINT are
# counted per SYNC (deterministic), they keep the core's default.
LOCKSTEP_LIMITS = {"wd_sync_timeout_periods": 2000}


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


# Paced: the drivers tick their watchdog on their own clock while the Python plant sends on its
# own, which inside UML is late by tens of periods now and then (measured: up to ~40 in a 5 s run);
# 50 periods keep such a run from faulting spuriously. A drive with a real-time host keeps the
# core's default of 10.
PACED_LIMITS = {"wd_encoder_timeout_periods": 50, "wd_setpoint_timeout_periods": 50}


def watchdog_limits(mode: str) -> dict[str, int]:
    """The limit/watchdog fields a rig writes for a timing mode (values in their units)."""
    return dict(LOCKSTEP_LIMITS) if mode == "lockstep" else dict(PACED_LIMITS)
