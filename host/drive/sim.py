"""`flexjoint sim`: a simulated robot to talk to, until Ctrl-C. Its bus is a robot's bus: layout 2, the
bus master sending one CYCLE per group every millisecond (holding the pose of the trajectory's
first sample, or running the trajectory on request), one drive per joint reading its encoder on its
board and putting its torque through it, and the plant behind the boards, never on the bus.

The drives are, where the kernel has CAN (vcan0 or a real bus, and vcan1 for the boards' I/O link:
inside User Mode Linux too), one `joint_fw` process per joint, as `make hil` runs them
(JointFwDrives); on a machine without kernel CAN, the firmware's C node layer (the code joint_fw
runs) through cffi, served on python-can's udp_multicast interface, which every process of the
machine reaches (InProcessDrives, host/drive/simdrives.py).

While any drive is not OPERATIONAL the arm is held still (its brakes are on, as a robot's are while a
drive is not enabled). The master waits each period for the step of every drive that runs
(lockstep, as the HIL does: a busy machine slows the robot rather than faulting it) and never runs
faster than the drives' period. It learns the drives' states from their HEARTBEATs, as a real one.
"""
from __future__ import annotations

import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Protocol, Sequence

import can
import numpy as np

from host.canbus.transport import PythonCanTransport, RawCanBus
from host.canbus.wire import DriverState
from host.drive.simdrives import SimDrives
from host.hil.io_link import IOLinkTimeout, SocketIoLink
from host.hil.master import BusMaster
from host.hil.procs import ProcessGroup
from host.hil.rig import start_drivers
from host.hil.session import default_plant_factory, nodes_for, quantized_setpoints, raw_setpoints, warm_plant
from host.loop.closed_loop import setpoints_for
from host.loop.runs import feedforward_for, load_setup

SIM_LIMITS = {"trace_period_periods": 0}
CONFIG = "II.FF+PD+VS"        # the setpoints the master sends (the paper's Control II)
BOARD_HISTORY = 8             # cycles an in-process board keeps the plant's counts of
STEP_TIMEOUT_S = 0.2          # lockstep: how long the plant waits for a drive's step


class Drives(Protocol):
    """The drives' side of the simulated robot: their boards (counts in, torques out)."""

    def publish(self, k: int, counts: Sequence[int]) -> None: ...

    def torques_q16(self, k: int, nodes: Sequence[int], timeout_s: float) -> list[int] | None: ...   # None: a step missing

    def close(self) -> None: ...


class _Board:
    """An in-process drive's encoder and power stage: the plant's counts of the last cycles, the
    last torque written and its cycle. An encoder always has a count: a drive that steps on a
    cycle the board no longer holds (its thread behind the master's paced cycle while the arm is
    held, on a busy machine) reads the newest one, which the held arm has not changed."""

    def __init__(self) -> None:
        self.counts: dict[int, int] = {}
        self.newest = 0
        self.torque_q16 = 0
        self.k_torque = -1

    def encoder_read(self, k: int) -> int:
        return self.counts.get(k, self.newest)

    def torque_write(self, k: int, tau_q16: int) -> None:
        self.torque_q16, self.k_torque = tau_q16, k


class InProcessDrives:
    """The firmware's node layer per joint on `bus` (host/drive/simdrives.py), boards in memory."""

    def __init__(self, bus: can.BusABC, nodes: Sequence[int], joints) -> None:
        self.nodes = tuple(nodes)
        self.boards = {n: _Board() for n in self.nodes}
        self.sim = SimDrives(bus, self.nodes, params=joints, limits=SIM_LIMITS, grouped=True,
                             boards=lambda n: self.boards[n])

    def publish(self, k: int, counts: Sequence[int]) -> None:
        if self.sim.error is not None:          # the drives' thread died: the robot stops, saying why
            raise RuntimeError(f"the simulated drives stopped: {self.sim.error}") from self.sim.error
        for n, c in zip(self.nodes, counts):
            b = self.boards[n]
            b.counts[k] = b.newest = int(c)
            b.counts.pop(k - BOARD_HISTORY, None)

    def torques_q16(self, k: int, nodes: Sequence[int], timeout_s: float) -> list[int] | None:
        deadline = time.monotonic() + timeout_s
        while not all(self.boards[n].k_torque >= k for n in nodes):
            if time.monotonic() > deadline:
                return None
            time.sleep(0.0002)
        return [self.boards[n].torque_q16 for n in nodes]

    def close(self) -> None:
        self.sim.close()


class JointFwDrives:
    """One joint_fw process per joint on the control bus `iface`, each reading its encoder and
    driving its torque over the plant I/O link on `io_iface` (host/hil/io_link.py), as `make hil`."""

    def __init__(self, iface: str, io_iface: str, nodes: Sequence[int], joints, folder: Path) -> None:
        self.nodes = tuple(nodes)
        self.pg = ProcessGroup()
        self.pg.__enter__()
        try:
            start_drivers(self.pg, iface, folder, joints, "lockstep", SIM_LIMITS, nodes=self.nodes, grouped=True,
                          io_iface=io_iface)
            self.link = SocketIoLink(io_iface, self.nodes)
        except BaseException:
            self.pg.__exit__(None, None, None)
            raise

    def publish(self, k: int, counts: Sequence[int]) -> None:
        self.pg.check_alive()
        self.link.publish(k, dict(zip(self.nodes, (int(c) for c in counts))))

    def torques_q16(self, k: int, nodes: Sequence[int], timeout_s: float) -> list[int] | None:
        try:
            return self.link.torques(k, nodes, timeout_s)
        except IOLinkTimeout:
            return None                 # a step missing: the caller counts the period late

    def close(self) -> None:
        try:
            self.link.close()
        finally:
            self.pg.__exit__(None, None, None)


@dataclass
class SimStats:
    periods: int = 0
    late_periods: int = 0              # lockstep: a drive's step missing within STEP_TIMEOUT_S (its torque held)
    moving_periods: int = 0
    trajectory_runs: int = 0
    started_s: float = field(default_factory=time.monotonic)


class SimRobot:
    """The robot `robot` (a shipped name or a robot.toml): `drives` built by `make_drives(nodes,
    joints)`, the bus master on `open_master(nodes)` (a Transport on the control bus)."""

    def __init__(self, robot: str | None, make_drives, open_master, trajectory: bool = False) -> None:
        self.setup = load_setup(robot=robot)
        self.nodes = nodes_for(len(self.setup.joints))
        ff = feedforward_for(self.setup)
        self.raw = raw_setpoints(quantized_setpoints(setpoints_for(CONFIG, ff)))
        make_plant = default_plant_factory(self.setup)
        warm_plant(self.setup, make_plant)
        self.plant = make_plant(ff.q_r[0])
        self.ts = self.setup.ts_s
        self.master = BusMaster(open_master(self.nodes), self.nodes, grouped=True)
        self.drives: Drives = make_drives(self.nodes, self.setup.joints)
        self.trajectory = trajectory       # run the trajectory (in a loop) while all drives run
        self.stats = SimStats()
        self._stop = threading.Event()
        self._i = 0                        # the trajectory's sample
        self._held = np.zeros(len(self.nodes))

    @classmethod
    def in_process(cls, robot: str | None, bus_drives: can.BusABC, bus_master: can.BusABC,
                   trajectory: bool = False) -> "SimRobot":
        return cls(robot, lambda nodes, joints: InProcessDrives(bus_drives, nodes, joints),
                   lambda nodes: PythonCanTransport(bus_master), trajectory)

    @classmethod
    def joint_fw(cls, robot: str | None, iface: str, io_iface: str, folder: Path,
                 trajectory: bool = False) -> "SimRobot":
        return cls(robot, lambda nodes, joints: JointFwDrives(iface, io_iface, nodes, joints, folder),
                   lambda nodes: RawCanBus(iface, BusMaster.rx_ids(nodes, grouped=True)), trajectory)

    def states(self) -> dict[int, int | None]:
        return {n: self.master.hb_state.get(n) for n in self.nodes}

    def operational(self) -> list[int]:
        return [n for n, s in self.states().items() if s == int(DriverState.OPERATIONAL)]

    def run(self, seconds: float | None = None, progress=None) -> SimStats:
        """Until stop() or `seconds`: each period the plant's counts on the boards, the master's
        CYCLE, and the wait for the step of every drive that runs (lockstep, as the HIL: a drive
        reads the count of the cycle it steps on, so the master never runs ahead of it); the arm
        moves while every drive runs, held otherwise. Never faster than the drives' period."""
        t0 = time.monotonic()
        k = 0
        next_t = t0
        last_report = t0
        while not self._stop.is_set() and (seconds is None or time.monotonic() - t0 < seconds):
            self.drives.publish(k, self.plant.encoder_counts())
            stepping = self.operational()
            moving = len(stepping) == len(self.nodes)
            if moving and self.trajectory:
                self._i += 1
                if self._i >= self.raw.shape[0]:
                    self._i, self.stats.trajectory_runs = 0, self.stats.trajectory_runs + 1
            # held (a drive not running), the reference stays where the held arm is: a restart goes
            # on from there, not from the trajectory's start
            self.master.send_period(k, [tuple(int(v) for v in row) for row in self.raw[self._i]], sync=True)
            if stepping:
                tau = self.drives.torques_q16(k, stepping, STEP_TIMEOUT_S)
                if tau is None:
                    self.stats.late_periods += 1          # a drive did not step: its last torque held
                elif moving:
                    self._held = np.array(tau) / 65536.0
            if moving:
                self.plant.advance(self._held, self.ts)
                self.stats.moving_periods += 1
            self.master.poll_torques(k)                    # HEARTBEAT, EMCY, TORQUE_SLIM booked
            k += 1
            self.stats.periods = k
            next_t += self.ts
            now = time.monotonic()
            if now < next_t:
                time.sleep(next_t - now)                  # never faster than real time
            elif now > next_t + 0.1:
                next_t = now                              # behind (lockstep, a stall): from now on
            if progress is not None and now - last_report >= 5.0:
                last_report = now
                progress(self.status_line())
        return self.stats

    def status_line(self) -> str:
        s = self.stats
        states = " ".join(f"{n}:{DriverState(v).name[:7] if v is not None else '-'}" for n, v in self.states().items())
        q = np.degrees(self.plant.q_rad)
        return (f"sim {time.monotonic() - s.started_s:7.1f} s  periods {s.periods} ({s.moving_periods} moving)  "
                f"late {s.late_periods}  drives {states}  q {' '.join(f'{v:+7.2f}' for v in q)} deg")

    def stop(self) -> None:
        self._stop.set()

    def close(self) -> None:
        try:
            self.drives.close()
        finally:
            self.master.close()
