"""Recordings that robotics tools open: MCAP (Foxglove, PlotJuggler) with one channel per CAN id the
DBC describes (topic /flexjoint/<MESSAGE> for a broadcast message, /flexjoint/<MESSAGE>/node<N> or
/group<G> for one addressed to a node or a group, so a per-joint plot is one topic), each message
the frame's signals decoded to physical values by the DBC (units in the schema), as JSON with a
JSON schema derived from the DBC, once per message.

log_time and publish_time are both the frame's receive time (the kernel's timestamp on socketcan,
python-can's elsewhere): the recorders (the C logger, python-can's reader) keep one time per frame,
as a candump log does. The frame's bus time is also in each message (`bus_time_s`). E2E is not
judged here: a corrupted frame is recorded as it was received (`host.canbus.wire.decode` judges it). A frame the DBC does not describe,
or whose length is wrong, goes to /flexjoint/undecoded with its id and bytes: none is dropped.
"""
from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import BinaryIO, Iterable

import cantools
from mcap.writer import CompressionType, Writer

from host.canbus import canlog, wire
from host.paths import DBC

UNDECODED_TOPIC = "/flexjoint/undecoded"


def signal_schema(sig) -> dict:
    integer = sig.scale == 1 and sig.offset == 0 and not sig.is_float
    s: dict = {"type": "integer" if integer else "number"}
    desc = [sig.unit] if sig.unit else []
    if sig.comment:
        desc.append(sig.comment if isinstance(sig.comment, str) else str(sig.comment))
    if desc:
        s["description"] = "; ".join(desc)
    if sig.minimum is not None:
        s["minimum"] = sig.minimum
    if sig.maximum is not None:
        s["maximum"] = sig.maximum
    return s


def message_schema(msg) -> dict:
    """A JSON schema of one DBC message: its signals (physical values, the unit in each
    description), and the frame's CAN id, node (or group) and bus time."""
    props = {"can_id": {"type": "integer"}, "node": {"type": ["integer", "null"]},
             "bus_time_s": {"type": "number", "description": "s, the bus's receive time"}}
    props.update({s.name: signal_schema(s) for s in msg.signals})
    return {"title": msg.name, "type": "object", "properties": props,
            "description": msg.comment if isinstance(msg.comment, str) else ""}


def topic_of(can_id: int) -> tuple[str, str] | None:
    """(topic, DBC message name) of a CAN id, None if the DBC does not describe it."""
    try:
        t, n = wire.split_id(can_id)
    except wire.WireError:
        return None                 # not a flexjoint id: the caller files it as undecoded
    if n is None:
        return f"/flexjoint/{t.DBC_NAME}", t.DBC_NAME
    kind = "group" if t in wire.GROUP_TYPES else "node"
    return f"/flexjoint/{t.DBC_NAME}/{kind}{n}", t.DBC_NAME


@dataclass
class McapStats:
    frames: int = 0
    decoded: int = 0
    undecoded: int = 0
    channels: int = 0


class McapLog:
    """An MCAP file being written, frame by frame (add), closed by finish()."""

    def __init__(self, out: BinaryIO, db: cantools.database.can.Database | None = None) -> None:
        self.db = db if db is not None else cantools.database.load_file(str(DBC))
        self.w = Writer(out, compression=CompressionType.ZSTD)
        self.w.start(profile="", library="flexjoint")
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, int] = {}
        self.stats = McapStats()

    def _channel(self, topic: str, name: str | None) -> int:
        if topic in self._channels:
            return self._channels[topic]
        if name is None:
            schema = {"title": "undecoded", "type": "object",
                      "properties": {"can_id": {"type": "integer"}, "data_hex": {"type": "string"},
                                     "bus_time_s": {"type": "number"}}}
            key = "undecoded"
        else:
            schema, key = message_schema(self.db.get_message_by_name(name)), name
        if key not in self._schemas:
            self._schemas[key] = self.w.register_schema(name=f"flexjoint.{key}", encoding="jsonschema",
                                                        data=json.dumps(schema).encode())
        cid = self.w.register_channel(topic=topic, message_encoding="json", schema_id=self._schemas[key])
        self._channels[topic] = cid
        self.stats.channels += 1
        return cid

    def add(self, bus_time_s: float, can_id: int, data: bytes, log_time_s: float | None = None) -> None:
        self.stats.frames += 1
        log_ns = round((bus_time_s if log_time_s is None else log_time_s) * 1e9)
        bus_ns = round(bus_time_s * 1e9)
        tm = topic_of(can_id)
        body = None
        if tm is not None:
            topic, name = tm
            msg = self.db.get_message_by_name(name)
            if len(data) == msg.length:
                vals = msg.decode(bytes(data), decode_choices=False, scaling=True)
                _, n = wire.split_id(can_id)
                body = {"can_id": can_id, "node": n, "bus_time_s": bus_time_s,
                        **{k: (float(v) if isinstance(v, float) else int(v)) for k, v in vals.items()}}
                ch = self._channel(topic, name)
                self.stats.decoded += 1
        if body is None:
            ch = self._channel(UNDECODED_TOPIC, None)
            body = {"can_id": can_id, "data_hex": bytes(data).hex(), "bus_time_s": bus_time_s}
            self.stats.undecoded += 1
        self.w.add_message(channel_id=ch, log_time=log_ns, publish_time=bus_ns, data=json.dumps(body).encode(),
                           sequence=self.stats.frames)

    def finish(self) -> McapStats:
        self.w.finish()
        return self.stats


def convert(candump: Path, out: Path, frames: Iterable[canlog.LoggedFrame] | None = None) -> McapStats:
    """Every frame of a candump -L log into an MCAP file."""
    frames = canlog.read_log(candump) if frames is None else frames
    tmp = out.with_name(out.name + ".part")
    with open(tmp, "wb") as f:
        log = McapLog(f)
        for t, cid, data, _fd in frames:
            log.add(t, cid, data)
        stats = log.finish()
    tmp.replace(out)
    return stats
