"""Inside a bus: the drive tool's figures (issue 21) against joint_fw processes, UR5's six drives on the
robot's bus (layout 2, the plant I/O link beside it), each command run as a user runs it, in its own
process (`python -m host drive ...`):

- `drive scan`: its answer time (the command's own figure) and the process's wall time;
- `drive params 1 dump FILE` then `load FILE`: their times, and the block's CRC before and after;
- `drive record` during a lockstep HIL run: its frames against those of the rig's own C logger in
  the same run, frame for frame (kernel timestamp, id, data) inside the rig log's window;
- `drive monitor` attached to a lockstep HIL run: the run's cycles/s with it against without it,
  one after the other on the same bus, in the order A B B A (the machine's load drifts);
- `flexjoint sim` with its joint_fw drives, and the tool against it from other processes;
- the native gateway (`python -m host.drive.bridge`, the C can_udp_gateway) between the bus and a
  udp_multicast group looped on this machine: what goes up and down, frame for frame.

    python -m host.hil.bus --io-iface vcan1 -- python -m host.drive.bus_bench out/bench/drive.json [--cycles N]
"""
from __future__ import annotations

import argparse
import json
import os
import re
import signal
import socket
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import can

from host.canbus import canlog, wire
from host.canbus.wire import DriverState
from host.drive.api import STATUS_TYPES, DriveNetwork, receive_filters
from host.drive.bridge import REQUEST_TYPES
from host.drive.cli import open_bus
from host.hil.procs import ProcessGroup
from host.hil.rig import run_inside, start_drivers
from host.hil.session import nodes_for
from host.loop.runs import load_setup
from host.paths import REPO

ROBOT = "ur5"
CONFIG = "II.FF+PD+VS"
# a Python process's start inside UML (the imports) takes ~3 s of the one virtual CPU: the monitor
# is attached once it runs, as a user's would be, not while it is still starting
MONITOR_WARMUP_S = 8.0


def _flexjoint(*argv: str, timeout_s: float = 60.0, check: bool = True) -> tuple[subprocess.CompletedProcess, float]:
    t0 = time.perf_counter()
    r = subprocess.run([sys.executable, "-m", "host", *argv], cwd=REPO, capture_output=True, text=True,
                       timeout=timeout_s, env={**os.environ, "PYTHONPATH": str(REPO)})
    if check and r.returncode != 0:
        raise RuntimeError(f"flexjoint {' '.join(argv)}: exit {r.returncode}: {r.stderr.strip()[-500:]}")
    return r, time.perf_counter() - t0


def _start(*argv: str, out=subprocess.PIPE) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "host", *argv], cwd=REPO, stdout=out, stderr=subprocess.PIPE,
                            text=True, env={**os.environ, "PYTHONPATH": str(REPO)})


def _stop(p: subprocess.Popen, timeout_s: float = 120.0) -> str:
    p.send_signal(signal.SIGINT)
    try:
        out, err = p.communicate(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        # what it was doing (faulthandler at SIGUSR1: every thread's stack on its stderr), then killed
        p.send_signal(signal.SIGUSR1)
        time.sleep(1.0)
        p.kill()
        out, err = p.communicate()
        raise RuntimeError(f"{' '.join(p.args[2:])}: still running {timeout_s:.0f} s after SIGINT; its threads:\n"
                           f"{err.strip()[-4000:]}") from None
    if p.returncode not in (0, 130):          # 130: stopped by the SIGINT while still starting
        raise RuntimeError(f"{' '.join(p.args[2:])}: exit {p.returncode}: {err.strip()[-500:]}")
    return out or ""


def tool_on_idle_drives(iface: str, io_iface: str, folder: Path) -> dict:
    """scan, dump and load against the robot's drives, booted and idle."""
    setup = load_setup(robot=ROBOT)
    nodes = nodes_for(len(setup.joints))
    with ProcessGroup() as pg:
        start_drivers(pg, iface, folder, setup.joints, "lockstep", nodes=nodes, grouped=True, io_iface=io_iface,
                      keys=None)
        with DriveNetwork(open_bus("socketcan", iface), own_bus=True) as net:
            for n in nodes:
                net.drive(n, timeout_s=20.0).wait_state(DriverState.PRE_OPERATIONAL, timeout_s=20.0)
        r, scan_wall = _flexjoint("drive", "scan", "--interface", "socketcan", "--channel", iface)
        found = [ln for ln in r.stdout.splitlines() if ln.startswith("node")]
        scan_s = float(re.search(r"drive\(s\) in ([0-9.]+) s", r.stdout).group(1))
        dump = folder / "node1.toml"
        r_dump, dump_wall = _flexjoint("drive", "params", "1", "dump", str(dump), "--interface", "socketcan",
                                       "--channel", iface)
        crc_before = re.search(r"CRC-32 (0x[0-9A-F]{8})", r_dump.stdout).group(1)
        r_load, load_wall = _flexjoint("drive", "params", "1", "load", str(dump), "--interface", "socketcan",
                                       "--channel", iface)
        crc_after = re.search(r"block CRC-32 (0x[0-9A-F]{8})", r_load.stdout).group(1)
    return {"drives_found": len(found), "scan_answer_s": scan_s, "scan_process_wall_s": round(scan_wall, 3),
            "scan_lines": found, "dump_wall_s": round(dump_wall, 3), "load_wall_s": round(load_wall, 3),
            "parameters": len(dump.read_text().strip().splitlines()) - 3,
            "crc_before": crc_before, "crc_after_load": crc_after, "crc_equal": crc_before == crc_after}


def _hil(iface: str, io_iface: str, folder: Path, cycles: int) -> dict:
    return run_inside([CONFIG], iface, folder, compare=False, grouped=True, robot=ROBOT, io_iface=io_iface,
                      cycles=cycles, progress=lambda s: None)


def record_against_rig_logger(iface: str, io_iface: str, folder: Path, cycles: int) -> dict:
    rec = folder / "record.log"
    p = _start("drive", "record", str(rec), "--interface", "socketcan", "--channel", iface)
    time.sleep(2.0)                             # the tool's start (imports, the logger's socket)
    m = _hil(iface, io_iface, folder / "rig", cycles)
    time.sleep(0.5)
    _stop(p)
    rig = canlog.read_log(folder / "rig" / "can.log")
    mine = canlog.read_log(rec)
    t0, t1 = rig[0][0], rig[-1][0]
    window = [f for f in mine if t0 <= f[0] <= t1]
    return {"hil_cycles": cycles, "hil_cycles_per_s": m["cycles_per_s"], "rig_logger_frames": len(rig),
            "recorded_frames_in_window": len(window), "recorded_frames_total": len(mine),
            "equal": [(f[0], f[1], f[2]) for f in window] == [(f[0], f[1], f[2]) for f in rig]}


def monitor_ratio(iface: str, io_iface: str, folder: Path, cycles: int) -> dict:
    rates = {"without": [], "with": []}
    for i, kind in enumerate(("without", "with", "with", "without")):
        p = _start("drive", "monitor", "--interface", "socketcan", "--channel", iface,
                   out=subprocess.DEVNULL) if kind == "with" else None
        if p is not None:
            time.sleep(MONITOR_WARMUP_S)
        try:
            rates[kind].append(_hil(iface, io_iface, folder / f"m{i}", cycles)["cycles_per_s"])
        finally:
            if p is not None:
                _stop(p)
    ratio = statistics.mean(rates["with"]) / statistics.mean(rates["without"])
    return {"hil_cycles": cycles, "order": "without, with, with, without", "cycles_per_s": rates,
            "ratio_with_to_without": ratio, "target": 0.9}


def sim_with_joint_fw(iface: str, io_iface: str, robot: str = "paper2link") -> dict:
    """`flexjoint sim` on the bus (its joint_fw drives, their boards on the I/O link), and the tool
    against it from other processes: scan, start every drive, monitor, stop, the sim's own count."""
    sim = _start("sim", "--robot", robot, "--interface", "socketcan", "--channel", iface, "--io-iface", io_iface,
                 "--seconds", "300", "--quiet")     # stopped below (SIGINT), once the tool is done
    try:
        # the sim starts in seconds, or in minutes inside UML on a cold numba cache (its plant's
        # kernels compile): the drives are looked for until it is up
        deadline = time.monotonic() + 240.0
        found: list[str] = []
        while time.monotonic() < deadline:
            r, _ = _flexjoint("drive", "scan", "--interface", "socketcan", "--channel", iface, check=False)
            found = [ln for ln in r.stdout.splitlines() if ln.startswith("node")]
            if len(found) >= 2:
                break
            time.sleep(1.0)
        started = []
        for line in found:
            node = line.split()[1]
            r, _ = _flexjoint("drive", "nmt", node, "start", "--interface", "socketcan", "--channel", iface)
            started.append(r.stdout.strip())
        time.sleep(2.0)
        r, _ = _flexjoint("drive", "monitor", "--seconds", "3", "--interface", "socketcan", "--channel", iface)
        monitor = [ln for ln in r.stdout.splitlines() if ln.strip().startswith("node")]
        rates = [float(re.search(r"([0-9.]+) cycles/s", ln).group(1)) for ln in monitor if "cycles/s" in ln
                 and re.search(r"([0-9.]+) cycles/s", ln)]
        stopped = []
        for line in found:
            r, _ = _flexjoint("drive", "nmt", line.split()[1], "stop", "--interface", "socketcan", "--channel", iface)
            stopped.append(r.stdout.strip())
    finally:
        out = _stop(sim)
    last = [ln for ln in out.splitlines() if ln.startswith("stopped after")]
    return {"robot": robot, "scan": found, "started": started, "monitor": monitor, "cycles_per_s": rates,
            "stopped": stopped, "sim_first_line": out.splitlines()[0] if out else "", "sim_last_line": last[-1] if last else ""}


PARTS = ("idle", "record", "monitor", "sim", "gateway")
GATEWAY_GROUP = "239.78.0.1"


def _frame(msg, node=None, brs: bool | None = None) -> can.Message:
    f = wire.encode(msg, node)
    return can.Message(arbitration_id=f.can_id, data=f.data, is_fd=f.is_fd, is_extended_id=False,
                       bitrate_switch=f.brs if brs is None else brs)


def _as_seen(m: can.Message) -> list:
    return [hex(m.arbitration_id), m.data.hex(), m.is_fd, m.bitrate_switch]


def gateway_both_ways(iface: str) -> dict:
    """The native gateway between `iface` and a group on this machine's loopback (--loop): every
    status frame sent on the bus arrives in the group with its id, data, FD and BRS flags; a tool's
    NMT and PARAM_REQUEST arrive on the bus; the master's CYCLE goes neither way; a packet that is
    not a frame is counted, not forwarded."""
    for cmd in (["ip", "link", "set", "lo", "multicast", "on"], ["ip", "route", "replace", f"{GATEWAY_GROUP}/32", "dev", "lo"]):
        subprocess.run(cmd, check=True, capture_output=True)
    group = f"{GATEWAY_GROUP}:{47000 + os.getpid() % 1000}"
    gw = subprocess.Popen([sys.executable, "-m", "host.drive.bridge", "--robot-side", f"socketcan:{iface}",
                           "--tool-side", f"udp_multicast:{group}", "--loop", "--period-ms", "5"],
                          cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                          env={**os.environ, "PYTHONPATH": str(REPO)})
    first = gw.stdout.readline().strip()
    robot = open_bus("socketcan", iface)
    tool = open_bus("udp_multicast", group)
    try:
        tool.set_filters(receive_filters(STATUS_TYPES))      # the tool's own requests loop back to it too
        robot.set_filters(receive_filters(REQUEST_TYPES + (wire.Cycle,)))
        time.sleep(0.5)
        up = [_frame(wire.Heartbeat(DriverState.OPERATIONAL, 0, 0x1234ABCD, 7, 0, hb_uptime_s=3), 2),
              _frame(wire.Trace(enc_count=-5, tau_cmd_nm=0.5, cycle_index_lo=7), 2),
              _frame(wire.Trace(enc_count=9, tau_cmd_nm=-1.5, cycle_index_lo=8), 6, brs=False),
              can.Message(arbitration_id=wire.can_id(wire.Trace, 3), data=bytes(range(64)), is_fd=True,
                          is_extended_id=False, bitrate_switch=True)]
        for m in up:
            robot.send(m)
        robot.send(_frame(wire.Cycle(cycle_index=7, sp_valid=1, enc_valid=0), 1))      # the master's: stays
        got_up = _drain(tool, 1.0)
        down = [_frame(wire.Nmt(wire.NmtCommand.START, 2)), _frame(wire.ParamRequest(wire.ParamOp.READ, 2, 0, 9), 2)]
        for m in down:
            tool.send(m)
        tool.send(_frame(wire.Cycle(cycle_index=8, sp_valid=1, enc_valid=0), 1))       # not a tool's to send
        addr, port = group.rsplit(":", 1)
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as raw:
            raw.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_LOOP, 1)
            raw.sendto(b"\x81\xa4data\xc4\xffnot a frame", (addr, int(port)))
        got_down = _drain(robot, 1.0)
    finally:
        robot.shutdown()
        tool.shutdown()
        gw.terminate()
        out, err = gw.communicate(timeout=30)
    return {"first_line": first, "last_line": out.strip().splitlines()[-1] if out.strip() else "", "stderr": err,
            "returncode": gw.returncode, "sent_up": [_as_seen(m) for m in up], "got_up": [_as_seen(m) for m in got_up],
            "sent_down": [_as_seen(m) for m in down], "got_down": [_as_seen(m) for m in got_down]}


def _drain(b: can.BusABC, wait_s: float) -> list[can.Message]:
    got, deadline = [], time.monotonic() + wait_s
    while time.monotonic() < deadline:
        m = b.recv(timeout=0.05)
        if m is not None:
            got.append(m)
    return got


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m host.drive.bus_bench")
    ap.add_argument("out", help="the JSON to write")
    ap.add_argument("--cycles", type=int, default=2000, help="periods of each HIL run (default: %(default)s)")
    ap.add_argument("--only", choices=PARTS, nargs="*", default=None, help="only these parts (default: all)")
    args = ap.parse_args(argv)
    parts = set(args.only or PARTS)
    iface = os.environ.get("FLEXJOINT_IFACE", "vcan0")
    io_iface = os.environ.get("FLEXJOINT_IO_IFACE", "vcan1")
    with tempfile.TemporaryDirectory(prefix="flexjoint-drive-bench-") as tmp:
        folder = Path(tmp)
        (folder / "idle").mkdir()
        res: dict = {"robot": ROBOT, "iface": iface, "io_iface": io_iface}
        if "idle" in parts:
            res["idle"] = tool_on_idle_drives(iface, io_iface, folder / "idle")
        if "record" in parts:
            res["record"] = record_against_rig_logger(iface, io_iface, folder, args.cycles)
        if "monitor" in parts:
            res["monitor"] = monitor_ratio(iface, io_iface, folder, args.cycles)
        if "sim" in parts:
            res["sim"] = sim_with_joint_fw(iface, io_iface)
        if "gateway" in parts:
            res["gateway"] = gateway_both_ways(iface)
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(res, indent=1))
    print(json.dumps(res, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
