"""candump -L logs of the bus, read and written with python-can's own `can.io` (CanutilsLogReader
and CanutilsLogWriter): the format `candump -L`, `can_log` and `python -m cantools decode` share.

    frames = read_log(Path("out/hil/can.log"))      # [(t_s, can_id, data, is_fd)], data frames only
    write_log(path, frames, channel="vcan0")
"""
from __future__ import annotations

import collections
import dataclasses
from pathlib import Path
from typing import Iterable

import can

from host.canbus import wire

LoggedFrame = tuple[float, int, bytes, bool]      # (time s, 11-bit CAN id, data, CAN FD)


def read_log(path: Path) -> list[LoggedFrame]:
    """Every standard-id data frame of a candump -L log, in order; extended ids, remote and error
    frames (a flood has them) are not flexjoint's and are left out. A line the reader cannot parse
    (a log cut off by a killed logger) ends the log there."""
    frames: list[LoggedFrame] = []
    if not path.exists():
        return frames
    with can.CanutilsLogReader(path) as reader:
        it = iter(reader)
        while True:
            try:
                m = next(it)
            except StopIteration:
                break
            except (ValueError, IndexError):
                break          # the last line of a log whose writer was killed mid-line
            if m.is_error_frame or m.is_remote_frame or m.is_extended_id:
                continue
            frames.append((float(m.timestamp), int(m.arbitration_id), bytes(m.data), bool(m.is_fd)))
    return frames


def write_log(path: Path, frames: Iterable[LoggedFrame], channel: str = "vcan0") -> None:
    """Frames as a candump -L log (CAN FD frames with bit-rate switch, as the DBC has them)."""
    with can.CanutilsLogWriter(path, channel=channel) as writer:
        for t, cid, data, fd in frames:
            writer.on_message_received(can.Message(timestamp=t, arbitration_id=cid, data=data, is_fd=fd,
                                                   bitrate_switch=fd, is_extended_id=False, channel=channel))


def log_stats(log: Path, cycles: int) -> dict:
    """The frames of the log counted by DBC message, and the drivers' last TELEMETRY."""
    by_msg: collections.Counter[str] = collections.Counter()
    telemetry: dict[int, dict] = {}
    for _, cid, data, _ in read_log(log):
        try:
            msg_type, node = wire.split_id(cid)
        except wire.WireError:
            by_msg["unknown"] += 1
            continue
        by_msg[msg_type.DBC_NAME] += 1
        if msg_type is wire.Telemetry:
            try:
                _, msg = wire.decode(cid, data)
            except wire.WireError:
                by_msg["TELEMETRY_invalid"] += 1
                continue
            telemetry[node] = dataclasses.asdict(msg)
    total = sum(by_msg.values())
    return {"frames": total, "by_message": dict(by_msg), "telemetry_last": telemetry,
            "frames_per_cycle_logged": total / cycles if cycles else 0.0}
