"""The authenticator of a bus frame in the manner of AUTOSAR SecOC (issue 23), the host's side of
firmware/include/jfw_secoc.h and firmware/node/node_keys.c, bit for bit: the first MAC_BYTES of
AES-CMAC(key, data id (2 bytes, big endian) || payload || freshness (4 bytes, big endian)), the
session and run keys derived from the provisioned ones, and a frame sealed or checked as the DBC
lays it out (the MAC in its last 4 bytes; byte 0, the E2E CRC of the frames that have one, computed
after it and over it). AES-CMAC is the `cryptography` package's (OpenSSL); why 32 bits of MAC is
said in the C header. Which key and which freshness each frame takes: host/canbus/auth.py."""
from __future__ import annotations

import hmac

from cryptography.hazmat.primitives.ciphers import algorithms
from cryptography.hazmat.primitives.cmac import CMAC

from host.canbus.e2e import e2e_crc

MAC_BYTES = 4
PAYLOAD_MAX = 64
KEY_BYTES = 16
LABEL_SESSION = b"FJ-S"      # node_keys.c's labels: a session's and a run's key from one value are unrelated
LABEL_RUN = b"FJ-R"


def _auth_input(data_id: int, payload: bytes, freshness: int) -> bytes:
    return data_id.to_bytes(2, "big") + bytes(payload) + (freshness & 0xFFFFFFFF).to_bytes(4, "big")


def _check_key(key: bytes) -> None:
    if len(key) != KEY_BYTES:
        raise ValueError(f"an AES-128 key is {KEY_BYTES} bytes, not {len(key)}")


def mac(key: bytes, data_id: int, payload: bytes, freshness: int) -> bytes:
    """The truncated MAC; ValueError for a key that is not 16 bytes or a payload over 64."""
    return Key(key).mac(data_id, payload, freshness)


class Key:
    """A CMAC key expanded once: a MAC is then a copy of the keyed context, not a key set-up."""

    def __init__(self, key: bytes) -> None:
        _check_key(key)
        self._cmac = CMAC(algorithms.AES(bytes(key)))

    def mac(self, data_id: int, payload: bytes, freshness: int) -> bytes:
        if len(payload) > PAYLOAD_MAX:
            raise ValueError(f"a CAN FD payload is at most {PAYLOAD_MAX} bytes, not {len(payload)}")
        c = self._cmac.copy()
        c.update(_auth_input(data_id, payload, freshness))
        return c.finalize()[:MAC_BYTES]


def derive(master: bytes, label: bytes, value: int) -> bytes:
    """jfw_secoc_derive's key: AES-CMAC(master, label (4 bytes) || value (4 bytes, big endian))."""
    _check_key(master)
    if len(label) != 4:
        raise ValueError("a derivation label is 4 bytes")
    c = CMAC(algorithms.AES(bytes(master)))
    c.update(bytes(label) + (value & 0xFFFFFFFF).to_bytes(4, "big"))
    return c.finalize()


def seal(key: Key, can_id: int, data: bytes, freshness: int, e2e: bool) -> bytes:
    """`data` with its MAC in the last MAC_BYTES: over bytes 1.. of an E2E frame (whose CRC in byte
    0 is then computed again, over the MAC too), over bytes 0.. of one without."""
    n = len(data) - MAC_BYTES
    first = 1 if e2e else 0
    out = bytes(data[:n]) + key.mac(can_id, bytes(data[first:n]), freshness)
    if e2e:
        out = bytes((e2e_crc(can_id, out),)) + out[1:]
    return out


def check(key: Key, can_id: int, data: bytes, freshness: int, e2e: bool) -> bool:
    """Whether `data`'s last MAC_BYTES are its MAC under `key` and `freshness` (constant time)."""
    first = 1 if e2e else 0
    n = len(data) - MAC_BYTES
    if n < first:
        return False
    return hmac.compare_digest(key.mac(can_id, bytes(data[first:n]), freshness), bytes(data[n:]))
