"""E2E protection of the cyclic frames in the core (include/jfw_e2e.h) against host/canbus/wire.py:
the same CRC-8/SAE-J1850 over the same bytes (CAN id low, high, data[1:]), frames encoded by
wire.py pass the C check, a flipped bit fails it, and the profile-1 counter classification."""
from __future__ import annotations

import random

import pytest

from host.canbus import e2e, wire
from host.control.fw import load_library
from host.canbus.dbc import Mode
import struct
import zlib
from host.control.params import block_crc32

ffi, lib = load_library()

INITIAL, OK, OK_SOME_LOST, REPEATED, WRONG_SEQUENCE, CRC_ERROR = range(6)
E_COUNTER, E_CRC = 320, 321


def c_crc(can_id: int, data: bytes) -> int:
    return int(lib.jfw_e2e_crc(can_id, data, len(data)))


def rx_new(max_delta: int = 2, max_errors: int = 2):
    rx = ffi.new("jfw_e2e_rx_t *")
    assert lib.jfw_e2e_rx_init(rx, max_delta, max_errors) == 0
    return rx


def check(rx, can_id: int, data: bytes) -> tuple[int, int]:
    """(jfw_err_t, status) of one received frame."""
    st = ffi.new("jfw_e2e_status_t *")
    err = lib.jfw_e2e_check(rx, can_id, data, len(data), st)
    return int(err), int(st[0])


def sample_frames(counter: int = 3, node: int = 2) -> list[wire.Frame]:
    return [
        wire.encode(wire.Sync(cycle_index=123456, e2e_counter=counter)),
        wire.encode(wire.Encoder(enc_count=-40000, cycle_index_lo=77, e2e_counter=counter), node),
        wire.encode(wire.Setpoint(pos_ref_rad=-1.25, vel_ref_rad_s=2.5, tau_ff_nm=-120.0, mode=Mode.PD_VS,
                                  cycle_index_lo=65535, e2e_counter=counter), node),
        wire.encode(wire.Torque(tau_cmd_nm=399.0, tau_obs_nm=-12.5, torsion_est_deg=0.1, cycle_index_lo=5,
                                saturated=True, e2e_counter=counter), node),
    ]


def setpoint_frame(counter: int, node: int = 1) -> wire.Frame:
    return wire.encode(wire.Setpoint(pos_ref_rad=0.5, vel_ref_rad_s=0.0, tau_ff_nm=1.0, mode=Mode.PD,
                                     cycle_index_lo=counter, e2e_counter=counter), node)


# --- the CRC, bit for bit --------------------------------------------------------------------------

def bitwise_crc8_j1850(data: bytes) -> int:
    """The definition: poly 0x1D MSB first, init 0xFF, final xor 0xFF (independent of wire.py's table)."""
    crc = 0xFF
    for b in data:
        crc ^= b
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1D) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
    return crc ^ 0xFF


def test_crc8_table_of_the_core_is_the_definition():
    for b in range(256):
        for init in (b"", b"\x5a"):
            d = init + bytes((b,))
            assert lib.jfw_crc8_j1850(d, len(d)) == bitwise_crc8_j1850(d), d.hex()


def test_crc8_j1850_check_value():
    assert lib.jfw_crc8_j1850(b"123456789", 9) == 0x4B == wire.crc8_j1850(b"123456789")
    assert lib.jfw_crc8_j1850(ffi.NULL, 0) == wire.crc8_j1850(b"") == 0x00


def test_e2e_crc_matches_wire_py_on_random_bytes():
    rng = random.Random(5)
    for _ in range(2000):
        can_id = rng.randrange(0, 0x800)
        data = bytes(rng.randrange(256) for _ in range(rng.randrange(0, 65)))
        assert c_crc(can_id, data) == wire.e2e_crc(can_id, data), (hex(can_id), data.hex())


def test_the_can_id_is_covered_low_byte_first():
    data = bytes(range(16))
    # wire.py: crc8(id_lo, id_hi, data[1:]) -- the C must not cover byte 0 nor swap the id bytes
    assert c_crc(0x201, data) == wire.crc8_j1850(bytes((0x01, 0x02)) + data[1:])
    assert c_crc(0x201, data) != wire.crc8_j1850(bytes((0x02, 0x01)) + data[1:])
    assert c_crc(0x201, data) == c_crc(0x201, b"\xAA" + data[1:])


@pytest.mark.parametrize("idx", range(4))
def test_frames_encoded_by_wire_py_pass_the_c_check(idx):
    f = sample_frames()[idx]
    rx = rx_new()
    assert check(rx, f.can_id, f.data) == (0, INITIAL)
    assert f.data[0] == c_crc(f.can_id, f.data)


@pytest.mark.parametrize("idx", range(4))
def test_every_single_flipped_bit_fails_the_c_check(idx):
    f = sample_frames()[idx]
    for byte in range(len(f.data)):
        for bit in range(8):
            d = bytearray(f.data)
            d[byte] ^= 1 << bit
            rx = rx_new(max_errors=255)
            assert check(rx, f.can_id, bytes(d)) == (0, CRC_ERROR), (byte, bit)
            with pytest.raises(wire.E2EError):
                wire.decode(f.can_id, bytes(d))
    # the same frame under another node's id (11-bit ids: bits 0..10)
    for bit in range(11):
        rx = rx_new(max_errors=255)
        assert check(rx, f.can_id ^ (1 << bit), f.data)[1] == CRC_ERROR


def test_c_protect_is_decoded_by_wire_py():
    f = setpoint_frame(0)
    d = bytearray(f.data)
    d[0] = 0
    d[1] &= 0xF0
    ctr = ffi.new("uint8_t *", 14)
    buf = ffi.new("uint8_t[]", bytes(d))
    assert lib.jfw_e2e_protect(f.can_id, buf, len(d), ctr) == 0
    assert ctr[0] == 0                      # 14 -> 0
    _, msg = wire.decode(f.can_id, bytes(ffi.buffer(buf, len(d))))
    assert msg.e2e_counter == 14 and msg.pos_ref_rad == 0.5
    ctr[0] = 15
    assert lib.jfw_e2e_protect(f.can_id, buf, len(d), ctr) == 204
    ctr[0] = 0
    assert lib.jfw_e2e_protect(f.can_id, buf, 1, ctr) == 204
    assert lib.jfw_e2e_protect(f.can_id, ffi.NULL, 16, ctr) == 201


# --- counter sequences ------------------------------------------------------------------------------

def run_counters(counters, max_delta=2, max_errors=2):
    rx = rx_new(max_delta, max_errors)
    res = [check(rx, setpoint_frame(c).can_id, setpoint_frame(c).data) for c in counters]
    return rx, res


def test_in_sequence_stream_with_wrap_14_to_0():
    counters = [k % 15 for k in range(40)]          # ..., 13, 14, 0, 1, ... twice
    rx, res = run_counters(counters)
    assert res[0] == (0, INITIAL)
    assert all(r == (0, OK) for r in res[1:])
    assert rx.count[OK] == 39 and rx.count[INITIAL] == 1 and rx.lost_total == 0


def test_repeated_frame_is_discarded_and_counted():
    rx, res = run_counters([3, 4, 4, 5])
    assert [s for _, s in res] == [INITIAL, OK, REPEATED, OK]
    assert all(e == 0 for e, _ in res)                # one duplicate: no fault
    assert rx.count[REPEATED] == 1


def test_repeated_twice_in_a_row_is_a_counter_fault():
    _, res = run_counters([3, 4, 4, 4])
    assert res[2] == (0, REPEATED) and res[3] == (E_COUNTER, REPEATED)


def test_skip_one_is_bridged():
    rx, res = run_counters([3, 5, 6])                 # 4 lost
    assert res == [(0, INITIAL), (0, OK_SOME_LOST), (0, OK)]
    assert rx.lost_total == 1 and rx.count[OK_SOME_LOST] == 1


def test_skip_one_across_the_wrap():
    _, res = run_counters([13, 0, 1])                 # 14 lost
    assert res == [(0, INITIAL), (0, OK_SOME_LOST), (0, OK)]


def test_skip_three_is_a_wrong_sequence_fault():
    rx, res = run_counters([3, 7])                    # 4, 5, 6 lost
    assert res[1] == (E_COUNTER, WRONG_SEQUENCE)
    assert rx.count[WRONG_SEQUENCE] == 1 and rx.last_counter == 7   # resynchronised
    assert check(rx, setpoint_frame(8).can_id, setpoint_frame(8).data) == (0, OK)


def test_skip_two_is_already_several_lost():
    _, res = run_counters([3, 6])                     # 4, 5 lost: two in a row
    assert res[1] == (E_COUNTER, WRONG_SEQUENCE)


def test_max_delta_is_configurable():
    _, res = run_counters([3, 7], max_delta=4)        # 3 lost, bridged with max_delta 4
    assert res[1] == (0, OK_SOME_LOST)
    _, res = run_counters([3, 5], max_delta=1)        # no loss tolerated
    assert res[1] == (E_COUNTER, WRONG_SEQUENCE)


def test_stale_frame_is_a_wrong_sequence():
    _, res = run_counters([3, 4, 5, 2])               # an old frame delivered late
    assert res[3] == (E_COUNTER, WRONG_SEQUENCE)


def test_counter_15_is_invalid():
    f = setpoint_frame(3)
    d = bytearray(f.data)
    d[1] = (d[1] & 0xF0) | 15
    d[0] = wire.e2e_crc(f.can_id, bytes(d))
    rx = rx_new()
    assert check(rx, f.can_id, f.data) == (0, INITIAL)
    assert check(rx, f.can_id, bytes(d)) == (E_COUNTER, WRONG_SEQUENCE)
    assert rx.last_counter == 3                       # no resync on an invalid counter


def test_one_corrupted_frame_is_bridged_two_are_a_crc_fault():
    rx = rx_new()
    good = [setpoint_frame(c) for c in range(6)]
    bad = lambda f: bytes([f.data[0] ^ 0x01]) + f.data[1:]
    assert check(rx, good[0].can_id, good[0].data) == (0, INITIAL)
    assert check(rx, good[1].can_id, bad(good[1])) == (0, CRC_ERROR)
    assert check(rx, good[2].can_id, good[2].data) == (0, OK_SOME_LOST)
    assert check(rx, good[3].can_id, bad(good[3])) == (0, CRC_ERROR)
    assert check(rx, good[4].can_id, bad(good[4])) == (E_CRC, CRC_ERROR)
    assert rx.count[CRC_ERROR] == 3 and rx.consecutive_errors == 2


def test_short_frame_is_a_crc_error():
    rx = rx_new(max_errors=255)
    assert check(rx, 0x201, b"") == (0, CRC_ERROR)
    assert check(rx, 0x201, b"\x00") == (0, CRC_ERROR)


def test_reset_waits_for_a_new_first_frame_and_keeps_the_counts():
    rx, _ = run_counters([3, 4])
    lib.jfw_e2e_rx_reset(rx)
    f = setpoint_frame(11)
    assert check(rx, f.can_id, f.data) == (0, INITIAL)
    assert rx.count[OK] == 1 and rx.count[INITIAL] == 2


def test_configuration_range_and_null_checks():
    rx = ffi.new("jfw_e2e_rx_t *")
    for md, me in ((0, 2), (15, 2), (2, 0), (2, 256)):
        assert lib.jfw_e2e_rx_init(rx, md, me) == 101
    assert lib.jfw_e2e_rx_init(rx, 14, 255) == 0
    st = ffi.new("jfw_e2e_status_t *")
    assert lib.jfw_e2e_check(ffi.NULL, 0x201, b"ab", 2, st) == 201
    assert lib.jfw_e2e_check(rx, 0x201, ffi.NULL, 2, st) == 201
    assert lib.jfw_e2e_check(rx, 0x201, b"ab", 2, ffi.NULL) == 201
    assert sum(rx.count) == 0
    assert [lib.jfw_e2e_accepted(s) for s in range(6)] == [True, True, True, False, False, False]


def test_counts_are_per_class():
    rx, res = run_counters([0, 1, 1, 2, 4, 5, 9, 10], max_errors=255)
    # INITIAL, OK, REPEATED, OK, OK_SOME_LOST, OK, WRONG_SEQUENCE, OK
    assert list(rx.count) == [1, 4, 1, 1, 1, 0]
    assert sum(rx.count) == len(res)


# --- policies (issue 9) -------------------------------------------------------------------------
SAFETY_FIRST, AVAILABILITY = 0, 1


def rx_policy(policy: int, max_delta: int = 2, max_errors: int = 2):
    rx = rx_new(max_delta, max_errors)
    assert lib.jfw_e2e_rx_set_policy(rx, policy) == 0
    return rx


def feed(rx, items) -> list[tuple[int, int]]:
    """items: a counter (a good frame) or ("crc", counter) (its CRC broken)."""
    out = []
    for it in items:
        if isinstance(it, tuple):
            f = setpoint_frame(it[1])
            out.append(check(rx, f.can_id, bytes((f.data[0] ^ 0x01,)) + f.data[1:]))
        else:
            f = setpoint_frame(it)
            out.append(check(rx, f.can_id, f.data))
    return out


def test_policy_enum_init_and_range():
    assert (lib.JFW_E2E_POLICY_SAFETY_FIRST, lib.JFW_E2E_POLICY_AVAILABILITY, lib.JFW_E2E_N_POLICIES) == (0, 1, 2)
    rx = rx_new()
    assert rx.policy == SAFETY_FIRST                  # init: today's behaviour
    assert lib.jfw_e2e_rx_set_policy(rx, 2) == 101 and rx.policy == SAFETY_FIRST
    assert lib.jfw_e2e_rx_set_policy(ffi.NULL, 1) == 201
    assert lib.jfw_e2e_rx_set_policy(rx, AVAILABILITY) == 0 and rx.policy == AVAILABILITY


def test_the_e2e_policy_parameter_is_row_27_integer_0_or_1_default_1():
    lo, hi, v = ffi.new("int64_t *"), ffi.new("int64_t *"), ffi.new("int64_t *")
    assert ffi.string(lib.jfw_param_name(27)) == b"e2e_policy" and lib.JFW_N_PARAMS == 31   # 28, 29: issue 11; 30: issue 20
    assert lib.jfw_param_range(27, lo, hi) == 0 and (lo[0], hi[0]) == (0, 1_000_000)
    assert lib.jfw_param_default(27, v) and v[0] == 1_000_000


@pytest.mark.parametrize("policy", [SAFETY_FIRST, AVAILABILITY])
def test_both_policies_accept_a_clean_stream_and_bridge_one_loss(policy):
    rx = rx_policy(policy)
    assert feed(rx, [3, 4, 6, 7]) == [(0, INITIAL), (0, OK), (0, OK_SOME_LOST), (0, OK)]
    assert rx.lost_total == 1 and rx.lost_last == 0


def test_availability_crc_errors_never_fault_and_never_become_the_reference():
    rx = rx_policy(AVAILABILITY)
    res = feed(rx, [3] + [("crc", 9)] * 50 + [4])
    assert res[0] == (0, INITIAL) and all(r == (0, CRC_ERROR) for r in res[1:-1])
    assert res[-1] == (0, OK) and rx.last_counter == 4    # the reference was kept through the flood
    assert rx.count[CRC_ERROR] == 50 and rx.consecutive_errors == 0


def test_safety_first_faults_on_the_second_crc_error_in_a_row_as_before():
    rx = rx_policy(SAFETY_FIRST)
    assert feed(rx, [3, ("crc", 4), ("crc", 4)]) == [(0, INITIAL), (0, CRC_ERROR), (E_CRC, CRC_ERROR)]


def test_availability_repeated_frames_never_fault():
    rx = rx_policy(AVAILABILITY)
    res = feed(rx, [3, 4, 4, 4, 4, 5])
    assert [s for _, s in res] == [INITIAL, OK, REPEATED, REPEATED, REPEATED, OK]
    assert all(e == 0 for e, _ in res) and rx.last_counter == 5


def test_availability_counter_15_is_discarded_without_fault_or_candidate():
    f = setpoint_frame(3)
    d = bytearray(f.data)
    d[1] = (d[1] & 0xF0) | 15
    d[0] = wire.e2e_crc(f.can_id, bytes(d))
    rx = rx_policy(AVAILABILITY)
    assert check(rx, f.can_id, f.data) == (0, INITIAL)
    assert check(rx, f.can_id, bytes(d)) == (0, WRONG_SEQUENCE)
    assert rx.has_candidate == 0 and rx.last_counter == 3


def test_availability_a_jump_is_a_candidate_dropped_when_the_reference_continues():
    rx = rx_policy(AVAILABILITY)
    assert feed(rx, [3, 10]) == [(0, INITIAL), (0, WRONG_SEQUENCE)]      # lucky CRC-valid junk
    assert (rx.has_candidate, rx.candidate_counter, rx.last_counter) == (1, 10, 3)   # no resync
    assert feed(rx, [4]) == [(0, OK)]                 # the valid stream continues: junk dropped
    assert rx.has_candidate == 0 and rx.last_counter == 4
    assert feed(rx, [11]) == [(0, WRONG_SEQUENCE)]    # continues the old junk, not the reference: new candidate
    assert rx.has_candidate == 1 and rx.candidate_counter == 11


def test_availability_a_jump_the_next_crc_valid_frame_confirms_is_a_counter_fault():
    rx = rx_policy(AVAILABILITY)
    # 4, 5 lost: 6 is a jump (candidate), 7 continues from it: a genuine two-frame loss
    assert feed(rx, [3, 6, 7]) == [(0, INITIAL), (0, WRONG_SEQUENCE), (E_COUNTER, WRONG_SEQUENCE)]
    assert rx.last_counter == 7 and rx.has_candidate == 0     # the new sequence is the reference
    assert feed(rx, [8]) == [(0, OK)]


def test_availability_crc_errors_between_the_jump_and_its_confirmation_change_nothing():
    rx = rx_policy(AVAILABILITY)
    assert feed(rx, [3, 6, ("crc", 7), ("crc", 7), 8])[-1] == (E_COUNTER, WRONG_SEQUENCE)   # 8 - 6 = 2 <= max_delta


def test_availability_a_second_unrelated_jump_replaces_the_candidate():
    rx = rx_policy(AVAILABILITY)
    assert feed(rx, [3, 9, 13]) == [(0, INITIAL), (0, WRONG_SEQUENCE), (0, WRONG_SEQUENCE)]
    assert rx.candidate_counter == 13
    assert feed(rx, [14]) == [(E_COUNTER, WRONG_SEQUENCE)]


def test_availability_a_repeat_of_the_candidate_does_not_confirm_it():
    rx = rx_policy(AVAILABILITY)
    assert feed(rx, [3, 9, 9]) == [(0, INITIAL), (0, WRONG_SEQUENCE), (0, WRONG_SEQUENCE)]
    assert feed(rx, [4]) == [(0, OK)]


def test_availability_a_stale_frame_is_discarded_without_fault_or_resync():
    rx = rx_policy(AVAILABILITY)
    assert feed(rx, [3, 4, 5, 2, 6]) == [(0, INITIAL), (0, OK), (0, OK), (0, WRONG_SEQUENCE), (0, OK)]


def test_safety_first_still_faults_a_jump_at_once_and_resynchronises():
    rx = rx_policy(SAFETY_FIRST)
    assert feed(rx, [3, 10]) == [(0, INITIAL), (E_COUNTER, WRONG_SEQUENCE)]
    assert rx.last_counter == 10 and rx.has_candidate == 0


@pytest.mark.parametrize("policy", [SAFETY_FIRST, AVAILABILITY])
def test_a_flood_between_the_frames_of_a_valid_stream_faults_only_safety_first(policy):
    """Four random frames between every two valid ones (a babbling sender on the stream's id;
    random bytes pass the CRC-8 one time in 256, about 47 times here): AVAILABILITY never faults,
    SAFETY_FIRST does (two discarded frames in a row)."""
    rng = random.Random(9)
    rx = rx_policy(policy)
    errs = []
    lucky = 0
    for k in range(3000):
        f = setpoint_frame(k % 15)
        errs.append(check(rx, f.can_id, f.data)[0])
        for _ in range(4):
            junk = bytes(rng.randrange(256) for _ in range(16))
            lucky += junk[0] == wire.e2e_crc(f.can_id, junk)
            errs.append(check(rx, f.can_id, junk)[0])
    if policy == AVAILABILITY:
        assert set(errs) == {0} and lucky > 20
        assert rx.count[OK] + rx.count[OK_SOME_LOST] >= 2990
    else:
        assert set(errs) - {0}


def test_reset_and_set_policy_drop_the_candidate_and_keep_the_policy():
    rx = rx_policy(AVAILABILITY)
    feed(rx, [3, 9])
    lib.jfw_e2e_rx_reset(rx)
    assert rx.has_candidate == 0 and rx.policy == AVAILABILITY
    feed(rx, [3, 9])
    assert lib.jfw_e2e_rx_set_policy(rx, AVAILABILITY) == 0 and rx.has_candidate == 0 and rx.last_counter == 3


# --- CRC-32 of the parameter block (HEARTBEAT hb_param_crc32) ----------------------------------

def test_params_crc32_is_zlibs_crc32_over_the_int64_micro_values_little_endian():
    rng = random.Random(1)
    p = ffi.new("jfw_params_t *")
    for _ in range(200):
        vals = [rng.randrange(-2**63, 2**63) for _ in range(lib.JFW_N_PARAMS)]
        for i, v in enumerate(vals):
            assert lib.jfw_param_set(p, i, v) == 0
        assert lib.jfw_params_crc32(p) == zlib.crc32(struct.pack(f"<{len(vals)}q", *vals))
    lib.jfw_params_defaults(p)
    vals = [getattr(p, ffi.string(lib.jfw_param_name(i)).decode()) for i in range(lib.JFW_N_PARAMS)]
    assert lib.jfw_params_crc32(p) == zlib.crc32(struct.pack(f"<{len(vals)}q", *vals)) == block_crc32(vals)
    assert lib.jfw_params_crc32(ffi.NULL) == 0


# --- issue 9 review: judge and commit, the candidate before REPEATED, the loss sweep -----------

def judge(rx, counter: int, crc_ok: bool = True) -> tuple[int, int, int]:
    """(jfw_err_t, status, lost) of jfw_e2e_judge: the verdict without side effects."""
    st = ffi.new("jfw_e2e_status_t *")
    lost = ffi.new("uint32_t *")
    err = lib.jfw_e2e_judge(rx, counter, crc_ok, st, lost)
    return int(err), int(st[0]), int(lost[0])


def snapshot(rx) -> bytes:
    return bytes(ffi.buffer(rx, ffi.sizeof("jfw_e2e_rx_t")))


@pytest.mark.parametrize("policy", [SAFETY_FIRST, AVAILABILITY])
def test_judge_has_no_side_effects_and_commit_applies_what_it_judged(policy):
    rng = random.Random(policy)
    rx_a, rx_b = rx_policy(policy), rx_policy(policy)
    for _ in range(3000):
        counter, crc_ok = rng.choice([rng.randrange(16), rng.randrange(15)]), rng.random() > 0.2
        before = snapshot(rx_a)
        verdict = judge(rx_a, counter, crc_ok)
        assert snapshot(rx_a) == before                        # judging changed nothing
        st = ffi.new("jfw_e2e_status_t *")
        err = int(lib.jfw_e2e_commit(rx_a, counter, crc_ok, st))
        assert (err, int(st[0])) == verdict[:2]
        st_b = ffi.new("jfw_e2e_status_t *")
        assert int(lib.jfw_e2e_classify(rx_b, counter, crc_ok, st_b)) == err   # classify = judge + commit
        assert snapshot(rx_a) == snapshot(rx_b)
        if verdict[1] == OK_SOME_LOST:
            assert verdict[2] == rx_a.lost_last


def test_judge_null_checks():
    st = ffi.new("jfw_e2e_status_t *")
    assert lib.jfw_e2e_judge(ffi.NULL, 0, True, st, ffi.NULL) == 201
    assert lib.jfw_e2e_judge(rx_new(), 0, True, ffi.NULL, ffi.NULL) == 201
    assert lib.jfw_e2e_judge(rx_new(), 0, True, st, ffi.NULL) == 0 and st[0] == INITIAL


def test_availability_a_loss_of_13_is_confirmed_at_the_frame_that_repeats_the_reference():
    """Counters 0..4, then 13 lost (5..14, 0, 1, 2): the next genuine counter is 3 (delta 14 from
    the reference 4: the candidate), the one after 4 (delta 0: REPEATED from the reference, but
    delta 1 from the candidate): that frame confirms the loss."""
    rx = rx_policy(AVAILABILITY)
    feed(rx, [0, 1, 2, 3, 4])
    assert feed(rx, [3]) == [(0, WRONG_SEQUENCE)] and (rx.has_candidate, rx.candidate_counter) == (1, 3)
    assert feed(rx, [4]) == [(E_COUNTER, WRONG_SEQUENCE)]
    assert rx.last_counter == 4 and rx.has_candidate == 0                  # the new sequence taken
    assert feed(rx, [5]) == [(0, OK)]


def test_availability_a_frame_that_continues_reference_and_candidate_continues_the_reference():
    """Junk with counter 3 (delta 14 from the reference 4) is a candidate; the genuine 5 is delta 1
    from the reference and delta 2 from the candidate: the reference's continuation, no fault."""
    rx = rx_policy(AVAILABILITY)
    feed(rx, [0, 1, 2, 3, 4])
    assert feed(rx, [3, 5, 6]) == [(0, WRONG_SEQUENCE), (0, OK), (0, OK)] and rx.has_candidate == 0


def test_availability_the_genuine_13_loss_is_still_confirmed_after_a_junk_candidate():
    """A junk candidate (counter 9) pending when the genuine 13-frame loss happens: the first
    genuine frame after the loss (3) replaces it, the next (4, delta 0 from the reference)
    confirms."""
    rx = rx_policy(AVAILABILITY)
    feed(rx, [0, 1, 2, 3, 4])
    assert feed(rx, [9, 3, 4]) == [(0, WRONG_SEQUENCE), (0, WRONG_SEQUENCE), (E_COUNTER, WRONG_SEQUENCE)]


def faults_after_loss(policy: int, loss: int, max_delta: int = 2) -> bool:
    """A clean stream 0..9, `loss` frames lost, then 30 more: whether the receiver faults."""
    rx = rx_policy(policy, max_delta=max_delta)
    seq = list(range(10)) + list(range(10 + loss, 40 + loss))
    return any(e != 0 for e, _ in feed(rx, [c % 15 for c in seq]))


# A loss of L frames puts the next counter at delta (L + 1) mod 15 from the reference. A 15-value
# counter cannot see L = 15 m - 1 (delta 0: REPEATED, discarded, then delta 1: OK), L = 15 m (delta 1)
# or L = 15 m + 1 (delta 2 <= max_delta: bridged as 1 lost); L = 1 is the designed bridge.
BLIND = {L for L in range(1, 50) if L % 15 in (14, 0, 1)}


def test_the_blind_spot_of_the_counter_is_15m_minus_1_15m_and_15m_plus_1():
    assert sorted(BLIND) == [1, 14, 15, 16, 29, 30, 31, 44, 45, 46]


@pytest.mark.parametrize("loss", range(1, 50))
def test_loss_sweep_availability_faults_wherever_safety_first_faults(loss):
    sf, av = faults_after_loss(SAFETY_FIRST, loss), faults_after_loss(AVAILABILITY, loss)
    assert sf == av == (loss not in BLIND)


def test_the_log_readers_counter_check_has_the_firmwares_constants():
    """host/canbus/e2e.py judges a log's frames as firmware/core/e2e.c does: one source, jfw_e2e.h."""
    assert e2e.E2E_MAX_DELTA_DEFAULT == lib.JFW_E2E_MAX_DELTA_DEFAULT
    assert e2e.E2E_COUNTER_MAX == lib.JFW_E2E_COUNTER_MAX
