"""AES-128 and AES-CMAC in the node layer (include/jfw_cmac.h, issue 23): the bus's authenticator
is the standard one, checked against the standards' own examples and against an independent
implementation (the `cryptography` package, OpenSSL underneath) on random keys and lengths; the
comparison a receiver makes is exact at every byte and every length."""
from __future__ import annotations

import random

import pytest
from cryptography.hazmat.primitives.ciphers import Cipher, algorithms, modes
from cryptography.hazmat.primitives.cmac import CMAC

from host.control.fw import load_library

ffi, lib = load_library()

RFC4493_KEY = bytes.fromhex("2b7e151628aed2a6abf7158809cf4f3c")
RFC4493_MSG = bytes.fromhex("6bc1bee22e409f96e93d7e117393172a" "ae2d8a571e03ac9c9eb76fac45af8e51"
                            "30c81c46a35ce411e5fbc1191a0a52ef" "f69f2445df4f9b17ad2b417be66c3710")


def c_aes(key: bytes, block: bytes) -> bytes:
    aes = ffi.new("jfw_aes128_t *")
    lib.jfw_aes128_expand(aes, key)
    out = ffi.new("uint8_t[16]")
    lib.jfw_aes128_encrypt(aes, block, out)
    return bytes(out)


def c_cmac(key: bytes, msg: bytes) -> bytes:
    c = ffi.new("jfw_cmac_t *")
    lib.jfw_cmac_init(c, key)
    mac = ffi.new("uint8_t[16]")
    lib.jfw_cmac(c, msg if msg else ffi.NULL, len(msg), mac)
    return bytes(mac)


def ref_cmac(key: bytes, msg: bytes) -> bytes:
    m = CMAC(algorithms.AES(key))
    m.update(msg)
    return m.finalize()


def test_aes128_encrypts_the_fips197_appendix_c1_example():
    key = bytes(range(16))
    plain = bytes.fromhex("00112233445566778899aabbccddeeff")
    assert c_aes(key, plain).hex() == "69c4e0d86a7b0430d8cdb78070b4c55a"


def test_aes128_key_expansion_ends_in_fips197_appendix_a1s_last_round_key():
    aes = ffi.new("jfw_aes128_t *")
    lib.jfw_aes128_expand(aes, RFC4493_KEY)
    last = b"".join(int(w).to_bytes(4, "little") for w in aes.rk[40:44])      # a column a word, byte r at 8r
    assert last.hex() == "d014f9a8c9ee2589e13f0cc8b6630ca6"


def test_aes128_agrees_with_openssl_on_random_keys_and_blocks():
    rng = random.Random(23)
    for _ in range(200):
        key, block = rng.randbytes(16), rng.randbytes(16)
        enc = Cipher(algorithms.AES(key), modes.ECB()).encryptor()
        assert c_aes(key, block) == enc.update(block) + enc.finalize()


def test_cmac_subkeys_are_rfc4493s():
    c = ffi.new("jfw_cmac_t *")
    lib.jfw_cmac_init(c, RFC4493_KEY)
    assert bytes(c.k1).hex() == "fbeed618357133667c85e08f7236a8de"
    assert bytes(c.k2).hex() == "f7ddac306ae266ccf90bc11ee46d513b"


@pytest.mark.parametrize("length,mac", [
    (0, "bb1d6929e95937287fa37d129b756746"),
    (16, "070a16b46b4d4144f79bdd9dd04a287c"),
    (40, "dfa66747de9ae63030ca32611497c827"),
    (64, "51f0bebf7e3b9d92fc49741779363cfe"),
])
def test_cmac_gives_the_four_examples_of_rfc4493_section_4(length, mac):
    assert c_cmac(RFC4493_KEY, RFC4493_MSG[:length]).hex() == mac


def test_cmac_agrees_with_the_cryptography_package_at_every_length_to_80_bytes():
    rng = random.Random(4493)
    for length in range(81):
        for _ in range(3):
            key, msg = rng.randbytes(16), rng.randbytes(length)
            assert c_cmac(key, msg) == ref_cmac(key, msg), (length, key.hex(), msg.hex())


def test_a_mac_changes_with_any_single_bit_of_the_message_or_the_key():
    rng = random.Random(7)
    key, msg = rng.randbytes(16), rng.randbytes(24)
    mac = c_cmac(key, msg)
    for bit in range(8 * len(msg)):
        flipped = bytearray(msg)
        flipped[bit // 8] ^= 1 << (bit % 8)
        assert c_cmac(key, bytes(flipped)) != mac
    for bit in range(128):
        k = bytearray(key)
        k[bit // 8] ^= 1 << (bit % 8)
        assert c_cmac(bytes(k), msg) != mac


def test_the_constant_time_compare_is_exact_at_every_byte_and_length():
    rng = random.Random(1)
    for n in range(0, 17):
        a = rng.randbytes(n)
        assert lib.jfw_ct_equal(a, a, n)
        for i in range(n):
            for flip in (0x01, 0x80, 0xFF):
                b = bytearray(a)
                b[i] ^= flip
                assert not lib.jfw_ct_equal(a, bytes(b), n)
    assert lib.jfw_ct_equal(b"\x00", b"\xff", 0)       # no byte compared: equal
