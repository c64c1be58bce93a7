"""The robot a commissioning talks to, behind one seam: a python-can bus for the drive API (scan,
state, parameters, STORE, the CRC in HEARTBEAT), a transport factory for the bus master of the
experiments and the validation (host.hil.session.RigSession), and the plant behind the drives'
boards.

SimulatedRobot is the robot of `flexjoint sim` without its own master: the firmware's node layer
per joint (host/drive/simdrives.py, the C joint_fw runs) on python-can's `virtual` interface, each
drive reading its encoder on its board from an in-memory plant I/O link, every frame of the
control bus recorded as candump would. The plant is the true one (Table II, or a hidden set the
design never sees); the lab's fixtures (the link off, the link clamped, a calibration encoder) are
the plant's, as a lab mounts them on a real joint."""
from __future__ import annotations

import itertools
import os
import threading
import time
from pathlib import Path
from typing import Callable

import can

from host.canbus import canlog
from host.canbus.transport import PythonCanTransport
from host.control.params import JointControlParams
from host.drive.simdrives import SimDrives
from host.hil.io_link import MemoryIoLink
from host.hil.session import PlantFactory, RigSession, default_plant_factory
from host.ident.description import Description
from host.ident.experiments import BENCH_LIMITS, Experiment, Progress, run_plan
from host.ident.runner import write_description
from host.errors import RigError
from host.loop.runs import StudySetup, paper_setup
from sim_plant.params import PlantParams

_channels = itertools.count()


class BusRecorder(can.Listener):
    """Every frame of the control bus with its wall-clock time (what `candump -L` writes)."""

    def __init__(self) -> None:
        self.frames: list[canlog.LoggedFrame] = []
        self.lock = threading.Lock()

    def on_message_received(self, msg: can.Message) -> None:
        if msg.is_error_frame:
            return
        with self.lock:
            self.frames.append((msg.timestamp, msg.arbitration_id, bytes(msg.data), msg.is_fd))

    def take(self) -> list[canlog.LoggedFrame]:
        with self.lock:
            out, self.frames = self.frames, []
        return out

    def wait_past(self, t_s: float, timeout_s: float = 2.0) -> bool:
        """Until a frame stamped at or after t_s was recorded (every earlier one is in then: the
        bus delivers in order); False after timeout_s."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            with self.lock:
                if self.frames and self.frames[-1][0] >= t_s:
                    return True
            time.sleep(0.01)
        return False


class SimulatedRobot:
    """`true_plant`'s drives of `nodes` on a fresh python-can virtual channel (its own per
    instance), booted out of the box with `factory` blocks (JointControlParams per joint) and
    `limits`. A context manager: close() stops the drives and the recorder."""

    def __init__(self, true_plant: PlantParams, nodes: tuple[int, ...], factory: list[JointControlParams],
                 limits: dict | None = None) -> None:
        self.true_plant = true_plant
        self.nodes = nodes
        self.channel = f"flexjoint-commission-{os.getpid()}-{next(_channels)}"
        self.io_link = MemoryIoLink()
        self._buses: list[can.BusABC] = []
        self.experiment_limits: dict = {}   # over BENCH_LIMITS in the experiments (a test's tighter limit)
        self.on_cycle: Callable[[int], None] | None = None   # before each experiment's period (a test's fault)
        self.recorder = BusRecorder()
        self.drives: SimDrives | None = None
        self._notifier: can.Notifier | None = None
        try:
            self.drives = SimDrives(self.bus(), nodes, params=factory, limits=dict(BENCH_LIMITS | (limits or {})),
                                    grouped=True, boards=self.io_link.board)
            # the recorder listens only while the experiments run (run_experiments)
            self._notifier = can.Notifier(self.bus(), [], timeout=0.05)
        except BaseException:
            self.close()
            raise

    def bus(self) -> can.BusABC:
        """A new handle on the control bus (python-can virtual: every handle hears the others)."""
        b = can.Bus(interface="virtual", channel=self.channel, receive_own_messages=False, fd=True)
        self._buses.append(b)
        return b

    def open_transport(self, _rx_ids) -> PythonCanTransport:
        return PythonCanTransport(self.bus())

    def session(self, setup: StudySetup, progress: Progress, limits: dict | None = None,
                plant_factory: PlantFactory | None = None) -> RigSession:
        """The bus master's session for drivers of `setup` (the block RigSession checks in HEARTBEAT
        before START: `limits` over the node's defaults); its runs on the plant of `plant_factory`
        (the experiments give theirs per run)."""
        return RigSession(setup, self.open_transport, self.nodes, progress=progress, limits=limits,
                          grouped=True, io_link=self.io_link, plant_factory=plant_factory)

    def validation_plant(self, joints: list[JointControlParams], traj) -> PlantFactory:
        """The plant the validation trajectory runs on: the true arm, at rest at the start."""
        return default_plant_factory(paper_setup(self.true_plant, joints, traj))

    def run_experiments(self, plan: list[Experiment], prior: StudySetup, out: Path, seed: int, noise_nm: float,
                        progress: Progress) -> Path:
        """The identification experiments through the drives on this bus, the bus recorded into
        out/can.log (self.on_cycle before each period); returns the description's path."""
        out.mkdir(parents=True, exist_ok=True)
        log = out / "can.log"
        self.recorder.take()
        self._notifier.add_listener(self.recorder)
        try:
            desc: Description = run_plan(
                plan, self.true_plant, prior, lambda s: self.session(s, progress, BENCH_LIMITS | self.experiment_limits),
                log, seed=seed, noise_nm=noise_nm, progress=progress,
                on_cycle=self.on_cycle)
            # the last frames into the recorder: any frame after the plan's end (HEARTBEAT at 10 Hz)
            if not self.recorder.wait_past(time.time()):
                raise RigError("the bus recorder heard nothing for 2 s after the experiments")
        finally:
            self._notifier.remove_listener(self.recorder)
        canlog.write_log(log, self.recorder.take())
        return write_description(desc, out / "experiments.toml")

    def close(self) -> None:
        try:
            if self._notifier is not None:
                self._notifier.stop(timeout=1.0)
        finally:
            try:
                if self.drives is not None:
                    self.drives.close()
            finally:
                for b in self._buses:
                    b.shutdown()

    def __enter__(self) -> "SimulatedRobot":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
