"""Layout 2's slots (firmware/dbc/README.md "Layout 2"): a CYCLE frame carries, per slot 1..group_size(),
one node's encoder count and references, each marked by its bit in enc_valid / sp_valid. Which
group and slot a node has is host/canbus/ids.py (group_slot)."""
from __future__ import annotations

from host.canbus.errors import WireError
from host.canbus.messages import Cycle, Mode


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
