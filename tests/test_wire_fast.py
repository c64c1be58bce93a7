"""host.canbus.wire's fast path (pack_raw/unpack_raw, laid out from the DBC) is byte for byte cantools'
encoding for every message, checks the DBC ranges and the E2E CRC like the typed path."""
from __future__ import annotations

import math

import pytest
from hypothesis import given, settings, strategies as st

from host.canbus import wire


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
