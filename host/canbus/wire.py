"""The CAN wire of flexjoint in Python: typed messages encoded and decoded by cantools from
firmware/dbc/flexjoint.dbc, the one description of the wire (the C side is generated from it too).

    frame = encode(Setpoint(pos_ref_rad=0.1, vel_ref_rad_s=0.0, tau_ff_nm=2.0, mode=Mode.PD,
                            cycle_index_lo=7, e2e_counter=3), node=1)
    node, msg = decode(frame.can_id, frame.data)

Node addressing is CANopen's: CAN id = base id (the DBC's) + node id 1..127 for per-node messages;
NMT and SYNC are broadcast. Cyclic frames carry a CRC-8 (SAE J1850) over the CAN id and the payload
in byte 0 and a rolling counter 0..14 in byte 1 (AUTOSAR E2E profile 1 layout); `encode` computes
the CRC, the caller chooses the counter. Values are physical (units in the field names); on the
wire they are rounded to the signal's resolution (round half to even, as cantools does), and a value
outside the DBC's range raises WireRangeError instead of being clipped.

This module is the package's public face: it holds no logic and re-exports what these hold
(each imports only those below it, then host/canbus/dbc.py; pyproject.toml's contract):

    codec.py     encode / decode / quantize through cantools, encode_raw / decode_raw, the database
    packing.py   the fast path: layout, pack_raw / unpack_raw (raw integers, shifts from the DBC)
    ids.py       CAN ids: node ids, base_id / can_id / can_ids / split_id, groups and group_slot
    slots.py     layout 2's CYCLE slots: cycle, enc_slot, sp_slot
    e2e.py       the E2E header: crc8_j1850, e2e_crc, E2E_COUNTER_MAX, is_cyclic; the receiver's
                 counter check as the firmware's: judge_counter, next_reference, counter_of
    messages.py  the 13 message dataclasses, Frame, MESSAGE_TYPES, GROUP_TYPES, the enums
    errors.py    WireError, WireRangeError, E2EError

The enums (NmtCommand, DriverState, Mode, ParamOp, ParamStatus) are the DBC's VAL_ tables
(host/canbus/dbc.py); the bus-load arithmetic is host/canbus/busload.py.
"""
from __future__ import annotations

from host.canbus.codec import DBC_PATH, database, decode, decode_raw, encode, encode_raw, quantize
from host.canbus.e2e import (E2E_ACCEPTED, E2E_COUNTER_MAX, E2E_MAX_DELTA_DEFAULT, counter_of, crc8_j1850, e2e_crc,
                             is_cyclic, judge_counter, next_reference)
from host.canbus.errors import E2EError, WireError, WireRangeError
from host.canbus.ids import (FUNCTION_MASK, GROUP_MAX, GROUP_MIN, NODE_ID_MASK, NODE_ID_MAX, NODE_ID_MIN, base_id,
                             can_id, can_ids, check_group, check_node, group_size, group_slot, split_id,
                             step_trigger_id)
from host.canbus.messages import (GROUP_TYPES, MESSAGE_TYPES, Cycle, DriverState, Emcy, Encoder, Frame, Heartbeat,
                                  Mode, Nmt, NmtCommand, ParamOp, ParamRequest, ParamResponse, ParamStatus, Setpoint,
                                  Sync, Telemetry, TelemetryStep, Torque, TorqueSlim, Trace, WireMessage)
from host.canbus.packing import layout, pack_raw, unpack_raw
from host.canbus.slots import cycle, enc_slot, sp_slot

__all__ = [
    # codec.py
    "DBC_PATH", "database", "encode", "decode", "quantize", "encode_raw", "decode_raw",
    # packing.py
    "layout", "pack_raw", "unpack_raw",
    # ids.py
    "NODE_ID_MIN", "NODE_ID_MAX", "NODE_ID_MASK", "FUNCTION_MASK", "GROUP_MIN", "GROUP_MAX",
    "base_id", "can_id", "can_ids", "split_id", "check_node", "check_group", "group_size", "group_slot", "step_trigger_id",
    # slots.py
    "cycle", "enc_slot", "sp_slot",
    # e2e.py
    "E2E_COUNTER_MAX", "crc8_j1850", "e2e_crc", "is_cyclic",
    "E2E_MAX_DELTA_DEFAULT", "E2E_ACCEPTED", "counter_of", "judge_counter", "next_reference",
    # messages.py
    "NmtCommand", "DriverState", "Mode", "ParamOp", "ParamStatus",
    "Nmt", "Sync", "Emcy", "Encoder", "Setpoint", "Torque", "Telemetry", "ParamRequest", "ParamResponse",
    "Heartbeat", "Cycle", "TorqueSlim", "TelemetryStep", "Trace", "WireMessage", "MESSAGE_TYPES", "GROUP_TYPES", "Frame",
    # errors.py
    "WireError", "WireRangeError", "E2EError",
]
