"""Worst-case frame times and bus load of the flexjoint wire (what firmware/dbc/README.md quotes),
from the frame lengths and formats of the DBC."""
from __future__ import annotations

from host.canbus.dbc import message as _message

NOMINAL_BITRATE_BPS = 1_000_000
DATA_BITRATE_BPS = 5_000_000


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


def cycle_frames(n_joints: int) -> list[tuple[str, int]]:
    """(DBC message name, count) sent in one lockstep control period with n joints."""
    return [("SYNC", 1), ("ENCODER", n_joints), ("SETPOINT", n_joints), ("TORQUE", n_joints)]


def cycle_bus_load(n_joints: int = 2, *, period_s: float = 1e-3, nominal_bps: int = NOMINAL_BITRATE_BPS,
                   data_bps: int = DATA_BITRATE_BPS, heartbeat_hz: float = 10.0,
                   telemetry_hz: float = 10.0) -> dict[str, float]:
    """Worst-case share of the bus that n joints at 1/period_s use: the cyclic frames of
    `cycle_frames` plus HEARTBEAT and TELEMETRY at their rates."""
    t_us = 0.0
    for name, count in cycle_frames(n_joints):
        m = _message(name)
        t_us += count * frame_time_us(m.length, fd=m.is_fd, nominal_bps=nominal_bps, data_bps=data_bps)
    slow_us_per_s = 0.0
    for name, hz in (("HEARTBEAT", heartbeat_hz), ("TELEMETRY", telemetry_hz)):
        m = _message(name)
        slow_us_per_s += n_joints * hz * frame_time_us(m.length, fd=m.is_fd, nominal_bps=nominal_bps,
                                                       data_bps=data_bps)
    load = (t_us / period_s + slow_us_per_s) * 1e-6
    return {"cycle_us": t_us, "load": load, "frames_per_cycle": float(sum(c for _, c in cycle_frames(n_joints))),
            "nominal_bps": float(nominal_bps), "data_bps": float(data_bps)}
