"""The authenticator of a bus frame (include/jfw_secoc.h, host/canbus/secoc.py; issue 23): the C
node layer and the host compute the same truncated MAC for every id, payload length and freshness;
a MAC fails for any other bit of the id, the payload, the freshness or the key, and for any other
MAC; the session and run keys are derived alike; a sealed frame is laid out as the DBC says. What a
drive does with a frame that fails (and the freshness rules): tests/test_fw_node_auth.py."""
from __future__ import annotations

import random

import pytest
from cryptography.hazmat.primitives.ciphers import algorithms
from cryptography.hazmat.primitives.cmac import CMAC

from host.canbus import secoc
from host.canbus.e2e import e2e_crc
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


def test_a_session_or_run_key_is_derived_alike_in_c_and_on_the_host():
    """jfw_secoc_derive = secoc.derive: AES-CMAC(master, label || value big endian) as a key; a MAC
    under the C key verifies under the host's and not under the master's or the other label's."""
    rng = random.Random(17)
    for _ in range(20):
        master, value = rng.randbytes(16), rng.getrandbits(32)
        for label in (secoc.LABEL_SESSION, secoc.LABEL_RUN):
            out = ffi.new("jfw_cmac_t *")
            lib.jfw_secoc_derive(out, c_key(master), label, value)
            derived = secoc.derive(master, label, value)
            mac = ffi.new("uint8_t[4]")
            assert lib.jfw_secoc_mac(out, 0x701, b"frame", 5, 9, mac)
            assert bytes(mac) == secoc.mac(derived, 0x701, b"frame", 9)
            assert bytes(mac) != secoc.mac(master, 0x701, b"frame", 9)
        assert secoc.derive(master, secoc.LABEL_SESSION, value) != secoc.derive(master, secoc.LABEL_RUN, value)


def test_a_sealed_frame_carries_its_mac_last_and_an_e2e_crc_over_it():
    key = secoc.Key(bytes(range(16)))
    data = bytes([0, 3]) + bytes(range(2, 16)) + bytes(4)
    sealed = secoc.seal(key, 0x101, data, 77, e2e=True)
    assert sealed[1:-4] == data[1:-4] and sealed[-4:] == key.mac(0x101, data[1:-4], 77)
    assert sealed[0] == e2e_crc(0x101, sealed)
    assert secoc.check(key, 0x101, sealed, 77, e2e=True)
    assert not secoc.check(key, 0x101, sealed, 78, e2e=True)
    req = secoc.seal(key, 0x000, bytes(16), 5, e2e=False)                 # a request: no CRC, byte 0 under the MAC
    assert req[-4:] == key.mac(0x000, bytes(12), 5) and secoc.check(key, 0x000, req, 5, e2e=False)
    assert not secoc.check(key, 0x000, bytes([1]) + req[1:], 5, e2e=False)
