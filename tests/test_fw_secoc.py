"""The authenticator of a bus frame (include/jfw_secoc.h, host/canbus/secoc.py; issue 23): the C
node layer and the host compute the same truncated MAC for every id, payload length and freshness;
a MAC fails for any other bit of the id, the payload, the freshness or the key, and for any other
MAC; a receiver's freshness takes a frame only ahead of the last one it accepted, so a replayed or
reordered frame is refused and a frame after lost ones (fewer than 256) is taken."""
from __future__ import annotations

import random

import pytest
from cryptography.hazmat.primitives.ciphers import algorithms
from cryptography.hazmat.primitives.cmac import CMAC

from host.canbus import secoc
from host.control.fw import load_library

ffi, lib = load_library()


def c_key(key: bytes):
    k = ffi.new("jfw_cmac_t *")
    lib.jfw_cmac_init(k, key)
    return k


def c_mac(key: bytes, data_id: int, payload: bytes, fv: int) -> bytes | None:
    out = ffi.new("uint8_t[4]")
    ok = lib.jfw_secoc_mac(c_key(key), data_id, payload if payload else ffi.NULL, len(payload), fv, out)
    return bytes(out) if ok else None


def c_verify(key: bytes, data_id: int, payload: bytes, fv: int, mac: bytes) -> bool:
    return bool(lib.jfw_secoc_verify(c_key(key), data_id, payload if payload else ffi.NULL, len(payload), fv, mac))


def test_the_c_node_and_the_host_compute_the_same_mac_at_every_can_fd_length():
    rng = random.Random(23)
    for length in (0, 1, 2, 7, 8, 12, 16, 20, 24, 32, 48, 58, 64):
        for _ in range(20):
            key, pay = rng.randbytes(16), rng.randbytes(length)
            cid, fv = rng.randrange(0x800), rng.getrandbits(32)
            assert c_mac(key, cid, pay, fv) == secoc.mac(key, cid, pay, fv), (length, cid, fv)


def test_the_mac_is_cmac_over_id_payload_freshness_big_endian_truncated_to_its_first_4_bytes():
    key = bytes.fromhex("2b7e151628aed2a6abf7158809cf4f3c")
    c = CMAC(algorithms.AES(key))
    c.update(bytes.fromhex("0681") + b"\x01\x02\x03" + bytes.fromhex("00010203"))
    assert c_mac(key, 0x681, b"\x01\x02\x03", 0x00010203) == c.finalize()[:4]


def test_a_payload_longer_than_can_fd_is_refused_by_both_sides():
    assert c_mac(bytes(16), 1, bytes(65), 0) is None
    with pytest.raises(ValueError, match="at most 64"):
        secoc.mac(bytes(16), 1, bytes(65), 0)
    with pytest.raises(ValueError, match="16 bytes"):
        secoc.mac(bytes(15), 1, b"", 0)


def test_the_mac_fails_for_any_other_bit_of_id_payload_freshness_key_or_mac():
    rng = random.Random(5)
    key, pay, cid, fv = rng.randbytes(16), rng.randbytes(12), 0x182, 0x1234_5678
    mac = secoc.mac(key, cid, pay, fv)
    assert c_verify(key, cid, pay, fv, mac)
    for bit in range(11):
        assert not c_verify(key, cid ^ (1 << bit), pay, fv, mac)            # another id: another node's
    for bit in range(8 * len(pay)):
        p = bytearray(pay)
        p[bit // 8] ^= 1 << (bit % 8)
        assert not c_verify(key, cid, bytes(p), fv, mac)
    for bit in range(32):
        assert not c_verify(key, cid, pay, fv ^ (1 << bit), mac)           # a replay: another freshness
    for bit in range(128):
        k = bytearray(key)
        k[bit // 8] ^= 1 << (bit % 8)
        assert not c_verify(bytes(k), cid, pay, fv, mac)                   # another drive's key
    for bit in range(32):
        m = bytearray(mac)
        m[bit // 8] ^= 1 << (bit % 8)
        assert not c_verify(key, cid, pay, fv, bytes(m))
    assert not c_verify(key, cid, pay[:-1], fv, mac)                       # a truncated payload


def _c_fresh(last: int):
    f = ffi.new("jfw_secoc_fresh_t *")
    f.last = last
    return f


@pytest.mark.parametrize("last,low,expected", [
    (0, 1, 1),                     # the first frame of a sender counting from 1
    (0x0105, 0x06, 0x0106),        # the next one
    (0x0105, 0x10, 0x0110),        # ten lost: still taken
    (0x01FF, 0x00, 0x0200),        # the low byte wrapped
    (0x0105, 0x05, 0x0205),        # the last frame again: only 256 ahead would match, its MAC fails
    (0x0105, 0x04, 0x0204),        # an older frame: the same
])
def test_the_freshness_candidate_is_the_next_value_with_those_low_bits(last, low, expected):
    assert lib.jfw_secoc_fresh_candidate(_c_fresh(last), low) == expected
    assert secoc.Freshness(last).candidate(low) == expected


def test_a_replayed_or_reordered_frame_is_refused_and_a_frame_after_a_loss_is_taken():
    """A sender's frames 1..6 with their MACs; the receiver sees 1, 2, 2 (replay), 4 (3 lost),
    3 (late), 5, 6: it takes 1, 2, 4, 5, 6."""
    key, cid = bytes(range(16)), 0x702
    frames = {fv: (b"hb" + bytes([fv]), secoc.mac(key, cid, b"hb" + bytes([fv]), fv)) for fv in range(1, 7)}
    f = _c_fresh(0)
    taken = []
    for sent in (1, 2, 2, 4, 3, 5, 6):
        pay, mac = frames[sent]
        cand = lib.jfw_secoc_fresh_candidate(f, sent & 0xFF)
        if c_verify(key, cid, pay, cand, mac):
            lib.jfw_secoc_fresh_accept(f, cand)
            taken.append(cand)
    assert taken == [1, 2, 4, 5, 6]


def test_the_freshness_wraps_at_2_to_the_32_alike_in_c_and_on_the_host():
    # past 2^32 the value wraps to small numbers (a key is to be replaced before, jfw_secoc.h)
    for last, low, expected in ((0xFFFF_FFF0, 0x05, 0x05), (0xFFFF_FFFF, 0xFF, 0xFF), (0xFFFF_FF05, 0x05, 0x05),
                                (0xFFFF_FF05, 0x06, 0xFFFF_FF06)):
        assert lib.jfw_secoc_fresh_candidate(_c_fresh(last), low) == expected
        assert secoc.Freshness(last).candidate(low) == expected
