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

import os
import signal
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Protocol, Sequence

import can
import numpy as np

from host.canbus.transport import PythonCanTransport, RawCanBus
from host.canbus.wire import DriverState
from host.control.feedforward import FeedForward, compute_feedforward
from host.control.fw import FixedJointController
from host.control.trajectory import SineParams, SineTrajectory, Trajectory, step_params
from host.errors import ConfigError
from host.drive.simdrives import SimDrives
from host.hil.io_link import IOLinkTimeout, SocketIoLink
from host.hil.master import BusMaster
from host.hil.procs import ProcessGroup
from host.hil.rig import start_drivers
from host.hil.session import (default_plant_factory, in_process_reference, nodes_for, quantized_setpoints,
                              raw_setpoints, warm_plant)
from host.loop.closed_loop import Setpoints, setpoints_for
from host.loop.runs import StudySetup, load_setup

CONFIG = "II.FF+PD+VS"        # the setpoints the master sends (the paper's Control II)
TRAJECTORIES = ("paper", "step", "sine")   # what the master can run (trajectory_for)
BOARD_HISTORY = 8             # cycles an in-process board keeps the plant's counts of
STEP_TIMEOUT_S = 0.2          # lockstep: how long the plant waits for a drive's step
HB_STALE_S = 0.35             # a drive's HEARTBEAT (10 Hz) older than this: the drive is lost


def sim_limits(trace_period_periods: int = 0) -> dict[str, int]:
    """The limit fields the sim's drives are booted with: TRACE every n-th step (0: off)."""
    return {"trace_period_periods": int(trace_period_periods)}


def trajectory_for(name: str, setup: StudySetup):
    """The link trajectory `name` of TRAJECTORIES for the robot: its own (Fig. 6's for the paper's
    arm), a 10 deg step of every joint from its start pose and back, or a raised cosine of 10 deg
    at 0.5 Hz about it. ConfigError naming the choices for another name."""
    start = tuple(setup.traj.p.start_deg)
    if name == "paper":
        return setup.traj
    if name == "step":
        return Trajectory(step_params(start))
    if name == "sine":
        return SineTrajectory(SineParams(start))
    raise ConfigError(f"trajectory {name!r}: choose one of {', '.join(TRAJECTORIES)}")


@dataclass(frozen=True)
class Plan:
    """A trajectory's setpoints on the wire and its feed-forward."""
    name: str
    ff: FeedForward
    sp: Setpoints
    raw: np.ndarray                    # [N, joints, 4] (host.hil.session.raw_setpoints)


@dataclass(frozen=True)
class Prediction:
    """The in-process loop's run of a plan from rest at its start pose: what the bus should show."""
    name: str
    t_s: np.ndarray
    q_rad: np.ndarray                  # [N, joints], the plant's link angles
    q_ref_rad: np.ndarray
    tau_cmd_nm: np.ndarray


class Drives(Protocol):
    """The drives' side of the simulated robot: their boards (counts in, torques out)."""

    def publish(self, k: int, counts: Sequence[int]) -> None: ...

    def torques_q16(self, k: int, nodes: Sequence[int], timeout_s: float) -> list[int] | None: ...   # None: a step missing

    def unplug(self, node: int, unplugged: bool) -> None: ...   # the drive's CAN cable pulled (or back)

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

    def __init__(self, bus: can.BusABC, nodes: Sequence[int], joints, limits: dict[str, int]) -> None:
        self.nodes = tuple(nodes)
        self.boards = {n: _Board() for n in self.nodes}
        self.sim = SimDrives(bus, self.nodes, params=joints, limits=limits, grouped=True,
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

    def unplug(self, node: int, unplugged: bool) -> None:
        self.sim.silence(node, unplugged)

    def close(self) -> None:
        self.sim.close()


class JointFwDrives:
    """One joint_fw process per joint on the control bus `iface`, each reading its encoder and
    driving its torque over the plant I/O link on `io_iface` (host/hil/io_link.py), as `make hil`."""

    def __init__(self, iface: str, io_iface: str, nodes: Sequence[int], joints, folder: Path,
                 limits: dict[str, int]) -> None:
        self.nodes = tuple(nodes)
        self.pg = ProcessGroup()
        self.pg.__enter__()
        try:
            # the drive tool and the dashboard talk to it without keys: its drives run --no-auth
            # (the authenticated bus is make hil's and tests/test_fw_node_auth.py's)
            self.children = start_drivers(self.pg, iface, folder, joints, "lockstep", limits, nodes=self.nodes, grouped=True,
                                          io_iface=io_iface, keys=None)
            self.link = SocketIoLink(io_iface, self.nodes)
        except BaseException:
            self.pg.__exit__(None, None, None)
            raise

    def publish(self, k: int, counts: Sequence[int]) -> None:
        self.pg.check_alive()
        self.link.publish(k, dict(zip(self.nodes, (int(c) for c in counts))))

    def unplug(self, node: int, unplugged: bool) -> None:
        """The process stopped (SIGSTOP) or continued: it neither reads nor sends, as with its cable
        pulled; unlike a pulled cable, the frames sent to it meanwhile queue in its sockets and are
        served (stale) when it continues."""
        os.kill(self.children[node].pid, signal.SIGSTOP if unplugged else signal.SIGCONT)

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
    joints)`, the bus master on `open_master(nodes)` (a Transport on the control bus).
    `trajectory`: the one of TRAJECTORIES run in a loop while every drive runs (None: the pose
    held); select() changes it at the next pass."""

    def __init__(self, robot: str | None, make_drives, open_master, trajectory: str | None = None) -> None:
        self.setup = load_setup(robot=robot)
        self.nodes = nodes_for(len(self.setup.joints))
        self._plans: dict[str, Plan] = {}
        self._predictions: dict[str, Prediction] = {}
        self._lock = threading.Lock()
        # a hold is the robot's own trajectory's first sample: at rest in every derivative up to
        # the fourth (Fig. 6's shape); the sine's first sample has its acceleration's feed-forward
        self._rest = self.plan_for("paper")
        self.plan = self.plan_for(trajectory) if trajectory else self._rest
        make_plant = default_plant_factory(self.setup)
        warm_plant(self.setup, make_plant)
        self.plant = make_plant(self.plan.ff.q_r[0])
        self.ts = self.setup.ts_s
        self.master = BusMaster(open_master(self.nodes), self.nodes, grouped=True)
        try:
            self.drives: Drives = make_drives(self.nodes, self.setup.joints)
        except BaseException:            # drives that did not start (or Ctrl-C meanwhile): the master closed
            self.master.close()
            raise
        self.trajectory = trajectory       # run (in a loop) while all drives run; None: hold
        self._next: str | None = trajectory
        self.pass_k0 = -1                  # the cycle index the current pass began at (-1: none yet)
        self.cycle_paused = False          # the master sends no CYCLE (a dead master, for a watchdog)
        self.unplugged: set[int] = set()   # drives off the bus (unplug)
        self.stats = SimStats()
        self._stop = threading.Event()
        self._i = 0                        # the trajectory's sample
        self._held = np.zeros(len(self.nodes))

    @classmethod
    def in_process(cls, robot: str | None, bus_drives: can.BusABC, bus_master: can.BusABC,
                   trajectory: str | None = None, trace_period_periods: int = 0) -> "SimRobot":
        limits = sim_limits(trace_period_periods)
        return cls(robot, lambda nodes, joints: InProcessDrives(bus_drives, nodes, joints, limits),
                   lambda nodes: PythonCanTransport(bus_master), trajectory)

    @classmethod
    def joint_fw(cls, robot: str | None, iface: str, io_iface: str, folder: Path,
                 trajectory: str | None = None, trace_period_periods: int = 0) -> "SimRobot":
        limits = sim_limits(trace_period_periods)
        return cls(robot, lambda nodes, joints: JointFwDrives(iface, io_iface, nodes, joints, folder, limits),
                   lambda nodes: RawCanBus(iface, BusMaster.rx_ids(nodes, grouped=True)), trajectory)

    def plan_for(self, name: str) -> Plan:
        """The setpoints of trajectory `name` for this robot (computed once, outside the lock: the
        feed-forward takes up to a second, and the 1 kHz loop and every page take the lock)."""
        with self._lock:
            got = self._plans.get(name)
        if got is None:
            ff = compute_feedforward(trajectory_for(name, self.setup), self.setup.robot, self.setup.joints,
                                     self.setup.ts_s)
            sp = quantized_setpoints(setpoints_for(CONFIG, ff))
            with self._lock:
                got = self._plans.setdefault(name, Plan(name, ff, sp, raw_setpoints(sp)))
        return got

    def prediction(self, name: str) -> Prediction:
        """Trajectory `name` run by the in-process loop (the fixed-point core per joint on the same
        plant) from rest at its start pose: bit for bit what the drives do on a first pass from rest."""
        plan = self.plan_for(name)
        with self._lock:
            got = self._predictions.get(name)
        if got is None:
            r = in_process_reference(CONFIG, plan.ff, self.setup, plan.sp, FixedJointController)
            got = Prediction(name, r.t_s, r.q_rad, plan.ff.q_r, r.tau_cmd_nm)
            with self._lock:
                self._predictions[name] = got
        return got

    def select(self, name: str | None) -> None:
        """Run trajectory `name` from its next pass on (None: hold the start pose); ConfigError for
        an unknown name. A pass under way finishes first: every trajectory starts and ends at the
        robot's start pose, and a hold holds the robot's own trajectory's first sample, at rest in
        every derivative (a sample held mid-pass has a velocity and an acceleration's feed-forward:
        the arm left it at 40 deg of error; the sine's first sample still has its acceleration's,
        2.7 deg off on the paper arm's joint 1)."""
        if name is not None:
            self.plan_for(name)
        with self._lock:
            self._next = name
            if self._i == 0:
                self.trajectory = name
                self.plan = self._plans[name] if name is not None else self._rest

    def unplug(self, node: int, unplugged: bool = True) -> None:
        """Drive `node` off the bus (or back): it neither receives nor sends, as with its cable pulled;
        the others go on. ConfigError for a node the robot does not have."""
        if node not in self.nodes:
            raise ConfigError(f"node {node}: the robot's drives are {', '.join(map(str, self.nodes))}")
        self.drives.unplug(node, unplugged)
        self.unplugged = {n for n in self.unplugged if n != node} | ({node} if unplugged else set())

    def pause_cycle(self, paused: bool = True) -> None:
        """Stop (or resume) the master's CYCLE, as a master that died: the drives' SYNC watchdog
        trips after its timeout (310); the arm is held meanwhile."""
        self.cycle_paused = paused

    def pass_info(self) -> tuple[str | None, int]:
        """(the trajectory running, the cycle index its current pass began at; -1 before the first)."""
        with self._lock:
            return self.trajectory, self.pass_k0

    def states(self) -> dict[int, int | None]:
        return {n: self.master.hb_state.get(n) for n in self.nodes}

    def operational(self) -> list[int]:
        """The drives whose last HEARTBEAT (within HB_STALE_S) says OPERATIONAL: a drive silent for
        longer is not waited for, as a master drops a drive whose heartbeat it lost."""
        now = time.monotonic()
        return [n for n, s in self.states().items() if s == int(DriverState.OPERATIONAL)
                and now - self.master.hb_time.get(n, now) <= HB_STALE_S]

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
            stepping = [] if self.cycle_paused else self.operational()
            moving = len(stepping) == len(self.nodes)
            if moving and self.trajectory is not None:
                with self._lock:
                    if self._i == 0:
                        self.pass_k0 = k
                    self._i += 1
                    if self._i >= self.plan.raw.shape[0]:
                        self._i, self.stats.trajectory_runs = 0, self.stats.trajectory_runs + 1
                        self.trajectory = self._next          # a selected trajectory from its pass on
                        self.plan = self._plans[self._next] if self._next is not None else self._rest
            # held (a drive not running), the reference stays where the held arm is: a restart goes
            # on from there, not from the trajectory's start
            if not self.cycle_paused:
                self.master.send_period(k, [tuple(int(v) for v in row) for row in self.plan.raw[self._i]], sync=True)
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

    def stop_requested(self) -> bool:
        return self._stop.is_set()

    def close(self) -> None:
        try:
            for n in list(self.unplugged):     # back on the bus first: a stopped joint_fw would not
                self.unplug(n, False)          # see its SIGTERM until it is killed
            self.drives.close()
        finally:
            self.master.close()
