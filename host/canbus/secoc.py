"""The authenticator of a bus frame in the manner of AUTOSAR SecOC (issue 23), the host's side of
firmware/include/jfw_secoc.h, bit for bit: the first MAC_BYTES of AES-CMAC(key, data id (2 bytes,
big endian) || payload || freshness (4 bytes, big endian)), and the receiver's reconstruction of a
freshness value of which a frame carries the low FV_TX_BITS. AES-CMAC is the `cryptography`
package's (OpenSSL); why 32 bits of MAC is said in the C header."""
from __future__ import annotations

import hmac
from dataclasses import dataclass

from cryptography.hazmat.primitives.ciphers import algorithms
from cryptography.hazmat.primitives.cmac import CMAC

MAC_BYTES = 4
FV_TX_BITS = 8
PAYLOAD_MAX = 64
KEY_BYTES = 16


def _auth_input(data_id: int, payload: bytes, freshness: int) -> bytes:
    return data_id.to_bytes(2, "big") + bytes(payload) + (freshness & 0xFFFFFFFF).to_bytes(4, "big")


def mac(key: bytes, data_id: int, payload: bytes, freshness: int) -> bytes:
    """The truncated MAC; ValueError for a key that is not 16 bytes or a payload over 64."""
    if len(key) != KEY_BYTES:
        raise ValueError(f"an AES-128 key is {KEY_BYTES} bytes, not {len(key)}")
    if len(payload) > PAYLOAD_MAX:
        raise ValueError(f"a CAN FD payload is at most {PAYLOAD_MAX} bytes, not {len(payload)}")
    c = CMAC(algorithms.AES(key))
    c.update(_auth_input(data_id, payload, freshness))
    return c.finalize()[:MAC_BYTES]


def verify(key: bytes, data_id: int, payload: bytes, freshness: int, received: bytes) -> bool:
    """True iff `received` is the truncated MAC (compared in constant time)."""
    return len(received) == MAC_BYTES and hmac.compare_digest(mac(key, data_id, payload, freshness), received)


@dataclass
class Freshness:
    """The receiver's freshness of one sender's message: `last` accepted value."""
    last: int = 0

    def candidate(self, fv_low: int) -> int:
        """The freshness these low bits stand for, modulo 2^32 as in C (jfw_secoc_fresh_candidate)."""
        m = (1 << FV_TX_BITS) - 1
        c = (self.last & ~m) | (fv_low & m)
        return (c if c > self.last else c + m + 1) & 0xFFFFFFFF

    def accept(self, candidate: int) -> None:
        self.last = candidate
