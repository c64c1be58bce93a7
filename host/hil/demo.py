"""A lockstep demo on a bus: one joint_fw per node and the plant holding its start pose with PD,
through the same closed loop as every run (host/loop/closed_loop.py).

    python -m host.hil.bus -- python -m host.hil.demo lockstep [--nodes 1 2] [--cycles 2000]

prints cycles/s, frames per cycle and the final state as JSON.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
from pathlib import Path
from typing import Sequence

import numpy as np

from host.canbus.dbc import Mode
from host.canbus.transport import RawCanBus
from host.canbus.wire import DriverState, NmtCommand, ParamOp
from host.control.params import SPEC
from host.errors import FlexjointError
from host.hil.bus_drivers import LockstepBusDrivers
from host.hil.driver_link import DriverLink, NodeError
from host.hil.master import BusMaster
from host.hil.procs import ProcessGroup
from host.hil.rig import start_drivers
from host.paths import JOINT_FW
from host.loop.closed_loop import run_loop
from host.loop.runs import load_setup
from sim_plant.plant import Plant

TAU_MAX_INDEX = SPEC["tau_max_nm"].index


def lockstep_demo(iface: str, nodes: Sequence[int], cycles: int, progress=None) -> dict:
    """joint_fw per node + the real plant in lockstep holding the start pose with PD."""
    if not JOINT_FW.exists():
        raise FileNotFoundError(f"{JOINT_FW} missing: make -C firmware/port/linux")
    setup = load_setup()
    jparams, robot = setup.joints, setup.robot
    ts, delay = jparams[0].ts_s, jparams[0].actuation_delay_periods
    q0 = np.radians([-90.0, 0.0])
    plant = Plant(robot, q0_rad=q0)
    # Compile the integrator before the drivers run: a first-call JIT pause inside the lockstep
    # loop would look like a dead bus.
    Plant(robot, q0_rad=q0).advance(np.zeros(2), ts)
    with tempfile.TemporaryDirectory(prefix="flexjoint-node-") as tmp, ProcessGroup() as pg:
        start_drivers(pg, iface, Path(tmp), jparams[:len(nodes)], "lockstep", nodes=nodes, keys=None)
        with RawCanBus(iface, DriverLink.rx_ids(nodes)) as bus:
            link = DriverLink(bus)
            for n in nodes:
                link.wait_state(n, DriverState.PRE_OPERATIONAL, check=pg.check_alive)
                link.param(n, ParamOp.READ, TAU_MAX_INDEX)        # the link answers
            link.nmt(NmtCommand.START)
            for n in nodes:
                link.wait_state(n, DriverState.OPERATIONAL, check=pg.check_alive)
        # The link's socket is closed before the loop: an open socket whose filters pass TORQUE
        # frames costs the kernel a copy of each (inside UML the rate fell to a third).
        counts0 = plant.encoder_counts()
        # hold the start pose: pos_ref = the angle the start count decodes to, in Q24
        hold = np.array([[(round(int(counts0[i]) * 2 * np.pi / jparams[i].counts_per_rev * (1 << 24)), 0, 0,
                           int(Mode.PD)) for i in range(len(nodes))]], dtype=np.int64)
        pnode = BusMaster.on_iface(iface, nodes)
        try:
            drivers = LockstepBusDrivers(pnode, np.broadcast_to(hold, (cycles, len(nodes), 4)), ts, "hold",
                                         pg.check_alive)
            report = None if progress is None else (lambda k, _n, wall: progress(k, wall))
            res = run_loop("hold", plant, drivers, cycles, ts, delay, np.arange(cycles) * ts,
                           np.broadcast_to(q0, (cycles, 2)), progress=report, progress_every=1000)
            pnode.send_nmt(NmtCommand.STOP)
        finally:
            pnode.close()
        stopped = pg.stop_all()
        rcs = [stopped[f"joint_fw node {n}"] for n in nodes]
    frames = pnode.frames_sent + pnode.frames_received
    return {"cycles": cycles, "elapsed_s": res.wall_s, "cycles_per_s": cycles / res.wall_s,
            "frames_per_cycle": frames / cycles, "nodes": list(nodes),
            "joint_fw_exit": rcs, "final_counts": [int(x) for x in plant.encoder_counts()],
            "transport": os.environ.get("FLEXJOINT_BUS", "existing")}


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m host.hil.demo", description=__doc__.split("\n\n")[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    ls = sub.add_parser("lockstep", help="joint_fw processes + the plant in lockstep (run inside a bus)")
    ls.add_argument("--iface", default=os.environ.get("FLEXJOINT_IFACE", "vcan0"))
    ls.add_argument("--nodes", type=int, nargs="+", default=[1, 2])
    ls.add_argument("--cycles", type=int, default=2000)
    ns = ap.parse_args(argv)
    if not 1 <= len(ns.nodes) <= 2:
        ap.error("--nodes: one or two nodes (the plant has two joints)")

    def progress(k, t):
        print(f"lockstep: {k} cycles, {k / t:.0f} cycles/s", file=sys.stderr, flush=True)

    try:
        res = lockstep_demo(ns.iface, ns.nodes, ns.cycles, progress=progress)
    except (TimeoutError, NodeError, FlexjointError, FileNotFoundError, OSError) as e:
        print(f"host.hil.demo: {e}", file=sys.stderr)
        return 1
    print(json.dumps(res, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
