"""The HIL is generic in the joint count: N drivers (nodes 1..N), the plant node serving N joints,
any plant with the 2-link Plant's interface (host.hil.session.HilPlant). Here N = 4: two copies of
the paper's arm side by side as one 4-joint plant, each driver the firmware's own node layer on a
MemoryBus (host/hil/virtual.py); the lockstep run must equal the in-process loop on the same plant
bit for bit, as `make hil` does for the arm itself. And layout 2's faults on a MemoryBus: a lost
CYCLE frame is every joint of its group's lost SYNC, a stopped CYCLE stream every joint's."""
from __future__ import annotations

import dataclasses
import time

import numpy as np
import pytest

from host.canbus import wire
from host.canbus.transport import MemoryBus
from host.canbus.wire import DriverState, NmtCommand
from host.control.fw import FixedJointController
from host.control.feedforward import FeedForward
from host.errors import ConfigError
from host.hil.faults.injectors import StopStreams, Targeted
from host.hil.io_link import MemoryIoLink
from host.hil.session import HilRunFailed, RigSession, in_process_reference, nodes_for, quantized_setpoints
from host.hil.virtual import VirtualDriver
from host.loop.closed_loop import Setpoints, setpoints_for
from host.loop.runs import StudySetup
from sim_plant.plant import Plant


class ArmsSideBySide:
    """k independent 2-link arms as one plant of 2k joints (joint 2i, 2i+1 = arm i): a plant with N
    joints that is not the paper's arm, built from nothing but real plants."""

    def __init__(self, setup: StudySetup, q0_rad: np.ndarray) -> None:
        q0 = np.asarray(q0_rad).reshape(-1, 2)
        self.arms = [Plant(setup.robot, q0_rad=q) for q in q0]

    def _cat(self, name: str) -> np.ndarray:
        return np.concatenate([getattr(a, name) for a in self.arms])

    def advance(self, u_nm, dt_s: float) -> None:
        for a, u in zip(self.arms, np.asarray(u_nm).reshape(-1, 2)):
            a.advance(u, dt_s)

    def encoder_counts(self) -> np.ndarray:
        return np.concatenate([a.encoder_counts() for a in self.arms])

    q_rad = property(lambda self: self._cat("q_rad"))
    theta_rad = property(lambda self: self._cat("theta_rad"))
    torsion_deg = property(lambda self: self._cat("torsion_deg"))
    joint_torque_nm = property(lambda self: self._cat("joint_torque_nm"))


def tiled(x, k: int):
    return np.tile(x, (1, k)) if isinstance(x, np.ndarray) and x.ndim == 2 else x


def widen(setup: StudySetup, ff: FeedForward, sp: Setpoints, k: int):
    """The setup, feed-forward and setpoints of k arms tracking the same trajectory."""
    wide = dataclasses.replace(setup, joints=list(setup.joints) * k)
    wff = FeedForward(**{f.name: tiled(getattr(ff, f.name), k) for f in dataclasses.fields(ff)})
    wsp = Setpoints(**{f.name: tiled(getattr(sp, f.name), k) for f in dataclasses.fields(sp)})
    return wide, wff, wsp


def test_node_ids_of_n_joints_are_1_to_n_and_a_bus_has_127():
    assert nodes_for(1) == (1,) and nodes_for(6) == (1, 2, 3, 4, 5, 6)
    with pytest.raises(ConfigError):
        nodes_for(128)
    with pytest.raises(ConfigError):
        nodes_for(0)


@pytest.mark.parametrize("k,grouped", [(2, False), (1, True), (2, True), (3, True)],
                         ids=["4 joints layout 1", "2 joints layout 2", "4 joints layout 2 (a full group and one)",
                              "6 joints layout 2 (two full groups)"])
def test_n_joints_on_one_bus_are_bit_identical_to_the_in_process_loop(setup, ff, k, grouped):
    config, cycles = "II.FF+PD+VS", 1500
    sp = quantized_setpoints(setpoints_for(config, ff)).first(cycles)
    wide, wff, wsp = widen(setup, ff, sp, k)
    bus = MemoryBus()
    # TELEMETRY_STEP every 2 ms of the drivers' (wall) clock: samples even in a fast run
    drivers = [VirtualDriver(n, grouped=grouped, telemetry_period_us=2000) for n in nodes_for(len(wide.joints))]
    for d in drivers:
        bus.attach(d)
    def make(q0):
        return ArmsSideBySide(wide, q0)
    session = RigSession(wide, bus.endpoint, progress=lambda s: None, plant_factory=make, grouped=grouped)
    assert session.nodes == tuple(range(1, 2 * k + 1))
    session.configure()
    session.nmt(NmtCommand.START, DriverState.OPERATIONAL)
    run = session.run(config, wff, wsp, "lockstep")
    ref = in_process_reference(config, wff, wide, wsp, FixedJointController, make)
    assert run.result.tau_cmd_nm.shape == (cycles, 2 * k)
    assert np.array_equal(run.result.tau_cmd_nm, ref.tau_cmd_nm)
    assert np.array_equal(run.result.q_rad, ref.q_rad)
    # every arm tracks the same references from the same rest: all agree, and move
    for a in range(1, k):
        assert np.array_equal(run.result.q_rad[:, :2], run.result.q_rad[:, 2 * a:2 * a + 2])
    assert np.ptp(run.result.q_rad, axis=0).min() > 1e-3
    assert run.plant["torque_rejects"] == 0 and run.plant["emcy"] == []
    assert all(d.state == DriverState.OPERATIONAL for d in drivers)
    # what went on the wire: per period one CYCLE per group (layout 2) or SYNC + ENCODER and
    # SETPOINT per joint (layout 1), and a TORQUE (layout 2: TORQUE_SLIM) per joint
    groups = -(-2 * k // wire.group_size())
    assert run.frames_sent == cycles * (groups if grouped else 1 + 4 * k)
    assert run.frames_received == cycles * 2 * k
    if grouped:
        # the step telemetry: TELEMETRY_STEP's samples at their steps (at its period of the
        # drivers' clock), NaN between them; each sample is the in-process step's at the wire's
        # resolution
        got = ~np.isnan(run.result.tau_obs_nm)
        assert np.array_equal(got, ~np.isnan(run.result.torsion_est_deg))
        assert got.sum(axis=0).min() >= 2 and not got.all()
        assert np.abs(run.result.tau_obs_nm[got] - ref.tau_obs_nm[got]).max() <= 2.0 ** -13
        assert np.abs(run.result.torsion_est_deg[got] - ref.torsion_est_deg[got]).max() <= 2.0 ** -20
        assert np.abs(ref.tau_obs_nm[got]).max() > 0.01


def grouped_rig(setup, **session_kw):
    bus = MemoryBus()
    drivers = [VirtualDriver(n, grouped=True) for n in nodes_for(len(setup.joints))]
    for d in drivers:
        bus.attach(d)
    session = RigSession(setup, bus.endpoint, progress=lambda s: None, grouped=True, **session_kw)
    session.configure()
    session.nmt(NmtCommand.START, DriverState.OPERATIONAL)
    return drivers, session


def test_layout_2_a_single_lost_cycle_frame_is_bridged_for_every_joint_of_its_group(setup, ff):
    drivers, session = grouped_rig(setup)
    sp = quantized_setpoints(setpoints_for("II.FF+PD+VS", ff))
    inj = Targeted("drop", "CYCLE", 1, ks=[300])
    run = session.run("II.FF+PD+VS", ff, sp, "lockstep", injector=inj, cycles=600)
    assert run.plant["emcy"] == [] and inj.dropped == 1
    assert all(d.state == DriverState.OPERATIONAL for d in drivers)
    # the frame was both joints' SYNC: no driver stepped at 300 (the plant held the last torques,
    # as a drive's latched command), and the CYCLE of 301 was accepted after the one lost
    assert np.array_equal(run.result.tau_cmd_nm[300], run.result.tau_cmd_nm[299])
    assert not np.array_equal(run.result.tau_cmd_nm[301], run.result.tau_cmd_nm[300])
    assert [d.node.sync_k for d in drivers] == [599, 599]
    assert [d.node.deadline_misses for d in drivers] == [0, 0]


def test_layout_2_a_burst_of_lost_cycle_frames_is_a_burst_of_lost_syncs_for_the_whole_group(setup, ff):
    """Availability (the default): three CYCLEs of group 1 lost in a row are three lost SYNCs of
    every driver of the group (layout 1's SYNC burst): the next CYCLE's counter jump is beyond the
    E2E budget, so no driver steps on it (held as unconfirmed, e2e_error_count 1; the frame after
    would confirm the loss, 320) and the lockstep plant waiting on TORQUE_SLIM(303) fails the run
    naming both nodes, with what was measured until then."""
    drivers, session = grouped_rig(setup)
    sp = quantized_setpoints(setpoints_for("II.FF+PD+VS", ff))
    inj = Targeted("drop", "CYCLE", 1, ks=[300, 301, 302])
    with pytest.raises(HilRunFailed, match=r"cycle 303: no TORQUE from node\(s\) \[1, 2\]") as e:
        session.run("II.FF+PD+VS", ff, sp, "lockstep", injector=inj, cycles=600)
    assert e.value.partial.result.t_s.size == 303 and inj.dropped == 3
    assert [d.node.e2e_errors for d in drivers] == [1, 1]
    assert [d.node.sync_k for d in drivers] == [299, 299]
    assert all(d.state == DriverState.OPERATIONAL for d in drivers)


def test_layout_2_a_stopped_cycle_stream_stops_the_group_by_its_watchdog(setup, ff):
    """No CYCLE from period 200 on: every driver of the group trips 310 (SYNC absent) at its
    timeout in wall time (50 periods here), as a stopped SYNC does in layout 1."""
    drivers, session = grouped_rig(setup, limits={"wd_sync_timeout_periods": 50})
    sp = quantized_setpoints(setpoints_for("II.FF+PD+VS", ff))
    inj = StopStreams(200, ["CYCLE"])
    run = session.run("II.FF+PD+VS", ff, sp, "lockstep", injector=inj, cycles=201)
    assert run.result.t_s.size == 201 and inj.dropped == 1
    deadline = time.monotonic() + 2.0
    while time.monotonic() < deadline and any(d.state != DriverState.FAULT for d in drivers):
        for d in drivers:
            d.poll()
        time.sleep(0.01)
    assert [d.error_code for d in drivers] == [310, 310]


class _AnswersInFlight:
    """A control bus whose answers are still in flight when the master polls without waiting, as
    on a socket (on a MemoryBus the drives answer inside send): recv(0) finds nothing."""

    def __init__(self, inner) -> None:
        self.inner = inner

    def send(self, can_id, data, fd):
        self.inner.send(can_id, data, fd)

    def recv(self, timeout_s):
        return None if timeout_s == 0 else self.inner.recv(timeout_s)

    def close(self):
        self.inner.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


@pytest.mark.parametrize("in_flight", [False, True], ids=["answers in at once", "answers in flight"])
@pytest.mark.parametrize("board", [False, True], ids=["encoder over CAN", "encoders on the boards"])
def test_layout_2_a_lost_cycle_of_one_group_holds_that_group_and_the_others_get_their_own_step(setup, ff, board,
                                                                                               in_flight):
    """4 joints, groups {1, 2, 3} and {4}: group 2's CYCLE(300) is lost. Node 4 did not step and
    its power stage holds k-1's torque; nodes 1-3 stepped on k = 300, and the plant applies their
    torque of 300, the in-process loop's: never their k-1's because their answers were not yet in
    (in flight), and no timeout because they were (a MemoryBus answers inside send)."""
    config, cycles, lost = "II.FF+PD+VS", 400, 300
    sp = quantized_setpoints(setpoints_for(config, ff)).first(cycles)
    wide, wff, wsp = widen(setup, ff, sp, 2)
    bus = MemoryBus()
    link = MemoryIoLink() if board else None
    drivers = [VirtualDriver(n, grouped=True, board=link.board(n) if board else None) for n in nodes_for(4)]
    for d in drivers:
        bus.attach(d)
    def make(q0):
        return ArmsSideBySide(wide, q0)
    wrap = _AnswersInFlight if in_flight else (lambda ep: ep)
    session = RigSession(wide, lambda ids: wrap(bus.endpoint(ids)), progress=lambda s: None,
                         plant_factory=make, grouped=True, io_link=link)
    session.configure()
    session.nmt(NmtCommand.START, DriverState.OPERATIONAL)
    inj = Targeted("drop", "CYCLE", 2, ks=[lost])
    run = session.run(config, wff, wsp, "lockstep", injector=inj)
    ref = in_process_reference(config, wff, wide, wsp, FixedJointController, make)
    tau = run.result.tau_cmd_nm
    assert inj.dropped == 1 and run.plant["emcy"] == []
    assert np.array_equal(tau[:lost], ref.tau_cmd_nm[:lost])
    assert np.array_equal(tau[lost, :3], ref.tau_cmd_nm[lost, :3])     # their own step of 300
    assert tau[lost, 3] == tau[lost - 1, 3] != ref.tau_cmd_nm[lost, 3]  # node 4 held
    assert [d.node.sync_k for d in drivers] == [cycles - 1] * 4
