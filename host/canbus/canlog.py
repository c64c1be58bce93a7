"""candump -L logs of the bus, read and written with python-can's own `can.io` (CanutilsLogReader
and CanutilsLogWriter): the format `candump -L`, `can_log` and `python -m cantools decode` share.

    frames = read_log(Path("out/hil/can.log"))      # [(t_s, can_id, data, is_fd)], data frames only
    write_log(path, frames, channel="vcan0")
"""
from __future__ import annotations

import collections
import dataclasses
import io
import re
from pathlib import Path
from typing import Iterable

import can

from host.canbus import wire

LoggedFrame = tuple[float, int, bytes, bool]      # (time s, 11-bit CAN id, data, CAN FD)


# The shape of one candump -L line: "(time) iface id#data", "id##<flags>data" for CAN FD, "id#R"
# for a remote frame (python-can's reader parses it; this only keeps a damaged line away from it).
_LINE = re.compile(r"^\(\d+(\.\d+)?\) \S+ [0-9A-Fa-f]{3}([0-9A-Fa-f]{5})?#(#[0-9A-Fa-f])?([0-9A-Fa-f]{2})*(R\d*)?( [RT])?$")


def read_log(path: Path, skipped: collections.Counter | None = None) -> list[LoggedFrame]:
    """Every standard-id data frame of a candump -L log, in order. What is not one is counted in
    `skipped` (if given) by kind: lines that are not candump lines (e.g. the last line of a log
    whose writer was killed mid-line), error frames, remote frames and extended ids (a flood has
    them; none is flexjoint's)."""
    skipped = collections.Counter() if skipped is None else skipped
    if not path.exists():
        return []
    good = []
    for line in path.read_text(errors="replace").splitlines():
        line = line.strip()
        if not line:
            continue
        if _LINE.match(line):
            good.append(line)
        else:
            skipped["unparsed_lines"] += 1
    frames: list[LoggedFrame] = []
    with can.CanutilsLogReader(io.StringIO("\n".join(good) + "\n")) as reader:
        for m in reader:
            if m.is_error_frame:
                skipped["error_frames"] += 1
            elif m.is_remote_frame:
                skipped["remote_frames"] += 1
            elif m.is_extended_id:
                skipped["extended_id_frames"] += 1
            else:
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
    skipped: collections.Counter[str] = collections.Counter()
    telemetry: dict[int, dict] = {}
    for _, cid, data, _ in read_log(log, skipped):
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
    return {"frames": total, "by_message": dict(by_msg), "not_data_frames": dict(skipped),
            "telemetry_last": telemetry, "frames_per_cycle_logged": total / cycles if cycles else 0.0}
