"""The bus's own round-trip rate, C to C, python-can to C and Python's raw socket to C: the yardstick
the HIL's cycle rate is measured against (out/bench/hil.json). Run on a bus:

    python -m host.hil.bus -- python -m host.hil.ping [--json FILE]    (or: python -m host.hil.bus --pingpong)
"""
from __future__ import annotations

import argparse
import json
import os
import socket
import struct
import subprocess
import sys
import time
from pathlib import Path
from typing import Sequence

import can

from host.hil.bus import BusUnavailable, iface_exists, kill_group
from host.paths import PINGPONG

PINGPONG_BIN = PINGPONG
PING_ID, PONG_ID = 0x7E0, 0x7E8      # as in firmware/port/linux/can_pingpong.c


def _ping_loop(send_seq, recv_seq, duration_s: float, fd: bool) -> dict[str, float]:
    """Round trips for duration_s: send_seq(seq) sends a ping, recv_seq() returns the sequence
    number of the next echo (older echoes are counted as stale and skipped)."""
    n = stale = seq = 0
    max_rtt = 0.0
    t0 = time.perf_counter()
    t_end = t0 + duration_s
    while True:
        ts = time.perf_counter()
        if ts >= t_end:
            break
        seq += 1
        send_seq(seq)
        while recv_seq() != seq:
            stale += 1
        max_rtt = max(max_rtt, time.perf_counter() - ts)
        n += 1
    elapsed = time.perf_counter() - t0
    return {"round_trips": n, "elapsed_s": elapsed, "round_trips_per_s": n / elapsed,
            "max_rtt_us": max_rtt * 1e6, "stale": stale, "fd": fd}


def python_ping(iface: str, duration_s: float = 2.0, fd: bool = False) -> dict[str, float]:
    """Round trips per second of python-can's socketcan Bus (send, then recv of the echo) against a
    running `can_pingpong --mode echo`; the plant node's view of the bus."""

    payload_len = 16 if fd else 8
    with can.Bus(interface="socketcan", channel=iface, fd=fd,
                 can_filters=[{"can_id": PONG_ID, "can_mask": 0x7FF, "extended": False}]) as bus:
        def send_seq(seq: int) -> None:
            data = seq.to_bytes(4, "little") + bytes(payload_len - 4)
            bus.send(can.Message(arbitration_id=PING_ID, data=data, is_extended_id=False,
                                 is_fd=fd, bitrate_switch=fd))

        def recv_seq() -> int:
            msg = bus.recv(1.0)
            if msg is None:
                raise TimeoutError(f"no echo on {iface} within 1 s: is can_pingpong --mode echo running?")
            return int.from_bytes(msg.data[:4], "little")

        return _ping_loop(send_seq, recv_seq, duration_s, fd)


def python_raw_ping(iface: str, duration_s: float = 2.0, fd: bool = False) -> dict[str, float]:
    """As python_ping, with Python's own AF_CAN raw socket (no python-can): the fast path of
    host.hil.master (RawCanBus)."""

    frame = struct.Struct("=IBBBB64s" if fd else "=IBBBB8s")
    s = socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW)
    try:
        if fd:
            s.setsockopt(socket.SOL_CAN_RAW, socket.CAN_RAW_FD_FRAMES, 1)
        s.setsockopt(socket.SOL_CAN_RAW, socket.CAN_RAW_FILTER,
                     struct.pack("=II", PONG_ID, 0x7FF | 0x80000000 | 0x40000000))
        s.bind((iface,))
        s.settimeout(1.0)

        def send_seq(seq: int) -> None:
            s.send(frame.pack(PING_ID, 16 if fd else 8, 1 if fd else 0, 0, 0, seq.to_bytes(4, "little")))

        def recv_seq() -> int:
            try:
                raw = s.recv(72)
            except TimeoutError as e:
                raise TimeoutError(f"no echo on {iface} within 1 s") from e
            return int.from_bytes(raw[8:12], "little")

        return _ping_loop(send_seq, recv_seq, duration_s, fd)
    finally:
        s.close()


def pingpong_rates(iface: str | None = None, duration_s: float = 2.0, fd: bool = True,
                   binary: Path = PINGPONG_BIN) -> dict[str, object]:
    """On a bus that exists now (e.g. inside `run_on_bus`): the round-trip rates C to C, python-can
    to C and Python raw socket to C, each against a fresh C echo. A dict for out/bench/hil.json."""
    iface = iface or os.environ.get("FLEXJOINT_IFACE", "vcan0")
    if not iface_exists(iface):
        raise BusUnavailable(f"{iface} does not exist here; run through run_on_bus / python -m host.hil.bus")
    if not Path(binary).exists():
        raise FileNotFoundError(f"{binary} missing: make -C firmware/port/linux")
    fd_arg = ["--fd"] if fd else []
    result: dict[str, object] = {"iface": iface, "transport": os.environ.get("FLEXJOINT_BUS", "existing"),
                                 "frame": "CAN FD 16 bytes, BRS" if fd else "classic 8 bytes"}

    def with_echo(fn):
        echo = subprocess.Popen([str(binary), "--mode", "echo", "--iface", iface, *fd_arg],
                                stdin=subprocess.DEVNULL, start_new_session=True)
        try:
            time.sleep(0.2)          # the echo binds its socket before the first ping
            if echo.poll() is not None:
                raise RuntimeError(f"can_pingpong echo exited with {echo.returncode}")
            return fn()
        finally:
            kill_group(echo)

    def c_ping():
        r = subprocess.run([str(binary), "--mode", "ping", "--iface", iface, "--duration-s",
                            str(duration_s), "--json", *fd_arg], capture_output=True, text=True,
                           timeout=duration_s + 30)
        if r.returncode != 0:
            raise RuntimeError(f"can_pingpong ping failed ({r.returncode}): {r.stderr.strip()}")
        return json.loads(r.stdout)

    result["c_to_c"] = with_echo(c_ping)
    result["python_can_to_c"] = with_echo(lambda: python_ping(iface, duration_s, fd))
    result["python_raw_to_c"] = with_echo(lambda: python_raw_ping(iface, duration_s, fd))
    for k in ("c_to_c", "python_can_to_c", "python_raw_to_c"):
        result[f"{k}_round_trips_per_s"] = result[k]["round_trips_per_s"]
    return result


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m host.hil.ping", description=__doc__.split("\n\n")[0])
    ap.add_argument("--iface", default=os.environ.get("FLEXJOINT_IFACE", "vcan0"))
    ap.add_argument("--duration-s", type=float, default=2.0, help="per pair (default: %(default)s)")
    ap.add_argument("--classic", action="store_true", help="classic 8-byte frames (default CAN FD 16 bytes)")
    ap.add_argument("--json", default="-", help="output file (default: stdout)")
    ns = ap.parse_args(argv)
    try:
        res = pingpong_rates(ns.iface, ns.duration_s, fd=not ns.classic)
    except (BusUnavailable, FileNotFoundError, RuntimeError) as e:
        print(f"host.hil.ping: {e}", file=sys.stderr)
        return 1
    text = json.dumps(res, indent=2)
    if ns.json == "-":
        print(text)
    else:
        Path(ns.json).write_text(text + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
