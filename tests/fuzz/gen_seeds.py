"""Writes the seed corpus of the libFuzzer harnesses (firmware/fuzz/): tests/fuzz/params/ and
tests/fuzz/e2e_can/. The seeds are small and committed; rerun after a change of the wire or of
jfw_params_t:  .venv/bin/python tests/fuzz/gen_seeds.py"""
from __future__ import annotations

import struct
from pathlib import Path

from host.control.params import load_joint_params
from host.canbus import wire
from host.control.fw import C_PARAM_FIELDS, PARAM_FIELDS, limit_defaults
from host.canbus.dbc import Mode

HERE = Path(__file__).resolve().parent


def micro(v: float) -> int:
    return round(v * 1_000_000)


def params_seeds() -> dict[str, bytes]:
    p = load_joint_params()[0]
    lim = limit_defaults()
    vals = [micro(getattr(p, n)) for n in PARAM_FIELDS] + [micro(lim[n]) for n in C_PARAM_FIELDS[len(PARAM_FIELDS):]]
    raw = b"\x00" + struct.pack(f"<{len(vals)}q", *vals)
    deg = load_joint_params(gain_unit="deg")[0]
    vals_deg = list(vals)
    vals_deg[2], vals_deg[3] = micro(deg.kp_nm_per_rad), micro(deg.kd_nms_per_rad)
    raw_deg = b"\x00" + struct.pack(f"<{len(vals)}q", *vals_deg)
    rec = lambda idx, op, v: struct.pack("<bBq", idx, op, v)
    # structured: Table II, then writes (op 0 = as is, odd = folded into the range, 3/7 = min/max)
    writes = (b"\x01" + rec(14, 0, 250000) + rec(2, 1, 123456789) + rec(20, 7, 0) + rec(17, 3, 0)
              + rec(21, 1, 5_000_000) + rec(24, 0, 1_000_000) + rec(27, 0, 0) + bytes(range(64)))
    edges = b"\x01" + b"".join(rec(i, 7 if i % 2 else 3, 0) for i in range(16))
    bad = b"\x01" + rec(22, 0, 2_000_000) + rec(23, 0, 1_000_000) + rec(-5, 0, 1) + rec(28, 0, 1) + rec(27, 0, 2_000_000)
    return {"table2_raw": raw, "table2_deg_raw": raw_deg, "writes": writes, "edges": edges, "bad": bad}


def raw_frame(name: str, node: int | None, **raw) -> wire.Frame:
    """A frame packed from the DBC with raw values (CRC computed): for the messages whose typed
    dataclass in host/ does not carry every DBC signal yet (HEARTBEAT, EMCY of issue 9)."""
    t = next(m for m in wire.MESSAGE_TYPES if m.DBC_NAME == name)
    cid = wire.can_id(t, node)
    data = wire.pack_raw(name, [raw.get(s, 0) for s in wire.layout(name).signals], cid)
    return wire.Frame(cid, data, True, True)


def frame_record(f: wire.Frame) -> bytes:
    return bytes((f.can_id & 0xFF, f.can_id >> 8, len(f.data))) + f.data


def e2e_seeds() -> dict[str, bytes]:
    stream = []
    for k in range(18):                          # wraps 14 -> 0
        c = k % 15
        stream += [wire.encode(wire.Sync(cycle_index=k, e2e_counter=c)),
                   wire.encode(wire.Encoder(enc_count=-3000 + 7 * k, cycle_index_lo=k, e2e_counter=c), 1),
                   wire.encode(wire.Setpoint(pos_ref_rad=0.01 * k, vel_ref_rad_s=0.5, tau_ff_nm=3.0,
                                             mode=Mode.PD_VS, cycle_index_lo=k, e2e_counter=c), 1)]
    lockstep = b"\x02" + b"".join(frame_record(f) for f in stream)
    lossy = b"\x02" + b"".join(frame_record(f) for i, f in enumerate(stream) if i % 7 != 3)
    corrupt = bytearray(lockstep)
    corrupt[40] ^= 0x10
    other = [wire.encode(wire.Torque(tau_cmd_nm=1.0, tau_obs_nm=2.0, torsion_est_deg=0.01, cycle_index_lo=3,
                                     e2e_counter=4), 2),
             wire.encode(wire.Nmt(nmt_command=wire.NmtCommand.START)),
             raw_frame("HEARTBEAT", 2, e2e_counter=3, hb_state=int(wire.DriverState.OPERATIONAL),
                       hb_cycle_index=9, hb_param_crc32=0xDEADBEEF),
             raw_frame("EMCY", 2, e2e_counter=1, emcy_error_code=311, emcy_state=int(wire.DriverState.FAULT)),
             wire.encode(wire.ParamRequest(param_op=wire.ParamOp.WRITE, param_index=21, param_seq=1,
                                           param_value_micro=20_000_000), 2),
             wire.encode(wire.ParamResponse(param_op=wire.ParamOp.READ, param_status=wire.ParamStatus.OK,
                                            param_index=3, param_seq=2, param_value_micro=-5), 2),
             raw_frame("TELEMETRY", 2, omega_est_rad_s=1 << 22, step_time_max_us=12, rx_reject_count=1,
                       cycle_index_lo=7, late_max_us=250)]
    mixed = b"\x00" + b"".join(frame_record(f) for f in other)
    short = b"\x05" + bytes((0x01, 0x02, 1, 0xAA, 0x81, 0x01, 0)) + bytes((0x80, 0, 8)) + bytes(8)
    return {"lockstep": lockstep, "lossy": lossy, "corrupt": bytes(corrupt), "other_messages": mixed,
            "short": short}


def main() -> None:
    for name, seeds in (("params", params_seeds()), ("e2e_can", e2e_seeds())):
        d = HERE / name
        d.mkdir(exist_ok=True)
        for f in d.iterdir():
            f.unlink()
        for k, v in seeds.items():
            (d / k).write_bytes(v)
        print(f"{d}: {len(seeds)} seeds, {sum(len(v) for v in seeds.values())} bytes")


if __name__ == "__main__":
    main()
