"""host/canbus/wire.py against firmware/dbc/flexjoint.dbc: byte vectors worked out by hand from the DBC's
layout, round trips, range rejection, node addressing, E2E CRC, candump decoding, bus load."""
from __future__ import annotations

import collections
import dataclasses
import math
import subprocess
import sys

import pytest
from hypothesis import given, settings, strategies as st

from host.canbus import busload, canlog, wire
from host.canbus.wire import (DriverState, E2EError, Emcy, Encoder, Heartbeat, Mode, Nmt, NmtCommand,
                       ParamOp, ParamRequest, ParamResponse, ParamStatus, Setpoint, Sync,
                       Telemetry, Torque, WireError, WireRangeError, decode, encode)


def crc(can_id: int, payload_from_byte1: bytes) -> int:
    return wire.e2e_crc(can_id, b"\0" + payload_from_byte1)


# --- byte vectors: expected bytes written out from the DBC layout, checked both ways -------------

VECTORS = [
    # NMT START to every node (16 bytes, CAN FD since issue 23): command byte 0x01, node byte 0x00,
    # 2 reserved, run id, freshness, MAC: all 0 (unauthenticated)
    (Nmt(NmtCommand.START, 0), None, 0x000, "0100" + "00" * 14),
    # NMT START to node 2, authenticated: run id 0x11223344, freshness 5, MAC bytes aa bb cc dd
    # (the signal secoc_mac is their little-endian reading)
    (Nmt(NmtCommand.START, 2, 0x11223344, 5, 0xDDCCBBAA), None, 0x000, "0102" "0000" "44332211" "05000000" "aabbccdd"),
    # HEARTBEAT node 2 (FD, E2E header): counter 4, state 3, error 7 (LE u16), cycle 99 (LE u32),
    # block CRC 0xDEADBEEF (LE u32), uptime (LE u24), then (32 bytes since issue 23) session
    # 0x01020304, last request freshness 9, freshness 10, MAC 0 (LE u32 each)
    (Heartbeat(DriverState.FAULT, 7, 99, 0xDEADBEEF, 4, hb_uptime_s=0x012345, secoc_session=0x01020304,
               secoc_req_fresh=9, secoc_fresh=10), 2, 0x702,
     "04" "03" "0700" "63000000" "efbeadde" "452301" "04030201" "09000000" "0a000000" "00000000"),
    # ENCODER node 1: counter 5, count -2 = FFFFFFFE (LE), k_lo 0x1234 (LE)
    (Encoder(-2, 0x1234, 5), 1, 0x181, "05feffffff3412"),
    # SETPOINT node 3: pos 1 rad = 2^24 (Q24), tau_ff -1 Nm = -2^16 (Q16), vel 0.5 rad/s = 2^17
    # (Q18, int24), mode 2, k_lo 0xBEEF, counter 14
    (Setpoint(1.0, 0.5, -1.0, Mode.PD_VS, 0xBEEF, 14), 3, 0x203,
     "0e" "00000001" "0000ffff" "000002" "02" "efbe"),
    # TORQUE node 1: tau 400 Nm = 400*2^16 = 0x01900000, tau_obs -0.5 Nm = -4096 (Q13, int24),
    # torsion 0.25 deg = 2^18 (Q20, int24), k_lo 1, saturated bit 112, counter 0
    (Torque(400.0, -0.5, 0.25, 1, True, 0), 1, 0x281,
     "00" "00009001" "00f0ff" "000004" "0100" "01" "00"),
    # SYNC: counter 7, k = 0x01020304 (LE), two pad bytes
    (Sync(0x01020304, 7), None, 0x080, "07" "04030201" "0000"),
    # PARAM_REQUEST node 2: write (2), index 13, seq 9, pad, K3 = 5e10 micro = 0x0BA43B7400 (LE i64),
    # freshness 0x0100 (LE u32), MAC 0 (20 bytes since issue 23)
    (ParamRequest(ParamOp.WRITE, 13, 50_000_000_000, 9, secoc_fresh=0x100), 2, 0x602,
     "020d0900" "00743ba40b000000" "00010000" "00000000"),
    # PARAM_RESPONSE node 2: op 1 | status 2 << 4 = 0x21, index 4, seq 255, value -1
    (ParamResponse(ParamOp.READ, ParamStatus.OUT_OF_RANGE, 4, -1, 255), 2, 0x582,
     "2104ff00" "ffffffffffffffff"),
    # EMCY node 5 (FD, E2E header): counter 2, code 310 = 0x0136, state 3, detail 0x281, count 1, 2 pad
    # then (20 bytes since issue 23) freshness 3 and MAC 0x04030201 (bytes 01 02 03 04)
    (Emcy(310, DriverState.FAULT, 0x281, 1, 2, 3, 0x04030201), 5, 0x105,
     "02" "3601" "03" "81020000" "01" "0000" "03000000" "01020304"),
    # TELEMETRY node 1: omega -1 rad/s = -2^22 (Q22), misses 2, step 150 us, e2e 3, rejects 4, k 9,
    # late 1200 us (20 bytes)
    (Telemetry(-1.0, 2, 150, 3, 4, 9, 1200, 1), 1, 0x301,
     "01" "0000c0ff" "0200" "9600" "0300" "0400" "0900" "b004" "0000"),
    # layout 2 (the "node" is the group). CYCLE group 2 (id 0x402, 48 bytes): counter 3; byte 2 =
    # enc_valid 0b001 (bits 16..18) | sp_valid 0b010 << 3 = 0x11; k = 0x01020304 (LE, bits 24..55);
    # slot 1 from bit 56: count -2 (i16 LE, bytes 7..8), no references; slot 2 from bit 154: no
    # count, pos 1 rad = 2^24 (i28 from bit 170: bit 194 = byte 24 bit 2), tau_ff -1 Nm = -2^16
    # (i26 from bit 198: its bits 16..25 are bits 214..223, byte 26 = 0xC0, byte 27 = 0xFF), vel
    # 0.5 rad/s = 2^17 (i24 from bit 224: bit 241 = byte 30 bit 1), mode 2 at bit 248 (byte 31
    # = 0x02); slot 3 from bit 252 zero, 16 more zero bytes
    (wire.cycle(0x01020304, {1: -2}, {2: (1.0, 0.5, -1.0, Mode.PD_VS)}, 3), 2, 0x402,
     "03" "11" "04030201" "feff" + "00" * 15 + "04" "00" "c0" "ff" "0000" "02" "02" + "00" * 16),
    # TORQUE_SLIM node 2 (id 0x482, 5 bytes): counter 5 at bits 8..11, fault 1 at bit 12 and k mod
    # 2 = 1 at bit 13 (the header's high nibble): byte 1 = 0x05 | 0x10 | 0x20 = 0x35; tau -1 Nm =
    # -2^16 (i26 from bit 14: 0x3FF0000 << 14 sets bits 30..39: byte 3 = 0xC0, byte 4 = 0xFF)
    # (12 bytes since issue 23: bytes 5..7 reserved, the MAC in bytes 8..11)
    (wire.TorqueSlim(-1.0, 1, True, 5), 2, 0x482, "35" "00" "c0" "ff" + "00" * 7),
    # TELEMETRY_STEP node 1 (id 0x501, 24 bytes): TELEMETRY's vector above, then tau_obs -0.5 Nm =
    # -4096 (Q13, i24 LE from bit 144) and torsion 0.25 deg = 2^18 (Q20, i24 LE from bit 168)
    # (32 bytes since issue 23: then auth_fail_count 7, u16 LE from bit 192, 6 pad bytes)
    (wire.TelemetryStep(-1.0, 2, 150, 3, 4, 9, 1200, 1, tau_obs_nm=-0.5, torsion_est_deg=0.25, auth_fail_count=7),
     1, 0x501, "01" "0000c0ff" "0200" "9600" "0300" "0400" "0900" "b004" "00f0ff" "000004" "0700" + "00" * 6),
    # TRACE node 2 (id 0x682, 24 bytes): counter 3, k 0x1234 (u16 LE from bit 16), count -2 (i32 LE
    # from bit 32), tau_cmd -1 Nm = -2^16 (Q16, i32 LE from bit 64), torsion 0.25 deg = 2^18 (Q20,
    # i24 LE from bit 96), tau_obs -0.5 Nm = -4096 (Q13, i24 LE from bit 120), pos_ref -0.5 rad =
    # -2^23 (Q24, i28 LE from bit 144: 0xF800000), 2 bytes of padding
    (wire.Trace(enc_count=-2, tau_cmd_nm=-1.0, cycle_index_lo=0x1234, e2e_counter=3, torsion_est_deg=0.25,
                tau_obs_nm=-0.5, pos_ref_rad=-0.5), 2, 0x682,
     "03" "3412" "feffffff" "0000ffff" "000004" "00f0ff" "0000800f" "0000"),
]
CYCLIC = {Sync, Encoder, Setpoint, Torque, Telemetry, Heartbeat, Emcy,
          wire.Cycle, wire.TorqueSlim, wire.TelemetryStep, wire.Trace}      # the E2E-protected


@pytest.mark.parametrize("msg,node,can_id,hexdata", VECTORS, ids=[type(v[0]).__name__ for v in VECTORS])
def test_byte_vector_encodes_and_decodes_both_ways(msg, node, can_id, hexdata):
    body = bytes.fromhex(hexdata)
    expected = bytes([crc(can_id, body)]) + body if type(msg) in CYCLIC else body
    frame = encode(msg, node)
    assert frame.can_id == can_id
    assert frame.data.hex() == expected.hex()
    got_node, got = decode(can_id, expected)
    assert got_node == node
    assert got == msg


def test_every_dbc_message_has_a_type_and_a_byte_vector():
    names = {m.name for m in wire.database().messages}
    assert names == {t.DBC_NAME for t in wire.MESSAGE_TYPES}
    assert names == {type(v[0]).DBC_NAME for v in VECTORS}


def test_dataclass_fields_are_the_dbc_signals_minus_the_computed_crc():
    for t in wire.MESSAGE_TYPES:
        sigs = {s.name for s in wire.database().get_message_by_name(t.DBC_NAME).signals}
        assert {f.name for f in dataclasses.fields(t)} == sigs - {"e2e_crc8"}, t


# --- round trips ------------------------------------------------------------------------------

def scaled(name: str, sig: str, lo=None, hi=None):
    s = wire.database().get_message_by_name(name).get_signal_by_name(sig)
    lo = s.minimum if lo is None else lo
    hi = s.maximum if hi is None else hi
    return st.integers(math.ceil(lo / s.scale), math.floor(hi / s.scale)).map(lambda r: r * s.scale)


def ints(name: str, sig: str):
    s = wire.database().get_message_by_name(name).get_signal_by_name(sig)
    return st.integers(int(s.minimum), int(s.maximum))


nodes = st.integers(wire.NODE_ID_MIN, wire.NODE_ID_MAX)
counters = st.integers(0, wire.E2E_COUNTER_MAX)
MSGS = st.one_of(
    st.builds(Nmt, st.sampled_from(NmtCommand), st.integers(0, 127)),
    st.builds(Sync, ints("SYNC", "cycle_index"), counters),
    st.builds(Emcy, st.integers(0, 65535), st.sampled_from(DriverState), ints("EMCY", "emcy_detail"),
              st.integers(0, 255), counters),
    st.builds(Encoder, ints("ENCODER", "enc_count"), st.integers(0, 65535), counters),
    st.builds(Setpoint, scaled("SETPOINT", "pos_ref_rad"), scaled("SETPOINT", "vel_ref_rad_s"),
              scaled("SETPOINT", "tau_ff_nm"), st.sampled_from(Mode), st.integers(0, 65535), counters),
    st.builds(Torque, scaled("TORQUE", "tau_cmd_nm"), scaled("TORQUE", "tau_obs_nm"),
              scaled("TORQUE", "torsion_est_deg"), st.integers(0, 65535), st.booleans(), counters),
    st.builds(Telemetry, scaled("TELEMETRY", "omega_est_rad_s"), *[st.integers(0, 65535)] * 6, counters),
    st.builds(ParamRequest, st.sampled_from([op for op in ParamOp if op != ParamOp.NONE]), st.integers(0, 255),
              st.integers(-2**63, 2**63 - 1), st.integers(0, 255)),
    st.builds(ParamResponse, st.sampled_from(ParamOp), st.sampled_from(ParamStatus), st.integers(0, 255),
              st.integers(-2**63, 2**63 - 1), st.integers(0, 255)),
    st.builds(Heartbeat, st.sampled_from(DriverState), st.integers(0, 65535), ints("HEARTBEAT", "hb_cycle_index"),
              ints("HEARTBEAT", "hb_param_crc32"), counters),
)


@settings(max_examples=400, deadline=None)
@given(msg=MSGS, node=nodes)
def test_values_on_the_resolution_grid_round_trip_exactly(msg, node):
    n = node if type(msg).PER_NODE else None
    frame = encode(msg, n)
    assert len(frame.data) == wire.database().get_message_by_name(type(msg).DBC_NAME).length
    assert decode(frame.can_id, frame.data) == (n, msg)


@settings(max_examples=200, deadline=None)
@given(pos=st.floats(-6.3, 6.3), vel=st.floats(-20, 20), tau=st.floats(-400, 400))
def test_any_value_in_range_arrives_within_half_a_resolution_step(pos, vel, tau):
    _, got = decode(*_cid_data(encode(Setpoint(pos, vel, tau, Mode.PD, 0), 1)))
    assert abs(got.pos_ref_rad - pos) <= 2**-25 * (1 + 1e-9)
    assert abs(got.vel_ref_rad_s - vel) <= 2**-19 * (1 + 1e-9)
    assert abs(got.tau_ff_nm - tau) <= 2**-17 * (1 + 1e-9)
    assert wire.quantize(Setpoint(pos, vel, tau, Mode.PD, 0)) == got


def _cid_data(f):
    return f.can_id, f.data


# --- rejection --------------------------------------------------------------------------------

@pytest.mark.parametrize("msg", [
    Torque(400.0 + 2**-15, 0.0, 0.0, 0),          # one resolution step past saturation
    Torque(0.0, 0.0, 1.01, 0),
    Torque(0.0, -800.1, 0.0, 0),
    Setpoint(6.31, 0.0, 0.0, Mode.PD, 0),
    Setpoint(0.0, -20.001, 0.0, Mode.PD, 0),
    Setpoint(0.0, 0.0, 400.01, Mode.PD, 0),
    Setpoint(0.0, 0.0, 0.0, Mode.PD, 0, e2e_counter=15),
    Encoder(2**31, 0),
    Encoder(0, 65536),
    Sync(-1),
    Heartbeat(DriverState.BOOT, 65536),
    ParamRequest(ParamOp.WRITE, 256, 0),
    ParamRequest(ParamOp.WRITE, 1, 2**63),
    Nmt(NmtCommand.START, 128),
])
def test_out_of_range_values_are_rejected_not_clipped(msg):
    with pytest.raises(WireRangeError):
        encode(msg, 1 if type(msg).PER_NODE else None)


@pytest.mark.parametrize("msg,node", [
    (Torque(-400.0, -800.0, -1.0, 65535, True, 14), 127),
    (Setpoint(-6.3, 20.0, 400.0, Mode.FF_ONLY, 65535), 1),
])
def test_limits_themselves_are_accepted(msg, node):
    """The ranges are inclusive: a value on a limit is encoded, and arrives within half a
    resolution step, not clipped to the next grid point inside."""
    got_node, got = decode(*_cid_data(encode(msg, node)))
    assert got_node == node and type(got) is type(msg)
    for f in dataclasses.fields(msg):
        want, have = getattr(msg, f.name), getattr(got, f.name)
        assert have == pytest.approx(want, abs=2**-16), f.name


def test_non_finite_values_are_rejected():
    with pytest.raises(WireError):
        encode(Setpoint(float("nan"), 0.0, 0.0, Mode.PD, 0), 1)
    with pytest.raises(WireError):
        encode(Torque(float("inf"), 0.0, 0.0, 0), 1)


@pytest.mark.parametrize("node", [0, 128, -1, None, 1.0, True])
def test_per_node_messages_need_a_node_id_in_1_to_127(node):
    with pytest.raises(WireError):
        encode(Encoder(0, 0), node)


def test_broadcast_messages_take_no_node_id():
    with pytest.raises(WireError):
        encode(Sync(0), 1)


# --- addressing -------------------------------------------------------------------------------

@given(node=nodes)
def test_can_id_is_base_plus_node_and_splits_back(node):
    for t in wire.MESSAGE_TYPES:
        if t.PER_NODE:
            cid = wire.can_id(t, node)
            assert cid == wire.base_id(t) + node
            assert cid & wire.FUNCTION_MASK == wire.base_id(t)
            assert wire.split_id(cid) == (t, node)


def test_all_ids_of_all_nodes_and_groups_are_distinct_standard_ids():
    ids = [wire.can_id(t, n) for t in wire.MESSAGE_TYPES if t.PER_NODE for n in range(1, 128)]
    ids += [wire.can_id(t, g) for t in wire.GROUP_TYPES for g in range(wire.GROUP_MIN, wire.GROUP_MAX + 1)]
    ids += [wire.can_id(t) for t in wire.MESSAGE_TYPES if not t.PER_NODE and t not in wire.GROUP_TYPES]
    assert len(ids) == len(set(ids))
    assert max(ids) <= 0x7FF


@pytest.mark.parametrize("cid", [0x180, 0x7E0, 0x081, 0x3A1, 0x421, 0x7FF, 0x400])
def test_unknown_ids_and_node_zero_are_rejected_on_decode(cid):
    with pytest.raises(WireError):
        decode(cid, bytes(8))


def test_wrong_length_is_rejected_on_decode():
    f = encode(Encoder(1, 2), 1)
    with pytest.raises(WireError):
        decode(f.can_id, f.data[:-1])
    with pytest.raises(WireError):
        decode(f.can_id, f.data + b"\0")


# --- layout 2: group messages, a slot per driver ------------------------------------------------

def test_every_node_has_one_group_and_slot_and_no_two_nodes_share_one():
    seen = {wire.group_slot(n): n for n in range(wire.NODE_ID_MIN, wire.NODE_ID_MAX + 1)}
    assert len(seen) == wire.NODE_ID_MAX
    assert all(1 <= slot <= wire.group_size() for _, slot in seen)
    assert max(g for g, _ in seen) == wire.GROUP_MAX
    assert wire.group_slot(1) == (1, 1) and wire.group_slot(wire.group_size() + 1) == (2, 1)


def test_group_size_is_the_dbc_slots_of_the_cycle_frame():
    assert wire.group_size() == 3
    n_sp = {s.name.rsplit("_", 1)[1] for s in wire.database().get_message_by_name("CYCLE").signals
            if s.name.startswith(("enc_count_", "pos_ref_rad_", "tau_ff_nm_", "vel_ref_rad_s_", "mode_"))}
    assert n_sp == {str(i) for i in range(1, wire.group_size() + 1)}


def test_a_fourth_slot_would_need_the_64_byte_dlc():
    # 3 slots: 44 bytes in the 48-byte DLC; the slot is 98 bits, a 4th would be 56 bytes
    sigs = [s for s in wire.database().get_message_by_name("CYCLE").signals if s.name != "secoc_mac"]
    last = max(s.start + s.length for s in sigs)
    slot = min(s.start for s in sigs if s.name.endswith("_2")) - min(s.start for s in sigs if s.name.endswith("_1"))
    assert (slot, math.ceil(last / 8)) == (98, 44)
    assert 48 * 8 < last + slot <= 64 * 8


slot_refs = st.tuples(scaled("CYCLE", "pos_ref_rad_1"), scaled("CYCLE", "vel_ref_rad_s_1"),
                      scaled("CYCLE", "tau_ff_nm_1"), st.sampled_from(Mode))


@settings(max_examples=200, deadline=None)
@given(node=nodes, k=st.integers(0, 2**32 - 1), count=ints("CYCLE", "enc_count_1"), refs=slot_refs,
       others=st.sets(st.integers(1, 3)), ctr=counters)
def test_each_driver_reads_exactly_its_slot_of_its_groups_frame(node, k, count, refs, others, ctr):
    g, slot = wire.group_slot(node)
    others = others - {slot}
    cy = wire.cycle(k, {slot: count, **{o: o * 1000 for o in others}},
                    {slot: refs, **{o: (0.0, 0.0, float(o), Mode.PD) for o in others}}, ctr)
    f = encode(cy, g)
    assert f.can_id == wire.can_id(wire.Cycle, g)
    got_g, got = decode(f.can_id, f.data)
    assert got_g == g
    assert wire.enc_slot(got, slot) == count and got.cycle_index == k
    assert wire.sp_slot(got, slot) == refs
    for s in set(range(1, 4)) - others - {slot}:      # a slot not sent reads as missing
        assert wire.enc_slot(got, s) is None and wire.sp_slot(got, s) is None


def test_a_slot_mode_outside_the_setpoint_mode_table_is_a_wire_error():
    bad = wire.cycle(0, {}, {1: (0.0, 0.0, 0.0, max(Mode) + 1)})
    _, got = decode(*_cid_data(encode(bad, 1)))
    with pytest.raises(WireError):
        wire.sp_slot(got, 1)


def test_slot_signals_keep_the_setpoint_scales_and_ranges():
    # narrowed to the width the allowed range needs, the raw values the core takes unchanged
    for base, sig in (("pos_ref_rad", "pos_ref_rad"), ("tau_ff_nm", "tau_ff_nm"), ("vel_ref_rad_s", "vel_ref_rad_s")):
        a = wire.database().get_message_by_name("SETPOINT").get_signal_by_name(sig)
        for i in range(1, wire.group_size() + 1):
            b = wire.database().get_message_by_name("CYCLE").get_signal_by_name(f"{base}_{i}")
            assert (b.scale, b.minimum, b.maximum, b.is_signed) == (a.scale, a.minimum, a.maximum, a.is_signed)
            assert (1 << (b.length - 1)) - 1 >= math.floor(a.maximum / a.scale) > (1 << (b.length - 2))


def test_the_slot_count_holds_the_default_theta_limits_of_a_14_bit_encoder():
    # enc_count_s is i16: +-2 revolutions at 16384 counts; the loader's default theta limits
    # (+-6.3 rad) are +-16428 counts, inside
    s = wire.database().get_message_by_name("CYCLE").get_signal_by_name("enc_count_1")
    assert s.length == 16 and s.is_signed
    assert math.floor(6.3 / (2 * math.pi) * 16384) + 1 < (1 << 15) - 1


def test_slim_torque_keeps_torques_scale_and_range():
    a = wire.database().get_message_by_name("TORQUE").get_signal_by_name("tau_cmd_nm")
    b = wire.database().get_message_by_name("TORQUE_SLIM").get_signal_by_name("tau_cmd_nm")
    assert (b.scale, b.minimum, b.maximum, b.is_signed) == (a.scale, a.minimum, a.maximum, a.is_signed)
    assert (1 << (b.length - 1)) - 1 >= math.floor(a.maximum / a.scale) > (1 << (b.length - 2))
    for sig in ("tau_obs_nm", "torsion_est_deg"):
        a = wire.database().get_message_by_name("TORQUE").get_signal_by_name(sig)
        b = wire.database().get_message_by_name("TELEMETRY_STEP").get_signal_by_name(sig)
        assert (b.scale, b.minimum, b.maximum, b.length) == (a.scale, a.minimum, a.maximum, a.length)


@pytest.mark.parametrize("msg", [
    wire.cycle(2**32, {1: 0}, {}),
    wire.cycle(0, {1: 2**15}, {}),
    wire.cycle(0, {}, {3: (6.31, 0.0, 0.0, Mode.PD)}),
    wire.cycle(0, {}, {2: (0.0, 0.0, -400.01, Mode.PD)}),
    wire.TorqueSlim(400.01, 0),
    wire.TorqueSlim(0.0, 2),
])
def test_group_values_out_of_range_are_rejected_not_clipped(msg):
    with pytest.raises(WireRangeError):
        encode(msg, 1)


@pytest.mark.parametrize("group", [0, wire.GROUP_MAX + 1, None, True])
def test_group_messages_need_a_group_in_range(group):
    with pytest.raises(WireError):
        encode(wire.cycle(0, {}, {}), group)


@settings(max_examples=100, deadline=None)
@given(bit=st.integers(0, 8 * 48 - 1))
def test_any_single_bit_flip_of_a_cycle_frame_fails_the_crc(bit):
    f = encode(wire.cycle(77, {1: 5, 3: -9}, {1: (0.3, -1.0, 12.5, Mode.PD_VS), 3: (-0.3, 1.0, 2.5, Mode.PD)}, 3), 5)
    bad = bytearray(f.data)
    bad[bit // 8] ^= 1 << (bit % 8)
    with pytest.raises(E2EError):
        decode(f.can_id, bytes(bad))


# --- E2E ----------------------------------------------------------------------------------------

def test_crc8_j1850_check_value():
    assert wire.crc8_j1850(b"123456789") == 0x4B     # CRC-8/SAE-J1850 catalogue check value


@settings(max_examples=200, deadline=None)
@given(bit=st.integers(0, 8 * 16 - 1))
def test_any_single_bit_flip_of_a_cyclic_frame_fails_the_crc(bit):
    f = encode(Setpoint(0.3, -1.0, 12.5, Mode.PD_VS, 77, 3), 2)
    bad = bytearray(f.data)
    bad[bit // 8] ^= 1 << (bit % 8)
    with pytest.raises(E2EError):
        decode(f.can_id, bytes(bad))


def test_a_frame_replayed_for_another_node_fails_the_crc():
    f = encode(Torque(1.0, 0.0, 0.0, 5), 1)
    with pytest.raises(E2EError):
        decode(wire.can_id(Torque, 2), f.data)


# --- tools and bus load -------------------------------------------------------------------------

def test_candump_lines_decode_with_the_cantools_cli_and_the_node_mask(tmp_path):
    frames = [encode(Setpoint(0.5, 0.25, -3.0, Mode.PD, 9, 1), 2), encode(Sync(42, 2)),
              encode(Heartbeat(DriverState.OPERATIONAL, 0, 42), 1), encode(Torque(-2.0, 1.0, 0.01, 9), 2)]
    path = tmp_path / "can.log"
    canlog.write_log(path, [(1.0 + i * 1e-3, f.can_id, f.data, f.is_fd) for i, f in enumerate(frames)])
    log = path.read_text()
    r = subprocess.run([sys.executable, "-m", "cantools", "decode", "-s", "-m", hex(wire.FUNCTION_MASK),
                        str(wire.DBC_PATH)], input=log, capture_output=True, text=True, check=True)
    out = r.stdout.splitlines()
    assert "SETPOINT(" in out[0] and "pos_ref_rad: 0.5 rad" in out[0] and "mode: PD" in out[0]
    assert "SYNC(" in out[1] and "cycle_index: 42" in out[1]
    assert "HEARTBEAT(" in out[2] and "OPERATIONAL" in out[2]
    assert "TORQUE(" in out[3] and "tau_cmd_nm: -2.0 Nm" in out[3]


def test_worst_case_classic_frame_time_is_135_bits():
    assert busload.frame_bits(8, fd=False) == (135, 0)


def test_two_joints_at_1_khz_use_less_than_half_the_bus():
    load = busload.cycle_bus_load(2)
    assert load["load"] < 0.5
    assert load["frames_per_cycle"] == 7


def test_with_the_encoders_on_the_boards_layout_1_sends_no_encoder_and_layout_2_the_same_cycle():
    for n in (1, 2, 6):
        on_bus, local = busload.cycle_bus_load(n), busload.cycle_bus_load(n, encoder_on_bus=False)
        assert local["frames_per_cycle"] == on_bus["frames_per_cycle"] - n and local["load"] < on_bus["load"]
        assert ("ENCODER", n) not in busload.cycle_frames(n, encoder_on_bus=False)
        # CYCLE has one length: its encoder slots unused still take their bits
        assert busload.cycle_bus_load(n, layout="grouped", encoder_on_bus=False) == \
            busload.cycle_bus_load(n, layout="grouped")
    assert busload.cycle_bus_load(2, encoder_on_bus=False)["frames_per_cycle"] == 5


def test_layout_2_sends_one_cycle_per_group_and_a_slim_torque_per_joint():
    for n in range(1, 9):
        groups = -(-n // wire.group_size())
        assert busload.cycle_frames(n, "grouped") == [("CYCLE", groups), ("TORQUE_SLIM", n)]
        assert busload.cycle_bus_load(n, layout="grouped")["frames_per_cycle"] == groups + n


def test_layout_2_carries_two_joints_under_30_percent_and_four_under_60_with_the_macs_six_without():
    # issue 23: the MAC takes TORQUE_SLIM from 5 to 12 bytes (14 us a joint and period, worst case),
    # HEARTBEAT from 16 to 32 bytes, EMCY from 12 to 20, TELEMETRY_STEP from 24 to 32; CYCLE's MAC
    # fits the 4 bytes its 48-byte DLC had free
    t = busload.load_table()
    assert t["largest_joint_count_under_limit"] == {"per_joint": 2, "grouped": 4, "grouped_without_authentication": 6}
    loads = [r["grouped"]["load"] for r in t["rows"]]
    plain = [r["grouped_without_authentication"]["load"] for r in t["rows"]]
    assert loads[1] < 0.3 and plain[1] < 0.25
    assert loads[3] < 0.6 < loads[4]
    assert plain[5] < 0.6 < plain[6]
    assert all(r["grouped"]["load"] <= r["per_joint"]["load"] for r in t["rows"])
    assert all(b > a for a, b in zip(plain, loads))


def test_six_joints_fit_under_60_percent_without_the_macs_because_the_torque_frame_is_5_bytes():
    # issue 13's figure, HEARTBEAT and TELEMETRY_STEP at 10 Hz each included; with a 6-byte
    # TORQUE_SLIM (the frame before the flags moved into the E2E header's nibble) the cyclic
    # frames alone were 59.08 % and the slow ones took it over 60 %. With the MAC (issue 23) the
    # frame is 12 bytes: six joints need the faster data phase or a second bus (README)
    assert busload.frame_length("TORQUE_SLIM", authenticated=False) == 5
    assert wire.layout("TORQUE_SLIM").length == 12
    full = busload.cycle_bus_load(6, layout="grouped", authenticated=False)["load"]
    cyc = busload.cycle_bus_load(6, layout="grouped", heartbeat_hz=0, telemetry_hz=0, authenticated=False)["load"]
    assert full < 0.59 and full - cyc > 0.009
    six_byte = busload.sized_grouping_load(6, torque_bytes=6)
    assert six_byte == pytest.approx(0.5908) and six_byte + (full - cyc) > 0.6
    assert busload.cycle_bus_load(6, layout="grouped")["load"] > 0.6


def test_no_sizing_of_the_cycle_slots_beats_the_grouped_layout_for_six_joints():
    # the bound: N TORQUE_SLIM frames plus the master's slots in their fewest microseconds
    for n in range(1, 9):
        assert busload.sized_grouping_load(n) <= busload.cycle_bus_load(n, layout="grouped", heartbeat_hz=0,
                                                                        telemetry_hz=0)["load"] + 1e-12
    for n in (3, 6):       # full groups: the 44 bytes of 3 slots take the 48-byte DLC either way
        assert busload.sized_grouping_load(n) == pytest.approx(
            busload.cycle_bus_load(n, layout="grouped", heartbeat_hz=0, telemetry_hz=0)["load"])
    # with the MACs, six joints' cyclic frames fit the limit at an 8 Mbit/s data phase
    assert busload.sized_grouping_load(6, data_bps=8_000_000) < busload.LOAD_LIMIT


def test_classic_can_would_not_carry_two_joints_at_1_khz():
    # the reason for CAN FD: seven classic 8-byte frames per millisecond exceed half the bus
    assert 7 * busload.frame_time_us(8, fd=False) > 500.0


def test_a_candump_log_reads_back_frame_for_frame_and_skips_what_is_not_a_data_frame(tmp_path):
    frames = [(1.5, 0x181, encode(wire.Encoder(-7, 3, 1), 1).data, True),
              (1.501, 0x701, encode(Heartbeat(DriverState.FAULT, 321, 9), 1).data, False)]
    path = tmp_path / "can.log"
    canlog.write_log(path, frames)
    with open(path, "a") as fh:     # extended id, remote frame, a damaged line, then a good frame
        fh.write("(1.502000) vcan0 12345678#00\n(1.503000) vcan0 123#R\n(1.5 vcan0 18\n"
                 "(1.504000) vcan0 080##1" + encode(Sync(9, 0)).data.hex().upper() + "\n")
    skipped = collections.Counter()
    assert canlog.read_log(path, skipped) == frames + [(1.504, 0x080, encode(Sync(9, 0)).data, True)]
    assert skipped == {"extended_id_frames": 1, "remote_frames": 1, "unparsed_lines": 1}
