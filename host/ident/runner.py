"""Where the experiments run: on a CAN interface with joint_fw processes, the plant I/O link beside
it and the bus logger on the control bus (the HIL, `make identify`), or on a MemoryBus with the
drivers' own C node layer through cffi, an in-memory I/O link and a logging node (the tests'
hidden sets: the same protocol, frames and log format, no kernel)."""
from __future__ import annotations

import time
from pathlib import Path

from host.canbus import canlog
from host.canbus.transport import MemoryBus, RawCanBus
from host.hil.io_link import MemoryIoLink, SocketIoLink
from host.hil.procs import ProcessGroup
from host.hil.rig import start_drivers, start_logger, stop_logger
from host.hil.session import NODES, RigSession
from host.hil.virtual import VirtualDriver
from host.ident.description import Description, description_text
from host.ident.experiments import BENCH_LIMITS, TORQUE_NOISE_NM, Experiment, Progress, run_plan
from host.loop.runs import StudySetup
from host.errors import RigError
from host.paths import JOINT_FW
from sim_plant.params import PlantParams


def write_description(desc: Description, path: Path) -> Path:
    path.write_text(description_text(desc, path.parent))
    return path


def run_on_iface(plan: list[Experiment], true_plant: PlantParams, prior: StudySetup, iface: str, out: Path,
                 seed: int = 0, noise_nm: float = TORQUE_NOISE_NM, progress: Progress = print,
                 io_iface: str = "vcan1") -> Path:
    """The experiments on `iface` (inside the bus): one joint_fw per joint in layout 2, each reading
    its encoder and driving its torque over the plant I/O link on `io_iface`, every frame of the
    control bus logged. Returns the description's path (out/experiments.toml beside out/can.log)."""
    if not JOINT_FW.exists():
        raise RigError(f"{JOINT_FW} is missing: run `make` first")
    out.mkdir(parents=True, exist_ok=True)
    log = out / "can.log"
    nodes = NODES[:len(prior.joints)]
    with ProcessGroup() as pg:
        with open(log, "wb") as logf:
            io_link = None
            try:
                start_logger(pg, iface, logf)
                start_drivers(pg, iface, out, prior.joints, "lockstep", BENCH_LIMITS, nodes=nodes, grouped=True,
                              io_iface=io_iface, keys=None)
                try:
                    io_link = SocketIoLink(io_iface, nodes)
                except OSError as e:
                    raise RigError(f"the plant I/O link {io_iface}: {e}") from e

                def make_session(setup: StudySetup) -> RigSession:
                    return RigSession(setup, lambda ids: RawCanBus(iface, ids), nodes, pg.check_alive, progress,
                                      limits=BENCH_LIMITS, grouped=True, io_link=io_link)

                desc = run_plan(plan, true_plant, prior, make_session, log, seed=seed, noise_nm=noise_nm,
                                progress=progress)
                time.sleep(0.2)     # the last frames into the log
            finally:
                stop_logger(pg)
                if io_link is not None:
                    io_link.close()
    return write_description(desc, out / "experiments.toml")


class LogNode:
    """A MemoryBus listener that writes what it hears with the simulated time: one period per
    `tick`, half a second between experiments (`clock`)."""

    def __init__(self, ts_s: float) -> None:
        self.ts, self.t = ts_s, 1.0
        self.frames: list[canlog.LoggedFrame] = []

    def on_frame(self, can_id: int, data: bytes, fd: bool) -> list:
        self.frames.append((self.t, can_id, data, fd))
        return []

    def poll(self) -> list:
        return []

    def tick(self, _k: int) -> None:
        self.t += self.ts

    def clock(self) -> float:
        self.t += 0.5
        return self.t


def run_in_memory(plan: list[Experiment], true_plant: PlantParams, prior: StudySetup, out: Path, seed: int = 0,
                  noise_nm: float = TORQUE_NOISE_NM, progress: Progress = print) -> Path:
    """The same experiments on a MemoryBus, on the same robot's bus (layout 2, the encoders on the
    boards through an in-memory plant I/O link): drivers out of the box, configured over CAN."""
    out.mkdir(parents=True, exist_ok=True)
    bus = MemoryBus()
    io_link = MemoryIoLink()
    nodes = NODES[:len(prior.joints)]
    for n in nodes:
        bus.attach(VirtualDriver(n, grouped=True, board=io_link.board(n)))
    logger = LogNode(prior.ts_s)
    bus.attach(logger)

    def make_session(setup: StudySetup) -> RigSession:
        return RigSession(setup, bus.endpoint, nodes, progress=progress, limits=BENCH_LIMITS, grouped=True,
                          io_link=io_link)

    log = out / "can.log"
    desc = run_plan(plan, true_plant, prior, make_session, log, clock=logger.clock, seed=seed, noise_nm=noise_nm,
                    progress=progress, on_cycle=logger.tick)
    canlog.write_log(log, logger.frames)
    return write_description(desc, out / "experiments.toml")
