"""A gateway between two python-can buses, as a CAN adapter joins a PC to a robot's bus: the drives'
status frames (STATUS_TYPES: HEARTBEAT, EMCY, PARAM_RESPONSE, TELEMETRY, TRACE) from the robot's
side to the tool's, a tool's requests (NMT, PARAM_REQUEST) back; never the cyclic stream, which a
tool watching the robot does not need and which would cost the robot's CPU twice per frame.

Where the robot's bus is inside User Mode Linux (this machine), the gateway runs there on vcan0 and
the tool's side is python-can's udp_multicast over UML's link to the host (host.hil.bus.HostNet
with the group's route), so `flexjoint dashboard` or `flexjoint drive` run on the host's CPU, not
on the one the robot's processes share:

    python -m host.drive.bridge --robot-side socketcan:vcan0 --tool-side udp_multicast:239.77.0.1:47000

Between socketcan and an IPv4 udp_multicast group the gateway is the port's C program
(firmware/build/linux/can_udp_gateway, `--engine native`, the default there), run with this module's
filters, which come from the DBC: the Python gateway's threads cost a lockstep HIL inside UML about
a tenth of its rate, the C one's batches nothing measurable (README, "Does it disturb the robot?").
`--engine python` runs this module's Bridge between any two python-can buses (and `auto` does where
the C program is not built). The engines differ in two ways: the native one carries standard data
frames only (the DBC has nothing else) and does not loop the group back to this host's own sockets
unless `--loop`; python-can's udp_multicast always loops.
"""
from __future__ import annotations

import argparse
import ipaddress
import os
import signal
import sys
import threading
from typing import Iterable

import can

from host.canbus import wire
from host.drive.api import STATUS_TYPES, receive_filters
from host.drive.cli import open_bus
from host.paths import CAN_UDP_GATEWAY

REQUEST_TYPES: tuple[type, ...] = (wire.Nmt, wire.ParamRequest)
NATIVE = CAN_UDP_GATEWAY


def native_argv(iface: str, group: str, up: Iterable[type] = STATUS_TYPES, down: Iterable[type] = REQUEST_TYPES,
                loop: bool = False, period_ms: int = 20) -> list[str]:
    """The C gateway's command line between socketcan `iface` and udp_multicast `group`
    ("ADDR:PORT"), with the filters of `up` and `down` (the same python-can filters the Bridge sets).
    `loop`: the group's packets reach this host's own sockets too. `period_ms`: what queued is
    moved every period_ms (0: at every frame)."""
    argv = [str(NATIVE), "--iface", iface, "--group", group, "--period-ms", str(period_ms)]
    for way, types in (("--up", up), ("--down", down)):
        for f in receive_filters(types):
            argv += [way, f"{f['can_id']:#x}/{f['can_mask']:#x}"]
    return argv + (["--loop"] if loop else [])


def native_possible(robot_side: str, tool_side: str) -> str | None:
    """None when the C gateway serves these two sides, else why not."""
    r_if, _, _ = robot_side.partition(":")
    t_if, _, group = tool_side.partition(":")
    if r_if != "socketcan" or t_if != "udp_multicast":
        return "the native gateway joins socketcan (robot side) to udp_multicast (tool side)"
    addr = group.rpartition(":")[0]
    try:
        if not isinstance(ipaddress.ip_address(addr), ipaddress.IPv4Address):
            return f"the native gateway takes an IPv4 group, not {addr}"
    except ValueError:
        return f"the native gateway needs the group as ADDR:PORT, not {group!r}"
    return None


class Bridge:
    """Frames of `up` types from `robot` to `tool`, of `down` types from `tool` to `robot`, each in its
    own thread, until close(). `forwarded` counts per direction; a frame a bus refused is counted
    in `lost` (the other side is gone or full), never raised."""

    def __init__(self, robot: can.BusABC, tool: can.BusABC, up: Iterable[type] = STATUS_TYPES,
                 down: Iterable[type] = REQUEST_TYPES) -> None:
        self.robot, self.tool = robot, tool
        robot.set_filters(receive_filters(up))
        tool.set_filters(receive_filters(down))
        self.forwarded = {"up": 0, "down": 0}
        self.lost = {"up": 0, "down": 0}
        self.error: str | None = None
        self._stop = threading.Event()
        self._threads = [threading.Thread(target=self._pump, args=(robot, tool, "up"), daemon=True),
                         threading.Thread(target=self._pump, args=(tool, robot, "down"), daemon=True)]
        for t in self._threads:
            t.start()

    def _pump(self, src: can.BusABC, dst: can.BusABC, way: str) -> None:
        while not self._stop.is_set():
            try:
                m = src.recv(timeout=0.1)
            except (can.CanError, OSError) as e:     # the side is gone: the bridge stops, saying why
                self.error = f"{way}: receiving failed: {e}"
                self._stop.set()
                return
            if m is None or m.is_error_frame:
                continue
            try:
                dst.send(m, timeout=0.1)
                self.forwarded[way] += 1
            except can.CanError:
                self.lost[way] += 1          # the far side full or gone: as a frame lost on a bus

    def close(self) -> None:
        self._stop.set()
        for t in self._threads:
            t.join(timeout=1.0)
        self.robot.shutdown()
        self.tool.shutdown()


def _bus(spec: str) -> can.BusABC:
    interface, _, channel = spec.partition(":")
    if not channel:
        raise SystemExit(f"error: {spec!r}: INTERFACE:CHANNEL, e.g. socketcan:vcan0 or udp_multicast:239.77.0.1:47000")
    return open_bus(interface, channel)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m host.drive.bridge", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--robot-side", required=True, metavar="INTERFACE:CHANNEL")
    ap.add_argument("--tool-side", required=True, metavar="INTERFACE:CHANNEL")
    ap.add_argument("--engine", choices=("auto", "native", "python"), default="auto",
                    help="native: the C gateway (socketcan to an IPv4 udp_multicast group); python: "
                         "this module's threads, any two buses; auto (default): native where it serves")
    ap.add_argument("--loop", action="store_true",
                    help="native: the group's packets also reach this host's own sockets (a tool on "
                         "the same host); python's udp_multicast always loops")
    ap.add_argument("--period-ms", type=int, default=20,
                    help="native: move what queued every N ms, 0..1000 (default 20; 0: woken by every frame, "
                         "which in a lockstep HIL on one CPU costs the run a context switch a frame)")
    ns = ap.parse_args(argv)
    why_not = native_possible(ns.robot_side, ns.tool_side)
    if ns.engine == "native" and why_not:
        raise SystemExit(f"error: --engine native: {why_not}")
    if ns.engine != "python" and why_not is None and not NATIVE.exists():
        if ns.engine == "native":
            raise SystemExit(f"error: {NATIVE} is missing: run `make` (or --engine python)")
        print(f"bridge: {NATIVE.name} is not built (`make` builds it): the Python gateway serves", file=sys.stderr)
        why_not = "not built"
    if ns.engine != "python" and why_not is None:
        args = native_argv(ns.robot_side.partition(":")[2], ns.tool_side.partition(":")[2], loop=ns.loop,
                           period_ms=ns.period_ms)
        sys.stdout.flush()
        os.execv(args[0], args)            # the gateway is the C program from here on: no Python left
    b = Bridge(_bus(ns.robot_side), _bus(ns.tool_side))
    done = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: done.set())
    print(f"bridge: {ns.robot_side} <-> {ns.tool_side}", flush=True)
    try:
        while not done.wait(0.5) and b.error is None:
            pass
    except KeyboardInterrupt:
        print("Ctrl-C: stopping the bridge")     # the way a bridge ends
    finally:
        b.close()
    print(f"bridge: forwarded {b.forwarded}, lost {b.lost}" + (f"; stopped: {b.error}" if b.error else ""),
          flush=True)
    return 1 if b.error else 0


if __name__ == "__main__":
    sys.exit(main())
