"""The end-to-end protection of the cyclic frames (AUTOSAR E2E profile 1 layout): byte 0 a CRC-8
(SAE J1850) over the CAN id and the payload, the low nibble of byte 1 a rolling counter 0..14
(the caller chooses it). The C side is firmware/core/e2e.c, bit for bit."""
from __future__ import annotations

from host.canbus.dbc import message as _message

E2E_COUNTER_MAX = 14          # profile 1: 15 is not a valid counter value


def is_cyclic(msg_type: type) -> bool:
    """Cyclic messages carry the E2E header (CRC-8 and counter)."""
    return "e2e_crc8" in _message(msg_type.DBC_NAME).signal_tree


def _crc8_table() -> tuple[int, ...]:
    table = []
    for byte in range(256):
        crc = byte
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1D) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
        table.append(crc)
    return tuple(table)


_CRC8_TABLE = _crc8_table()      # immutable: a table-driven CRC is 8x faster in the lockstep loop


def crc8_j1850(data: bytes, crc: int = 0xFF) -> int:
    """CRC-8/SAE-J1850: polynomial 0x1D, initial 0xFF, final XOR 0xFF, not reflected.
    crc8_j1850(b"123456789") == 0x4B."""
    t = _CRC8_TABLE
    for b in data:
        crc = t[crc ^ b]
    return crc ^ 0xFF


def e2e_crc(can_id_: int, payload: bytes) -> int:
    """CRC of a cyclic frame: over the CAN id (data id: low byte, high byte) and payload[1:], so
    that a frame replayed under another id or node fails as surely as a corrupted one."""
    return crc8_j1850(bytes((can_id_ & 0xFF, (can_id_ >> 8) & 0xFF)) + payload[1:])


# --- the receiver's counter check, as firmware/core/e2e.c judges it (policy SAFETY_FIRST) --------

E2E_MAX_DELTA_DEFAULT = 2     # firmware/include/jfw_e2e.h: one lost or corrupted frame bridged
# the verdicts on a frame whose CRC matched (jfw_e2e_status_t's names)
INITIAL, OK, OK_SOME_LOST, REPEATED, WRONG_SEQUENCE = ("initial", "ok", "ok_some_lost", "repeated",
                                                       "wrong_sequence")
E2E_ACCEPTED = frozenset((INITIAL, OK, OK_SOME_LOST))


def counter_of(payload: bytes) -> int:
    """The rolling counter of a cyclic frame: byte 1's low nibble (15 is not a counter value)."""
    return payload[1] & 0x0F


def judge_counter(counter: int, last: int | None, max_delta: int = E2E_MAX_DELTA_DEFAULT) -> str:
    """The verdict on a CRC-valid frame's counter after `last`, the counter of the stream's last
    accepted (or resynchronising) frame, None before the first: what jfw_e2e_check says under
    SAFETY_FIRST. A frame is kept when the verdict is in E2E_ACCEPTED."""
    if counter > E2E_COUNTER_MAX:
        return WRONG_SEQUENCE
    if last is None:
        return INITIAL
    delta = (counter - last) % (E2E_COUNTER_MAX + 1)
    if delta == 0:
        return REPEATED
    return OK if delta == 1 else OK_SOME_LOST if delta <= max_delta else WRONG_SEQUENCE


def next_reference(counter: int, last: int | None, verdict: str) -> int | None:
    """The stream's reference after a CRC-valid frame with `verdict`: its counter when it was
    accepted or jumped out of sequence (the receiver resynchronises on it), else unchanged (a
    repeated frame or the invalid counter 15 moves nothing)."""
    if verdict in E2E_ACCEPTED or (verdict == WRONG_SEQUENCE and counter <= E2E_COUNTER_MAX):
        return counter
    return last
