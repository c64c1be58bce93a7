"""`flexjoint sim`: the simulated robot on a bus, until Ctrl-C (host/drive/sim.py).

On a kernel with CAN (vcan0 and vcan1 exist, e.g. inside `python -m host.hil.bus --io-iface vcan1 --
...`): one joint_fw process per joint on vcan0, their boards' I/O link on vcan1, as `make hil`.
Without kernel CAN (this machine): the firmware's node layer in this process on python-can's
udp_multicast interface, which `flexjoint drive ... --interface udp_multicast` reaches from any
process of the machine."""
from __future__ import annotations

import argparse
import faulthandler
import os
import signal
import tempfile
import time
from pathlib import Path

from can.interfaces.udp_multicast import UdpMulticastBus

from host.drive.cli import open_bus
from host.drive.errors import BusOpenError
from host.drive.sim import TRAJECTORIES, SimRobot
from host.hil.bus import iface_exists
from host.paths import JOINT_FW
from sim_plant.robot import shipped_robots


def bus_of(args, default: tuple[str, str]) -> tuple[str, str]:
    """The (interface, channel) of `args` (--interface, --channel): `default`, or another
    interface's default channel (vcan0 for socketcan, python-can's group otherwise)."""
    interface, channel = default
    if args.interface and args.interface != interface:
        interface = args.interface
        channel = "vcan0" if interface == "socketcan" else UdpMulticastBus.DEFAULT_GROUP_IPv4
    return interface, args.channel or channel


def default_interface() -> tuple[str, str]:
    """socketcan vcan0 where the kernel has it, else python-can's udp_multicast."""
    if iface_exists("vcan0"):
        return "socketcan", "vcan0"
    return "udp_multicast", UdpMulticastBus.DEFAULT_GROUP_IPv4


def robot_for(args, interface: str, channel: str, folder: Path) -> SimRobot:
    """The simulated robot of `args` (robot, io_iface, trajectory, trace_period) on the bus."""
    if interface == "socketcan":
        if not iface_exists(channel):
            raise BusOpenError(f"cannot open socketcan channel {channel!r}: no such interface (`ip link show`); "
                               "without kernel CAN, `flexjoint sim` runs on udp_multicast (its default here)")
        if not iface_exists(args.io_iface):
            raise BusOpenError(f"the drives' plant I/O link {args.io_iface!r} does not exist: "
                               f"sudo ip link add dev {args.io_iface} type vcan && sudo ip link set up {args.io_iface}")
        if not JOINT_FW.exists():
            raise BusOpenError(f"{JOINT_FW} is missing: run `make` first")
        return SimRobot.joint_fw(args.robot, channel, args.io_iface, folder, trajectory=args.trajectory,
                                 trace_period_periods=args.trace_period)
    master_bus = open_bus(interface, channel)
    try:
        drives_bus = open_bus(interface, channel)
    except BaseException:
        master_bus.shutdown()
        raise
    try:
        return SimRobot.in_process(args.robot, drives_bus, master_bus, trajectory=args.trajectory,
                                   trace_period_periods=args.trace_period)
    except BaseException:        # a robot that does not load: its buses closed, the error said once
        drives_bus.shutdown()
        master_bus.shutdown()
        raise


def _stop_then_interrupt(robot: SimRobot):
    def on_sigint(signum, frame) -> None:
        if robot.stop_requested():
            raise KeyboardInterrupt
        robot.stop()
        # os.write, not print: a signal that lands inside a print of the loop's would make print's
        # own reentrant call fail
        try:
            os.write(1, b"Ctrl-C: stopping the robot at the end of its period (again: at once)\n")
        except OSError:                     # stdout gone (a closed pipe): the robot stops all the same
            return
    return on_sigint


def main(args: argparse.Namespace) -> int:
    # the threads' stacks on stderr at SIGUSR1: what a sim that does not stop is doing
    faulthandler.register(signal.SIGUSR1, all_threads=True)
    interface, channel = bus_of(args, default_interface())
    with tempfile.TemporaryDirectory(prefix="flexjoint-sim-") as tmp:
        robot = robot_for(args, interface, channel, Path(tmp))
        # Ctrl-C stops the robot at the end of its period, as SIGTERM does: a KeyboardInterrupt raised
        # wherever the loop was (in a socket call, between a lock's acquire and its release) left the
        # sim running past a stop now and then (1 in 3-4 runs of tests/test_drive_on_bus.py inside UML,
        # cause not found); a second Ctrl-C interrupts at once. Installed before anything else, so
        # that no Ctrl-C skips close()
        signal.signal(signal.SIGTERM, lambda *_: robot.stop())
        signal.signal(signal.SIGINT, _stop_then_interrupt(robot))
        t0 = time.monotonic()
        try:
            kind = (f"one joint_fw per joint, their boards on {args.io_iface}" if interface == "socketcan"
                    else "the firmware's node layer in this process")
            what = (f"running the {args.trajectory} trajectory (Control II's setpoints) in a loop" if args.trajectory
                    else "holding the pose")
            print(f"flexjoint sim: {robot.setup.robot.name} ({len(robot.nodes)} joints: "
                  f"{', '.join(robot.setup.robot.joint_names)}), drives {', '.join(map(str, robot.nodes))} on "
                  f"{interface} {channel} ({kind}), layout 2, the bus master at {1 / robot.setup.ts_s:.0f} Hz, "
                  f"{what} once every drive is OPERATIONAL (brakes on until then)")
            hint = f"--interface {interface}" + (f" --channel {channel}" if args.channel else "")
            print(f"try: flexjoint drive scan {hint}   (Ctrl-C here stops the robot)", flush=True)
            robot.run(args.seconds, progress=(lambda line: print(line, flush=True)) if not args.quiet else None)
        except KeyboardInterrupt:
            print("Ctrl-C: stopping the robot at once")     # the second Ctrl-C
        finally:
            robot.close()
    s = robot.stats
    print(f"stopped after {time.monotonic() - t0:.1f} s: {s.periods} periods, {s.late_periods} late, "
          f"{s.moving_periods} with the drives running")
    return 0


def add_parser(sub) -> None:
    p = sub.add_parser("sim", help="a simulated robot on a bus (drives, plant, bus master) until Ctrl-C",
                       description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--robot", default=None, metavar="NAME",
                   help=f"a shipped robot ({', '.join(shipped_robots())}) or a robot.toml path (default: paper2link)")
    p.add_argument("--interface", default=os.environ.get("FLEXJOINT_INTERFACE"),
                   help="socketcan (joint_fw processes) or a python-can interface (the node layer in-process); "
                        "default: socketcan if vcan0 exists, else udp_multicast")
    p.add_argument("--channel", default=os.environ.get("FLEXJOINT_CHANNEL"),
                   help="its channel (default: vcan0; udp_multicast: python-can's group, or GROUP:PORT)")
    p.add_argument("--io-iface", default=os.environ.get("FLEXJOINT_IO_IFACE", "vcan1"),
                   help="socketcan: the drives' plant I/O link (default: %(default)s)")
    p.add_argument("--trajectory", nargs="?", const="paper", default=None, choices=TRAJECTORIES,
                   help="run a trajectory (Control II's setpoints) in a loop while the drives run: the robot's own "
                        "(paper, the default of a bare --trajectory), a 10 deg step, a 10 deg sine at 0.5 Hz")
    p.add_argument("--trace-period", type=int, default=0, metavar="N",
                   help="the drives stream TRACE (count and torque) every N-th step, parameter "
                        "trace_period_periods (default 0: off; the dashboard plots positions from it)")
    p.add_argument("--seconds", type=float, default=None, help="stop after S seconds (default: until Ctrl-C)")
    p.add_argument("--quiet", action="store_true", help="no status line every 5 s")
    p.set_defaults(fn=main)

