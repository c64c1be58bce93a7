"""Worst-case frame times and bus load of the flexjoint wire (what firmware/dbc/README.md quotes),
from the frame lengths and formats of the DBC, for both cyclic layouts:

- "per_joint" (layout 1, the default): SYNC + ENCODER, SETPOINT and TORQUE per joint;
- "grouped" (layout 2, issue 13): per group of wire.group_size() joints one CYCLE from the bus
  master (the SYNC of the group with each slot's encoder count and references), and one slim
  TORQUE_SLIM per joint (a driver's frame cannot be shared); the step telemetry rides in
  TELEMETRY_STEP at the decimated rate, in place of TELEMETRY.

    python -m host.canbus.busload --help
"""
from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

from host.canbus import wire
from host.canbus.dbc import message as _message

NOMINAL_BITRATE_BPS = 1_000_000
DATA_BITRATE_BPS = 5_000_000


_FD_DLC = (12, 16, 20, 24, 32, 48, 64)


def _fd_length(n_bytes: int) -> int:
    """The shortest CAN FD data length that holds n_bytes."""
    return n_bytes if n_bytes <= 8 else next(d for d in _FD_DLC if d >= n_bytes)


def frame_bits(n_bytes: int, *, fd: bool, brs: bool = True) -> tuple[int, int]:
    """(bits at the nominal rate, bits at the data rate) of one 11-bit-id data frame with the most
    stuff bits possible, interframe space included.

    Classic CAN: 8n + 47 fixed bits (44 + 3 interframe) plus at most floor((34 + 8n - 1)/4) stuff
    bits in the 34 + 8n stuffed bits (Davis et al., 2007): 135 bits for 8 bytes.
    CAN FD: arbitration SOF..BRS (17 bits, up to 4 stuff bits) and CRC delimiter, ACK, EOF and
    interframe space (13 bits) at the nominal rate; ESI, DLC, data (5 + 8n bits, up to
    floor((5 + 8n)/4) stuff bits), the stuff count (4), the CRC (17 bits up to 16 bytes, 21 above)
    and its fixed stuff bits (6 or 7) at the data rate (all at the nominal rate without BRS).
    """
    if not fd:
        if not 0 <= n_bytes <= 8:
            raise ValueError("classic CAN carries 0..8 bytes")
        bits = 8 * n_bytes + 47 + (34 + 8 * n_bytes - 1) // 4
        return bits, 0
    if n_bytes not in (0, 1, 2, 3, 4, 5, 6, 7, 8, 12, 16, 20, 24, 32, 48, 64):
        raise ValueError(f"no CAN FD DLC for {n_bytes} bytes")
    nominal = 17 + 4 + 13
    crc, fixed = (17, 6) if n_bytes <= 16 else (21, 7)
    data = (5 + 8 * n_bytes) + (5 + 8 * n_bytes) // 4 + 4 + crc + fixed
    if not brs:
        return nominal + data, 0
    return nominal, data


def frame_time_us(n_bytes: int, *, fd: bool, brs: bool = True,
                  nominal_bps: int = NOMINAL_BITRATE_BPS, data_bps: int = DATA_BITRATE_BPS) -> float:
    nom, dat = frame_bits(n_bytes, fd=fd, brs=brs)
    return 1e6 * (nom / nominal_bps + dat / data_bps)


LAYOUTS = ("per_joint", "grouped")
SLOW_TELEMETRY = {"per_joint": "TELEMETRY", "grouped": "TELEMETRY_STEP"}   # the decimated frame
LOAD_LIMIT = 0.6          # issue 13: what one bus may carry, worst case


def cycle_frames(n_joints: int, layout: str = "per_joint", encoder_on_bus: bool = True) -> list[tuple[str, int]]:
    """(DBC message name, count) sent in one lockstep control period with n joints.
    encoder_on_bus False: the drives read their encoders on their boards (the plant I/O link), so
    layout 1 sends no ENCODER; layout 2's CYCLE keeps its length (its encoder slots stay unused)."""
    if n_joints < 1:
        raise ValueError("at least one joint")
    if layout == "per_joint":
        enc = [("ENCODER", n_joints)] if encoder_on_bus else []
        return [("SYNC", 1), *enc, ("SETPOINT", n_joints), ("TORQUE", n_joints)]
    if layout == "grouped":
        groups = math.ceil(n_joints / wire.group_size())
        return [("CYCLE", groups), ("TORQUE_SLIM", n_joints)]
    raise ValueError(f"layout {layout!r}: one of {LAYOUTS}")


def _is_auth_signal(name: str) -> bool:
    """The authentication's signals (issue 23): the MACs, freshness values, session, run id, and
    the count of frames that failed."""
    return name.startswith("secoc_") or name in ("nmt_run_id", "auth_fail_count")


def frame_length(name: str, authenticated: bool = True) -> int:
    """Message `name`'s data length: the DBC's, or (authenticated=False) the shortest CAN FD length
    its other signals need, the frame as it was before the authentication's bytes (issue 23)."""
    m = _message(name)
    if authenticated:
        return m.length
    bits = max((s.start + s.length for s in m.signals if not _is_auth_signal(s.name)), default=0)
    return _fd_length(math.ceil(bits / 8)) if m.is_fd else m.length


def cycle_bus_load(n_joints: int = 2, *, layout: str = "per_joint", period_s: float = 1e-3,
                   nominal_bps: int = NOMINAL_BITRATE_BPS, data_bps: int = DATA_BITRATE_BPS,
                   heartbeat_hz: float = 10.0, telemetry_hz: float = 10.0,
                   encoder_on_bus: bool = True, authenticated: bool = True) -> dict[str, float]:
    """Worst-case share of the bus that n joints at 1/period_s use: the cyclic frames of
    `cycle_frames` plus HEARTBEAT and the layout's TELEMETRY (layout 2: TELEMETRY_STEP) at their
    rates. authenticated=False: the frames without the authentication's bytes (frame_length)."""
    t_us = 0.0
    frames = cycle_frames(n_joints, layout, encoder_on_bus)
    for name, count in frames:
        m = _message(name)
        t_us += count * frame_time_us(frame_length(name, authenticated), fd=m.is_fd, nominal_bps=nominal_bps,
                                      data_bps=data_bps)
    slow_us_per_s = 0.0
    for name, hz in (("HEARTBEAT", heartbeat_hz), (SLOW_TELEMETRY[layout], telemetry_hz)):
        m = _message(name)
        slow_us_per_s += n_joints * hz * frame_time_us(frame_length(name, authenticated), fd=m.is_fd,
                                                       nominal_bps=nominal_bps, data_bps=data_bps)
    load = (t_us / period_s + slow_us_per_s) * 1e-6
    return {"cycle_us": t_us, "load": load, "frames_per_cycle": float(sum(c for _, c in frames)),
            "nominal_bps": float(nominal_bps), "data_bps": float(data_bps)}


def _slot_bits(name: str) -> tuple[int, int]:
    """(header bits before slot 1, bits of one slot) of a group message, from the DBC layout."""
    sigs = _message(name).signals
    slot1 = [s for s in sigs if s.name.endswith("_1")]
    slot2 = [s for s in sigs if s.name.endswith("_2")]
    first = min(s.start for s in slot1)
    return first, min(s.start for s in slot2) - first


def _sender_us(name: str, n_joints: int, data_bps: int = DATA_BITRATE_BPS) -> float:
    """The fewest microseconds one sender needs for n joints' slots of group message `name` if
    its frames were sized to the robot (any split into frames of at most 64 bytes)."""
    head, slot = _slot_bits(name)
    best = math.inf
    for frames in range(1, n_joints + 1):
        per = [n_joints // frames + (i < n_joints % frames) for i in range(frames)]
        sizes = [math.ceil((head + slot * j) / 8) for j in per]
        if max(sizes) <= 64:
            best = min(best, sum(frame_time_us(_fd_length(b), fd=True, data_bps=data_bps) for b in sizes))
    return best


def sized_grouping_load(n_joints: int, period_s: float = 1e-3, *, torque_bytes: int | None = None,
                        data_bps: int = DATA_BITRATE_BPS) -> float:
    """The worst-case load (cyclic frames only) of layout 2's slots with every CYCLE frame sized to
    the robot: what no grouping of these signals beats, since the N TORQUE_SLIM frames are fixed
    and the master's slots take their fewest microseconds. `torque_bytes` and `data_bps`: what
    another TORQUE length or a faster data phase would give (firmware/dbc/README.md "Layout 2")."""
    t_us = _sender_us("CYCLE", n_joints, data_bps)
    tq = _message("TORQUE_SLIM").length if torque_bytes is None else torque_bytes
    t_us += n_joints * frame_time_us(tq, fd=True, data_bps=data_bps)
    return t_us * 1e-6 / period_s


def load_table(joints: range = range(1, 9), limit: float = LOAD_LIMIT) -> dict:
    """Frames per period and worst-case load at 1 kHz per joint count for both layouts, the
    largest count under `limit` for each, and the bound of a robot-sized grouping."""
    rows = []
    for n in joints:
        row: dict = {"joints": n}
        for lay in LAYOUTS:
            d = cycle_bus_load(n, layout=lay)
            row[lay] = {"frames_per_period": int(d["frames_per_cycle"]), "load": round(d["load"], 4),
                        "cycle_us": round(d["cycle_us"], 1)}
        row["sized_grouping_cyclic_load"] = round(sized_grouping_load(n), 4)
        row["grouped_without_authentication"] = {"load": round(cycle_bus_load(n, layout="grouped",
                                                                             authenticated=False)["load"], 4)}
        rows.append(row)
    largest = {lay: max((r["joints"] for r in rows if r[lay]["load"] < limit), default=0)
               for lay in (*LAYOUTS, "grouped_without_authentication")}
    return {"period_s": 1e-3, "nominal_bps": NOMINAL_BITRATE_BPS, "data_bps": DATA_BITRATE_BPS,
            "group_size": wire.group_size(), "limit": limit, "rows": rows,
            "largest_joint_count_under_limit": largest,
            "note": "worst-case bit stuffing; HEARTBEAT and TELEMETRY (layout 2: TELEMETRY_STEP) at "
                    "10 Hz per joint included in 'load', not in 'sized_grouping_cyclic_load'; "
                    "'grouped_without_authentication': layout 2's frames without the MACs and "
                    "freshness values of issue 23, as they were before it (firmware/dbc/README.md "
                    "\"Layout 2\", \"Authentication\")"}


def markdown(table: dict) -> str:
    """The README's table of `load_table`."""
    lines = ["| joints | layout 1: frames / period | load | layout 2: frames / period | load | "
             "layout 2 without the MACs |",
             "| --- | --- | --- | --- | --- | --- |"]
    for r in table["rows"]:
        a, b, u = r["per_joint"], r["grouped"], r["grouped_without_authentication"]
        lines.append(f"| {r['joints']} | {a['frames_per_period']} | {100 * a['load']:.1f} % | "
                     f"{b['frames_per_period']} | {100 * b['load']:.1f} % | {100 * u['load']:.1f} % |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description="Worst-case CAN bus load of both cyclic layouts for "
                                 "1..N joints at 1 kHz (CAN FD 1/5 Mbit/s), from the DBC.")
    ap.add_argument("--joints", type=int, default=8, help="largest joint count (default 8)")
    ap.add_argument("--json", type=Path, help="write the table here (make bench: out/bench/canlayout.json)")
    ap.add_argument("--markdown", action="store_true", help="print the README table")
    a = ap.parse_args(argv)
    table = load_table(range(1, a.joints + 1))
    if a.json:
        a.json.parent.mkdir(parents=True, exist_ok=True)
        a.json.write_text(json.dumps(table, indent=2))
    print(markdown(table) if a.markdown else json.dumps(table, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
