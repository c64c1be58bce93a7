"""The CAN ids of the flexjoint wire, CANopen's addressing: CAN id = base id (the DBC's) + node id
1..127 for per-node messages (function code in id bits 10..7, node id in bits 6..0); NMT and SYNC
are broadcast; layout 2's group messages (CYCLE) are addressed by group: the DBC's id + group - 1,
a node reading slot group_slot(node)[1] of its group's frame."""
from __future__ import annotations

import functools
from typing import Iterable

from host.canbus.dbc import message as _message
from host.canbus.errors import WireError
from host.canbus.messages import GROUP_TYPES, MESSAGE_TYPES, Cycle, Sync

NODE_ID_MIN = 1
NODE_ID_MAX = 127
NODE_ID_MASK = 0x07F          # CAN id bits 6..0: node id
FUNCTION_MASK = 0x780         # CAN id bits 10..7: function code (cantools decode -m 0x780)
GROUP_MIN = 1                 # group messages (CYCLE): CAN id = the DBC's + group - 1


@functools.cache
def _type_by_base_id() -> dict[int, type]:
    return {_message(t.DBC_NAME).frame_id: t for t in MESSAGE_TYPES}


def base_id(msg_type: type) -> int:
    return _message(msg_type.DBC_NAME).frame_id


def can_id(msg_type: type, node: int | None = None) -> int:
    """The CAN id of `msg_type` for `node` (None for the broadcast NMT and SYNC; for the group
    messages of GROUP_TYPES, `node` is the group 1..GROUP_MAX: the DBC's id is group 1's)."""
    if msg_type in GROUP_TYPES:
        return base_id(msg_type) + check_group(node) - GROUP_MIN
    if msg_type.PER_NODE:
        check_node(node)
        return base_id(msg_type) + node
    if node is not None:
        raise WireError(f"{msg_type.DBC_NAME} is broadcast and takes no node id (got {node})")
    return base_id(msg_type)


def can_ids(msg_types: Iterable[type], nodes: Iterable[int]) -> list[int]:
    """The CAN ids of these per-node messages of these nodes (a receive filter's list)."""
    nodes = list(nodes)
    return [can_id(t, n) for t in msg_types for n in nodes]


def split_id(can_id_: int) -> tuple[type, int | None]:
    """(message type, node id or None) of a CAN id; WireError for an id not in the DBC. For a
    group message the second value is its group."""
    for t in GROUP_TYPES:
        g = can_id_ - base_id(t) + GROUP_MIN
        if GROUP_MIN <= g <= GROUP_MAX:
            return t, g
    types = _type_by_base_id()
    if can_id_ in types and not types[can_id_].PER_NODE:
        return types[can_id_], None
    node = can_id_ & NODE_ID_MASK
    base = can_id_ & ~NODE_ID_MASK
    t = types.get(base)
    if t is None or not t.PER_NODE or not NODE_ID_MIN <= node <= NODE_ID_MAX:
        raise WireError(f"CAN id 0x{can_id_:03X} is not a flexjoint message")
    return t, node


def check_node(node: int | None) -> int:
    if not isinstance(node, int) or isinstance(node, bool) or not NODE_ID_MIN <= node <= NODE_ID_MAX:
        raise WireError(f"node id must be an int in {NODE_ID_MIN}..{NODE_ID_MAX}, got {node!r}")
    return node


def check_group(group: int | None) -> int:
    if not isinstance(group, int) or isinstance(group, bool) or not GROUP_MIN <= group <= GROUP_MAX:
        raise WireError(f"group must be an int in {GROUP_MIN}..{GROUP_MAX}, got {group!r}")
    return group


@functools.cache
def group_size() -> int:
    """Joints per group message: the DBC's slots of CYCLE (enc_count_1..)."""
    return sum(1 for s in _message("CYCLE").signals if s.name.startswith("enc_count_"))


def group_slot(node: int) -> tuple[int, int]:
    """(group, slot 1..group_size()) of a node: the frame it reads and its slice in it."""
    check_node(node)
    return (node - NODE_ID_MIN) // group_size() + GROUP_MIN, (node - NODE_ID_MIN) % group_size() + 1


GROUP_MAX = group_slot(NODE_ID_MAX)[0]    # the group of the last node id


def step_trigger_id(node: int, grouped: bool) -> int:
    """The CAN id of the frame a lockstep node steps on: the broadcast SYNC (layout 1), its
    group's CYCLE (layout 2)."""
    group, _ = group_slot(node)
    return can_id(Cycle, group) if grouped else can_id(Sync)
