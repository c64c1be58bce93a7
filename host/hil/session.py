"""The HIL rig's protocol, whatever carries it: drivers configured over CAN (every parameter written
and read back), NMT per configuration, and one configuration run through the closed loop
(host/loop/closed_loop.py) with the bus master and the plant (on the drives' I/O link, or encoder over CAN). The transport is injected (`open_transport(rx_ids)`), so
the same code runs on SocketCAN against joint_fw processes (host/hil/rig.py) and on a MemoryBus
against the drivers' own C node layer through cffi (host/hil/virtual.py, tests/test_rig_protocol.py).
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Callable, Mapping, Protocol, Sequence

import numpy as np

from host.canbus import dbc, wire
from host.canbus.auth import AuthTransport, HostAuth
from host.canbus.transport import Transport
from host.canbus.wire import DriverState, NmtCommand, ParamOp
from host.control import fw
from host.control.feedforward import FeedForward
from host.control.params import block_crc32
from host.errors import ConfigError, LoopAborted, RigError, SimulationError
from host.hil.bus_drivers import LockstepBusDrivers, PacedBusDrivers, WallClockPacer, fill_step_telemetry
from host.hil.driver_link import DriverLink, NodeError
from host.hil.master import TM_DEADLINE_MISSES, BusMaster
from host.loop.closed_loop import InProcessDrivers, RunResult, Setpoints, check_common_timing, run_loop
from host.loop.delay import compile_delay_line
from host.loop.runs import StudySetup
from sim_plant.plant import Plant


class HilPlant(Protocol):
    """What the HIL (the loop, the plant's counts and torques) needs of a plant with N joints,
    N = len(q_rad): what sim_plant's 2-link Plant offers, so an n-joint plant with the same
    methods drops in (`plant_factory`). Arrays have one entry per joint, in node order."""
    q_rad: np.ndarray
    theta_rad: np.ndarray
    torsion_deg: np.ndarray
    joint_torque_nm: np.ndarray

    def encoder_counts(self) -> np.ndarray: ...           # int, the count c_k each driver sees

    def advance(self, u_nm: np.ndarray, dt_s: float) -> None: ...   # integrate one period


PlantFactory = Callable[[np.ndarray], HilPlant]           # q0_rad -> the plant at rest there


def nodes_for(n_joints: int) -> tuple[int, ...]:
    """The node ids of n joints: node i drives joint i, from 1."""
    if not 1 <= n_joints <= wire.NODE_ID_MAX:
        raise ConfigError(f"{n_joints} joints: one bus has node ids 1..{wire.NODE_ID_MAX}")
    return tuple(range(1, n_joints + 1))


NODES = nodes_for(2)      # the paper's arm
Progress = Callable[[str], None]
OpenTransport = Callable[[Sequence[int] | None], Transport]
_SP = ("pos_ref_rad", "vel_ref_rad_s", "tau_ff_nm")     # Setpoints' fields = SETPOINT's signals


# ---------------------------------------------------------------------------------------------
# setpoints as the wire carries them (the SETPOINT frame's scales and ranges, from the DBC)

def quantized_setpoints(sp: Setpoints) -> Setpoints:
    """The setpoints rounded to the wire's resolution (the core's own Q formats, see the DBC), so
    the in-process loop gets exactly what a driver decodes from the bus."""
    def q(x: np.ndarray, sig: str) -> np.ndarray:
        lsb = dbc.lsb_per_unit("SETPOINT", sig)
        return np.round(x * lsb) / lsb            # round half to even, as cantools and wire.quantize
    return Setpoints(**{f: q(getattr(sp, f), f) for f in _SP}, mode=sp.mode)


def raw_setpoints(sp: Setpoints) -> np.ndarray:
    """[N, joints, 4] int64: (pos_ref Q24, vel_ref Q18, tau_ff Q16, mode) per sample and joint.
    ConfigError for a value outside the DBC's range."""
    n, nj = sp.pos_ref_rad.shape
    out = np.empty((n, nj, 4), dtype=np.int64)
    for col, f in enumerate(_SP):
        out[..., col] = np.round(getattr(sp, f) * dbc.lsb_per_unit("SETPOINT", f))
        lo, hi = dbc.raw_range("SETPOINT", f)
        if out[..., col].min() < lo or out[..., col].max() > hi:
            raise ConfigError(f"setpoints: {f} exceeds the DBC's range {dbc.physical_range('SETPOINT', f)}")
    out[..., 3] = int(sp.mode)
    return out


# ---------------------------------------------------------------------------------------------

@dataclass
class HilRun:
    result: RunResult
    cycles_per_s: float
    frames_sent: int
    frames_received: int
    plant: dict = dataclasses.field(default_factory=dict)   # the master's and the I/O link's view (rejects, EMCY...)


class HilRunFailed(RigError):
    """A run stopped before its end; `partial` is what was measured until then."""

    def __init__(self, message: str, partial: "HilRun | None" = None) -> None:
        super().__init__(message)
        self.partial = partial


def _plant_view(pnode: BusMaster, drivers=None, io_before: dict | None = None) -> dict:
    """The master's view of one run, and the I/O link's counters of this run (`io_before`: the
    link's view when the run began; the link lives across a session's runs)."""
    io = getattr(drivers, "io_link", None)
    extra = {}
    if io is not None:
        now, before = io.view(), io_before or {}
        extra = {"io_link": {k: v - before.get(k, 0) if isinstance(v, int) else v for k, v in now.items()},
                 # lockstep only: paced, the newest torque of each side is not one step's
                 "io_torque_mismatch": getattr(drivers, "torque_mismatch", None)}
    return {**extra, "torque_rejects": pnode.torque_rejects, "status_rejects": pnode.status_rejects,
            "tx_failed": pnode.tx_failed, "emcy": list(pnode.emcy),
            # the drivers' own timing during this run (TELEMETRY counts from NMT START)
            "driver_deadline_misses": {str(n): t[TM_DEADLINE_MISSES] for n, t in pnode.telemetry.items()},
            "driver_late_max_us": {str(n): v for n, v in pnode.late_max_us.items()},
            "heartbeat_state": {str(n): s for n, s in pnode.hb_state.items()},
            "heartbeat_error": {str(n): e for n, e in pnode.hb_error.items()}}


def _no_check() -> None:
    return None


def default_plant_factory(setup: StudySetup) -> PlantFactory:
    """The setup's arm (sim_plant's Plant) at rest at q0."""
    return lambda q0: Plant(setup.robot, q0_rad=q0)


def warm_plant(setup: StudySetup, make_plant: PlantFactory) -> None:
    """One period of a throwaway plant, and every value the loop reads of it (HilPlant), and the
    loop's delay line: compiles, or loads from numba's cache, every kernel a run of `setup` runs,
    so that its first period does not pay for it (UR5's joint torques are a kernel of their own)."""
    ts, _ = check_common_timing(setup.joints)
    compile_delay_line()
    zeros = np.zeros(len(setup.joints))
    plant = make_plant(zeros)
    plant.advance(zeros, ts)
    plant.encoder_counts()
    for name in ("q_rad", "theta_rad", "torsion_deg", "joint_torque_nm"):
        getattr(plant, name)


def in_process_reference(config: str, ff: FeedForward, setup: StudySetup, sp: Setpoints,
                         controller_factory: Callable, plant_factory: PlantFactory | None = None) -> RunResult:
    """The same configuration in this process (one controller per joint, the same plant): what a
    lockstep HIL run must equal bit for bit."""
    ts, delay = check_common_timing(setup.joints)
    make = plant_factory if plant_factory is not None else default_plant_factory(setup)
    drivers = InProcessDrivers([controller_factory(jp) for jp in setup.joints], sp)
    return run_loop(config, make(ff.q_r[0]), drivers, sp.pos_ref_rad.shape[0], ts, delay, ff.t_s, ff.q_r)


class RigSession:
    """The drivers of `nodes` (node i drives joint i) behind `open_transport`. `check()` raises
    RigError naming a driver process that died (nothing to check on a MemoryBus). `limits`: the
    limit/watchdog/policy fields that differ from the core's defaults (units as the names say).

    The block each driver must hold is known here (the joint's parameters and `limits`, in the
    micro-units the in-process core gets); its CRC-32 is what the driver's HEARTBEAT must report
    before every START, so a driver that lost what was written (a reset, a second host) is found
    before it runs, not after. `grouped`: the cyclic frames in layout 2 (the drivers must be
    started so too). `io_link`: the drives read their encoders on their boards through this plant
    I/O link (host/hil/io_link.py) and the control bus carries no count."""

    def __init__(self, setup: StudySetup, open_transport: OpenTransport, nodes: Sequence[int] | None = None,
                 check: Callable[[], None] = _no_check, progress: Progress = print,
                 timeouts_s: tuple[float, float] = (10.0, 2.0), limits: Mapping[str, float] | None = None,
                 mode: str = "lockstep", plant_factory: PlantFactory | None = None, grouped: bool = False,
                 io_link=None, auth: HostAuth | None = None) -> None:
        self.setup, self.check, self.progress = setup, check, progress
        # auth: the drives authenticate (issue 23); every transport of the session seals and checks
        # with it: one state (the drives' sessions, the request counts, the run) for the link and
        # the master alike
        self.auth = auth
        self.open_transport: OpenTransport = (open_transport if auth is None else
                                              (lambda ids: AuthTransport(open_transport(ids), auth)))
        self.grouped = grouped
        self.io_link = io_link      # the drives' plant I/O link (host/hil/io_link.py), None: counts on the bus
        self.nodes = tuple(nodes_for(len(setup.joints)) if nodes is None else nodes)[:len(setup.joints)]
        if len(self.nodes) != len(setup.joints):
            raise ConfigError(f"{len(setup.joints)} joints, {len(self.nodes)} nodes")
        self.make_plant = plant_factory if plant_factory is not None else default_plant_factory(setup)
        self.boot_timeout_s, self.nmt_timeout_s = timeouts_s
        ffi, _ = fw.load_library()
        # the drivers' own defaults for their timing mode under what is given (a paced node's watchdog)
        self.blocks = {node: fw.block_values(fw.params_to_c(ffi, jp, dict(limits or {}), node_mode=mode))
                       for node, jp in zip(self.nodes, setup.joints)}
        self.block_crc = {node: block_crc32(v) for node, v in self.blocks.items()}

    def _link_bus(self) -> Transport:
        return self.open_transport(DriverLink.rx_ids(self.nodes))

    def wait_booted(self, link: DriverLink | None = None) -> None:
        """Wait until every driver reports PRE_OPERATIONAL (booted, parameters writable)."""
        if link is None:
            with self._link_bus() as bus:
                self.wait_booted(DriverLink(bus))
            return
        for node in self.nodes:
            link.wait_state(node, DriverState.PRE_OPERATIONAL, timeout_s=self.boot_timeout_s, check=self.check)

    def configure(self) -> int:
        """Write every parameter of every driver over CAN, read it back, and see the block's CRC-32
        in the driver's HEARTBEAT; returns how many were written."""
        written = 0
        with self._link_bus() as bus:
            link = DriverLink(bus)
            self.wait_booted(link)
            for node, values in self.blocks.items():
                # the same micro-units the in-process core gets; the watchdog timeouts do not touch the step
                for index, value in enumerate(values):
                    got = link.param(node, ParamOp.WRITE, index, value)
                    back = link.param(node, ParamOp.READ, index)
                    if got != value or back != value:
                        raise RigError(f"node {node}: parameter {index} written {value}, holds {back}")
                    written += 1
                self._check_block(link, node)
        self.progress(f"configured {len(self.nodes)} drivers over CAN: {written} parameters written and read back")
        return written

    def nmt(self, command: NmtCommand, state: DriverState) -> list[dict]:
        """Send an NMT command to all drivers and wait for `state`. A driver found in FAULT instead
        is recorded (node, error code), reset (RESET_FAULT) and brought to `state`; the faults are
        returned."""
        faults = []
        t = self.nmt_timeout_s
        with self._link_bus() as bus:
            link = DriverLink(bus)
            if command == NmtCommand.START:
                for node in self.nodes:
                    self._check_block(link, node)
                # a cold numba cache compiles here (seconds), not after START, where the drivers'
                # SYNC watchdog (310, wall time) would count the compile as a lost bus
                warm_plant(self.setup, self.make_plant)
            # one per drive: a broadcast NMT cannot carry a MAC (each is one drive's key), and it
            # is what an unauthenticated drive takes the same way
            if command == NmtCommand.START and self.auth is not None:
                self.auth.new_run()          # a new run id: the cyclic frames of a run before do not verify
            for node in self.nodes:
                link.nmt(command, node)
            for node in self.nodes:
                try:
                    link.wait_state(node, state, timeout_s=t, check=self.check)
                except TimeoutError:
                    if link.state.get(node) != DriverState.FAULT:
                        raise
                    faults.append({"node": node, "error_code": link.last_error.get(node, 0)})
                    link.nmt(NmtCommand.RESET_FAULT, node)
                    link.wait_state(node, DriverState.PRE_OPERATIONAL, timeout_s=2.5 * t, check=self.check)
                    if state != DriverState.PRE_OPERATIONAL:
                        link.nmt(command, node)
                        link.wait_state(node, state, timeout_s=2.5 * t, check=self.check)
        return faults

    def _check_block(self, link: DriverLink, node: int) -> None:
        try:
            link.wait_block(node, self.block_crc[node], timeout_s=max(self.nmt_timeout_s, 0.5), check=self.check)
        except NodeError as e:
            raise RigError(f"{e}: the rig will not start a driver on parameters it did not write") from e

    def run(self, config: str, ff: FeedForward, sp: Setpoints, mode: str = "lockstep", injector=None,
            cycles: int | None = None, on_cycle: Callable[[int], None] | None = None,
            plant: Plant | None = None) -> HilRun:
        """One configuration through the closed loop with the bus master and the plant; `cycles` truncates it,
        `injector` (host/hil/faults) sits in the master's sender, `on_cycle(k)` runs before period k.
        `plant`: instead of the setup's arm at rest at q_r(0) (an identification's test bench);
        `ff` then gives only the time base and the reference recorded (t_s, q_r).
        A run that cannot go on raises HilRunFailed with what was measured until then."""
        raw = raw_setpoints(sp)
        n = sp.pos_ref_rad.shape[0] if cycles is None else min(sp.pos_ref_rad.shape[0], cycles)
        ts, delay = check_common_timing(self.setup.joints)
        plant = plant if plant is not None else self.make_plant(ff.q_r[0])
        io_before = None
        if self.io_link is not None:
            # what the power stages got before this run: the transitions' torque-off (BOOT, STOP),
            # whose cycle index (the drive's last step, 0 after a boot) could pass for this run's
            # first: taken now, held (started drives write no torque before their first step)
            self.io_link.poll()
            io_before = self.io_link.view()
        # the simulated robot's two roles: the bus master on the control bus, the plant on the
        # drives' I/O link (self.io_link; None: encoder over CAN, host/hil/master.py)
        pnode = BusMaster(self.open_transport(BusMaster.rx_ids(self.nodes, self.grouped)), self.nodes, injector=injector,
                          grouped=self.grouped)
        if mode == "lockstep":
            drivers, pacer = LockstepBusDrivers(pnode, raw, ts, config, self.check, io_link=self.io_link), None
            def report(k: int, total: int, wall: float) -> None:
                self.progress(f"  {config:<12} {k:5d}/{total} cycles  {k / wall:6.0f} cycles/s")
        else:
            drivers, pacer, delay = (PacedBusDrivers(pnode, raw, config, self.check, io_link=self.io_link),
                                     WallClockPacer(ts), 0)
            def report(k: int, total: int, wall: float) -> None:
                self.progress(f"  {config:<12} {k:5d}/{total} periods (paced, plant late {pacer.late} times)")
        try:
            try:
                result = run_loop(config, plant, drivers, n, ts, delay, ff.t_s, ff.q_r, pacer=pacer,
                                  progress=report, progress_every=1000, on_cycle=on_cycle)
            except LoopAborted as e:
                part = e.partial
                raise HilRunFailed(str(e), HilRun(part, part.t_s.size / max(part.wall_s, 1e-9), pnode.frames_sent,
                                                  pnode.frames_received, _plant_view(pnode, drivers, io_before))) from e
            except SimulationError as e:       # the plant diverged: a failed run, not a crash of the rig
                raise HilRunFailed(f"{config}: {e}") from e
            if mode != "lockstep":
                # Stop the drivers while the stream still runs: a paced driver whose frames stop
                # is right to fault (watchdog), and that is not what ending a run means.
                pnode.send_nmt(NmtCommand.STOP)
            if self.grouped and mode == "lockstep":
                # the last TELEMETRY_STEP frames waiting, placed at the steps they report (a paced
                # driver's step numbers are its own clock's: not placed)
                pnode.poll_torques(n)
                fill_step_telemetry(result, pnode)
        finally:
            pnode.close()
        return HilRun(result=result, cycles_per_s=n / result.wall_s, frames_sent=pnode.frames_sent,
                      frames_received=pnode.frames_received, plant=_plant_view(pnode, drivers, io_before))
