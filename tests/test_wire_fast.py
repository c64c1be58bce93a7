"""host.canbus.wire's fast path (pack_raw/unpack_raw, laid out from the DBC) is byte for byte cantools'
encoding for every message, checks the DBC ranges and the E2E CRC like the typed path."""
from __future__ import annotations

import math

import pytest
from hypothesis import given, settings, strategies as st

from host.canbus import wire
from host.hil.master import _GroupFrames


def raw_values(name: str):
    lay = wire.layout(name)
    return st.tuples(*[st.integers(lo, hi) for lo, hi in zip(lay.raw_min, lay.raw_max)])


@pytest.mark.parametrize("name", [m.name for m in wire.database().messages])
def test_pack_raw_is_cantools_encode_and_unpack_raw_inverts_it(name):
    sigs = wire.layout(name).signals

    @settings(max_examples=200, deadline=None)
    @given(raw=raw_values(name))
    def check(raw):
        data = wire.pack_raw(name, raw)
        assert data == wire.encode_raw(name, dict(zip(sigs, raw)))
        assert wire.unpack_raw(name, data) == raw

    check()


@given(node=st.integers(1, 127), pos=st.integers(-105696460, 105696460), k=st.integers(0, 65535))
def test_pack_raw_with_the_can_id_equals_the_typed_encoding_crc_included(node, pos, k):
    typed = wire.encode(wire.Setpoint(pos * 2**-24, 0.25, -3.0, wire.Mode.PD_VS, k, 7), node)
    raw = wire.pack_raw("SETPOINT", (0, 7, pos, -3 * 65536, 65536, 2, k), typed.can_id)
    assert raw == typed.data
    assert wire.unpack_raw("SETPOINT", raw, typed.can_id)[2] == pos


def test_raw_ranges_are_the_dbc_ranges_in_raw_units():
    lay = wire.layout("TORQUE")
    i = lay.signals.index("tau_cmd_nm")
    assert (lay.raw_min[i], lay.raw_max[i]) == (-400 * 65536, 400 * 65536)
    j = wire.layout("SETPOINT").signals.index("pos_ref_rad")
    assert wire.layout("SETPOINT").raw_max[j] == math.floor(6.3 * 2**24)


@pytest.mark.parametrize("name,raw", [
    ("TORQUE", (0, 0, 400 * 65536 + 1, 0, 0, 0, 0)),
    ("SETPOINT", (0, 15, 0, 0, 0, 1, 0)),
    ("SETPOINT", (0, 0, 0, 0, 0, max(wire.Mode) + 1, 0)),   # the first mode the DBC has not
    ("ENCODER", (0, 0, 2**31, 0)),
])
def test_pack_raw_rejects_values_outside_the_dbc_range(name, raw):
    with pytest.raises(wire.WireRangeError):
        wire.pack_raw(name, raw)


def test_unpack_raw_checks_length_and_crc():
    data = wire.pack_raw("TORQUE", (0, 1, 65536, 0, 0, 5, 0), 0x281)
    with pytest.raises(wire.E2EError):
        wire.unpack_raw("TORQUE", data, 0x282)
    with pytest.raises(wire.WireError):
        wire.unpack_raw("TORQUE", data[:8], 0x281)
    assert wire.unpack_raw("TORQUE", data, 0x281)[2] == 65536


def slot_raw():
    """(count, (pos_ref Q24, vel_ref Q18, tau_ff Q16, mode)) raw values inside CYCLE's ranges."""
    lay = wire.layout("CYCLE")
    rng = {s: (lo, hi) for s, lo, hi in zip(lay.signals, lay.raw_min, lay.raw_max)}
    ints = [st.integers(*rng[f"{n}_1"]) for n in ("enc_count", "pos_ref_rad", "vel_ref_rad_s", "tau_ff_nm")]
    return st.tuples(ints[0], st.tuples(ints[1], ints[2], ints[3], st.sampled_from([int(m) for m in wire.Mode])))


@settings(max_examples=200, deadline=None)
@given(n=st.integers(1, 7), k=st.integers(0, 2**32 - 1), ctr=st.integers(0, wire.E2E_COUNTER_MAX),
       slots=st.lists(slot_raw(), min_size=7, max_size=7), with_sp=st.booleans())
def test_the_masters_cycle_frames_are_the_typed_cycle_encoding(n, k, ctr, slots, with_sp):
    # the plant's hot path packs CYCLE from its members' fields alone (host/hil/master.py):
    # the same bytes, CRC included, as cantools' encoding of the typed CYCLE of each group
    nodes = list(range(1, n + 1))
    counts = [c for c, _ in slots[:n]]
    sps = [sp for _, sp in slots[:n]] if with_sp else None
    got = _GroupFrames(nodes).packed(k, ctr, counts, sps)
    cyc = wire.layout("CYCLE")
    q = {s: 1 / wire.database().get_message_by_name("CYCLE").get_signal_by_name(s).scale
         for s in cyc.signals if s.startswith(("pos_ref", "vel_ref", "tau_ff"))}
    want = []
    for g in sorted({wire.group_slot(nd)[0] for nd in nodes}):
        members = [(wire.group_slot(nd)[1], i) for i, nd in enumerate(nodes) if wire.group_slot(nd)[0] == g]
        refs = {} if sps is None else {
            s: (sps[i][0] / q[f"pos_ref_rad_{s}"], sps[i][1] / q[f"vel_ref_rad_s_{s}"],
                sps[i][2] / q[f"tau_ff_nm_{s}"], wire.Mode(sps[i][3])) for s, i in members}
        f = wire.encode(wire.cycle(k, {s: counts[i] for s, i in members}, refs, ctr), g)
        want.append((g, f.can_id, f.data))
    assert got == want


def test_the_masters_cycle_packer_refuses_a_count_outside_int16():
    with pytest.raises(wire.WireRangeError, match="enc_count_2"):
        _GroupFrames([1, 2]).packed(0, 0, [0, 40_000], None)
