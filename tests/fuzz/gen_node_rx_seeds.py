"""Writes the seed corpus of the node-layer harness (firmware/fuzz/fuzz_node_rx.c):
tests/fuzz/node_rx/. Frames are packed from the DBC by host.canbus.wire (CRC and counters right), so the
fuzzer starts in the accepted paths: a lockstep run, a paced run, the parameter server and the NMT
commands. Rerun after a change of the wire:  .venv/bin/python tests/fuzz/gen_node_rx_seeds.py"""
from __future__ import annotations

import struct
from pathlib import Path

from host.canbus import wire
from tests.node_harness import with_raw

OUT = Path(__file__).resolve().parent / "node_rx"
NODE = 5                      # the harness's node id


def frame(name: str, node: int | None, length: int | None = None, fd_flags: int = 0,
          unchecked: dict | None = None, **raw) -> bytes:
    """A frame record: the DBC's frame type (CAN FD or classic), `length` cuts or pads the data;
    fd_flags bit 1 makes a STORE the frame asks for fail (the harness's STORAGE_ERROR)."""
    t = next(m for m in wire.MESSAGE_TYPES if m.DBC_NAME == name)
    cid = wire.can_id(t, node)
    data = wire.pack_raw(name, [raw.get(s, 0) for s in wire.layout(name).signals], cid)
    for sig, v in (unchecked or {}).items():        # a value outside the DBC range (unknown op)
        data = with_raw(name, data, sig, v)
    if length is not None:
        data = (data + bytes(64))[:length]
    fd = int(wire.database().get_message_by_name(name).is_fd)
    return bytes((0, cid & 0xFF, cid >> 8, len(data), fd | fd_flags)) + data


def wait(op: int, dt_us: int) -> bytes:
    return bytes((op,)) + struct.pack("<H", dt_us)


def cyclic(k: int, ctr: int) -> bytes:
    return (frame("ENCODER", NODE, e2e_counter=ctr, enc_count=(k * 3) % 50, cycle_index_lo=k)
            + frame("SETPOINT", NODE, e2e_counter=ctr, pos_ref_rad=k * 1000, vel_ref_rad_s=0,
                    tau_ff_nm=65536, mode=k % 3, cycle_index_lo=k))


def seeds() -> dict[str, bytes]:
    lock = bytes((2,)) + b"".join(cyclic(k, k % 15) + frame("SYNC", None, e2e_counter=k % 15, cycle_index=k)
                                  + wait(1, 1000) for k in range(40))
    paced = bytes((3,)) + b"".join(cyclic(k, k % 15) + wait(2, 1000) for k in range(40)) + wait(6, 3000)
    params = bytes((0,)) + b"".join(frame("PARAM_REQUEST", NODE, param_op=op, param_index=i, param_seq=i,
                                          param_value_micro=v)
                                    for op, i, v in ((1, 19, 0), (2, 19, 300_000_000), (2, 4, 32767_000_000),
                                                     (1, 200, 0), (2, 21, 1_000_000)))
    nmt = bytes((0,)) + b"".join(frame("NMT", None, nmt_command=c, nmt_node=n)
                                 for c, n in ((1, 5), (2, 0), (128, 5), (1, 0), (130, 5), (129, 5))) \
        + bytes((3,)) + bytes((7,)) + wait(1, 60000) + wait(1, 60000)
    # issue 9: STORE (answered OK, then STORAGE_ERROR), RESTORE_DEFAULTS, a short and an unknown-op
    # request (BAD_REQUEST), then a write of e2e_policy and START
    lifecycle = bytes((0,)) + b"".join((
        frame("PARAM_REQUEST", NODE, param_op=3, param_seq=1),
        frame("PARAM_REQUEST", NODE, fd_flags=2, param_op=3, param_seq=2),
        frame("PARAM_REQUEST", NODE, param_op=4, param_seq=3),
        frame("PARAM_REQUEST", NODE, length=5, param_op=1, param_index=19, param_seq=4),
        frame("PARAM_REQUEST", NODE, param_op=1, param_index=19, param_seq=5, unchecked={"param_op": 9}),
        frame("PARAM_REQUEST", NODE, param_op=2, param_index=27, param_seq=6, param_value_micro=0),
        frame("NMT", None, nmt_command=1, nmt_node=5)))
    # lockstep with the SYNC out of sequence and a flood of CRC-invalid SYNCs beside the stream
    bad_sync = bytearray(frame("SYNC", None, e2e_counter=3, cycle_index=99))
    bad_sync[6] ^= 0x55
    seq = bytes((2,)) + b"".join(cyclic(k, k % 15) + frame("SYNC", None, e2e_counter=k % 15,
                                                           cycle_index=k if k != 7 else 70)
                                 + bytes(bad_sync) + wait(1, 1000) for k in range(20))
    # the lifecycle and a RESET_NODE with the port's storage in the configuration (byte 0 bit 3),
    # then the same with a storage that fails (bit 4): both served within jfw_node_rx
    reset = frame("NMT", None, nmt_command=129, nmt_node=5)
    storage = bytes((8,)) + lifecycle[1:] + reset
    storage_fails = bytes((8 | 16,)) + lifecycle[1:] + reset
    return {"lockstep": lock, "paced": paced, "params": params, "nmt": nmt, "lifecycle": lifecycle,
            "sync_sequence": seq, "storage": storage, "storage_fails": storage_fails}


def main() -> None:
    OUT.mkdir(exist_ok=True)
    for name, body in seeds().items():
        (OUT / name).write_bytes(body)
    print(f"{len(seeds())} seeds in {OUT}")


if __name__ == "__main__":
    main()
