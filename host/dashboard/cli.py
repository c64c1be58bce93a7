"""`flexjoint dashboard`: watch and tune a running robot in the browser, until Ctrl-C.

    flexjoint dashboard --sim paper2link           # a simulated robot of its own, and its page
    flexjoint dashboard --interface socketcan --channel can0 --robot ur5   # drives on a real bus

The page (http://127.0.0.1:5006/ by default; any browser) shows the drives (state, fault and last
EMCY by name, heartbeat age, parameter CRC), per joint the live link angle against the master's
reference, the link error, the torque command and the observer's torque, and the virtual sensor's
torsion, from each drive's TRACE frames (parameter 30 trace_period_periods: the simulated robot's
drives send one every 10th step; on a real bus ask a drive for it with `flexjoint drive params N
set trace_period_periods 10` before START), the parameter table of a selected drive, edited in
place, and the NMT buttons. It sends nothing until a button is pressed or a value is edited.

With --sim the robot is the one `flexjoint sim` runs (joint_fw processes where vcan0 and vcan1
exist, else the firmware's node layer in this process on udp_multicast), and the page chooses its
trajectory (the robot's own, a step, a sine) and shows the in-process loop's prediction beside the
measured link angle; its drives start when Start is pressed."""
from __future__ import annotations

import argparse
import logging
import os
import signal
import sys
import tempfile
import threading
import webbrowser
from pathlib import Path

from host.dashboard.live import LiveModel, RobotScale
from host.dashboard.page import DashboardContext
from host.dashboard.server import DashboardServer
from host.drive.cli import keys_arg, open_bus, with_keyring
from host.drive.sim import TRAJECTORIES, SimRobot
from host.drive.sim_cli import bus_of, default_interface, robot_for
from host.loop.runs import load_setup
from sim_plant.robot import shipped_robots

SIM_TRACE_PERIOD = 10          # the simulated drives' TRACE: every 10th step, 100 Hz a joint


def _scale(setup) -> RobotScale:
    return RobotScale({i + 1: int(j.counts_per_rev) for i, j in enumerate(setup.joints)}, setup.ts_s)


def main(args: argparse.Namespace) -> int:
    # the server's log on stderr: every message a page shows, with the time, and a page that falls behind
    logging.basicConfig(level=logging.INFO, stream=sys.stderr, format="%(asctime)s %(name)s: %(message)s")
    interface, channel = bus_of(args, default_interface() if args.sim else ("socketcan", "vcan0"))
    with tempfile.TemporaryDirectory(prefix="flexjoint-dashboard-") as tmp:
        sim: SimRobot | None = None
        sim_thread: threading.Thread | None = None
        if args.sim:
            args.robot = args.sim
            args.trace_period = SIM_TRACE_PERIOD
            sim = robot_for(args, interface, channel, Path(tmp))
            setup = sim.setup
            sim_thread = threading.Thread(target=sim.run, name="sim", daemon=True)
            sim_thread.start()
        else:
            setup = load_setup(robot=args.robot)
        model = server = None
        stop = threading.Event()
        signal.signal(signal.SIGTERM, lambda *_: stop.set())
        try:
            # an authenticated robot (--keys): the page's buttons seal what they send, its status is checked
            model = LiveModel.open_network(with_keyring(open_bus(interface, channel), args.keys), _scale(setup))
            names = {i + 1: n for i, n in enumerate(setup.robot.joint_names)}
            what = f"simulated {setup.robot.name}" if sim is not None else f"{interface} {channel}"
            ctx = DashboardContext(model, f"{what} ({interface} {channel})", names, sim=sim, window_s=args.window_s)
            server = DashboardServer(ctx, port=args.port, address=args.address)
            server.start()
            print(f"flexjoint dashboard: {server.url}  ({what}, {len(setup.joints)} joints; Ctrl-C stops"
                  f"{' the robot and' if sim else ''} the server)", flush=True)
            if args.open:
                webbrowser.open(server.url)
            stop.wait(args.seconds)
        except KeyboardInterrupt:
            print("Ctrl-C: stopping the dashboard")     # the way a dashboard ends
        finally:
            if server is not None:
                server.stop()
            if model is not None:
                model.close()
            if sim is not None:
                sim.stop()
                if sim_thread is not None:
                    sim_thread.join(timeout=5.0)
                sim.close()
    return 0


def add_parser(sub) -> None:
    p = sub.add_parser("dashboard", help="a live dashboard of the drives on a bus, in the browser",
                       description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--sim", default=None, metavar="ROBOT",
                   help=f"run a simulated robot ({', '.join(shipped_robots())} or a robot.toml) and watch it")
    p.add_argument("--robot", default=None, metavar="NAME",
                   help="without --sim: the robot on the bus, for its joints' names, encoder resolution and "
                        "period (default: paper2link; a drive's own block replaces them once read in the page)")
    p.add_argument("--interface", default=os.environ.get("FLEXJOINT_INTERFACE"),
                   help="python-can interface (default: socketcan; with --sim: socketcan if vcan0 exists, "
                        "else udp_multicast)")
    p.add_argument("--channel", default=os.environ.get("FLEXJOINT_CHANNEL"),
                   help="its channel (default: vcan0; udp_multicast: python-can's group, or GROUP:PORT)")
    p.add_argument("--io-iface", default=os.environ.get("FLEXJOINT_IO_IFACE", "vcan1"),
                   help="--sim on socketcan: the drives' plant I/O link (default: %(default)s)")
    p.add_argument("--trajectory", default=None, choices=TRAJECTORIES,
                   help="--sim: the trajectory run once the drives are started (default: hold the pose; "
                        "the page changes it)")
    p.add_argument("--port", type=int, default=5006, help="the page's port on 127.0.0.1 (default %(default)s; 0: "
                                                          "a free one, printed)")
    p.add_argument("--address", default="127.0.0.1",
                   help="the address the page is served on (default %(default)s: this machine only; another "
                        "interface's address serves the page to the machines on that network)")
    keys_arg(p)
    p.add_argument("--window-s", type=float, default=10.0, help="the plots' rolling window, s (default %(default)s)")
    p.add_argument("--open", action="store_true", help="open the page in the default browser")
    p.add_argument("--seconds", type=float, default=None, help="stop after S seconds (default: until Ctrl-C)")
    p.set_defaults(fn=main)

