"""The rig's protocol without a bus: host/hil/session.py against the firmware's own node layer
(firmware/node through cffi, host/hil/virtual.py) on a MemoryBus. The same session code drives
joint_fw processes over SocketCAN in `make hil`; here nothing but the transport differs."""
from __future__ import annotations

import collections

import numpy as np
import pytest

from host.canbus.transport import MemoryBus
from host.canbus.wire import DriverState, NmtCommand
from host.control import fw
from host.control.fw import FixedJointController
from host.control.params import block_crc32
from host.errors import RigError
from host.canbus.wire import ParamOp
from host.hil.driver_link import DriverLink, NodeError
from host.hil.faults.injectors import Targeted
from host.hil.session import NODES, HilRunFailed, RigSession, quantized_setpoints
from host.hil.virtual import VirtualDriver
from host.loop.closed_loop import run_closed_loop, setpoints_for


def rig(setup, **driver_kw):
    bus = MemoryBus()
    drivers = [VirtualDriver(n, **driver_kw) for n in NODES]
    for d in drivers:
        bus.attach(d)
    return bus, drivers, RigSession(setup, bus.endpoint, NODES, progress=lambda s: None,
                                    grouped=bool(driver_kw.get("grouped")))


def test_drivers_out_of_the_box_are_configured_entirely_over_can_and_hold_what_was_written(setup):
    bus, drivers, session = rig(setup)
    # the factory block (control parameters 0) is not the block the rig means: it refuses to start it
    with pytest.raises(RigError, match="node 1: holds a parameter block with CRC-32 0x[0-9A-F]{8}, not the one meant"):
        session.nmt(NmtCommand.START, DriverState.OPERATIONAL)
    assert all(d.state == DriverState.PRE_OPERATIONAL for d in drivers)
    ffi, lib = fw.load_library()
    factory = ffi.new("jfw_params_t *")
    lib.jfw_params_defaults(factory)
    assert drivers[0].heartbeat_crc == block_crc32(fw.block_values(factory))
    assert session.configure() == len(NODES) * len(fw.C_PARAM_FIELDS)
    ffi, _ = fw.load_library()
    for d, jp in zip(drivers, setup.joints):
        block = fw.params_to_c(ffi, jp)
        assert [d.param(i) for i in range(len(fw.C_PARAM_FIELDS))] == [int(getattr(block, n)) for n in fw.C_PARAM_FIELDS]
    assert [d.heartbeat_crc for d in drivers] == [session.block_crc[n] for n in NODES]
    assert session.nmt(NmtCommand.START, DriverState.OPERATIONAL) == []
    assert all(d.state == DriverState.OPERATIONAL for d in drivers)


def lockstep_vs_loop(setup, ff, config: str, **driver_kw):
    """One configuration through the session's loop with the node layer behind the wire (layout
    1, or `grouped=True`), beside the in-process loop on the same setpoints: (run, reference)."""
    _, drivers, session = rig(setup, **driver_kw)
    session.configure()
    session.nmt(NmtCommand.START, DriverState.OPERATIONAL)
    sp = quantized_setpoints(setpoints_for(config, ff))
    run = session.run(config, ff, sp, "lockstep")
    ref = run_closed_loop(config, ff, setup.robot, setup.joints, controller_factory=FixedJointController,
                          setpoints=sp)
    assert run.result.t_s.size == ref.t_s.size == sp.pos_ref_rad.shape[0]
    assert np.array_equal(run.result.tau_cmd_nm, ref.tau_cmd_nm)
    assert np.array_equal(run.result.q_rad, ref.q_rad)
    assert run.plant["torque_rejects"] == 0 and run.plant["emcy"] == []
    assert session.nmt(NmtCommand.STOP, DriverState.PRE_OPERATIONAL) == []
    return run, ref


@pytest.mark.parametrize("config", ["I.full", "II.FF+PD+VS", "III.DOB"])   # III.DOB: mode 3 over the wire (issue 11)
def test_lockstep_through_the_node_layer_is_bit_identical_to_the_in_process_loop(setup, ff, config):
    """The whole trajectory: the session's loop with the drivers' node layer behind the wire gives
    the plant the same torques, bit for bit, as the in-process loop with the same C core."""
    run, ref = lockstep_vs_loop(setup, ff, config)
    # the telemetry rides in TORQUE at the wire's resolution (Q13 Nm, Q20 deg)
    assert np.abs(run.result.tau_obs_nm - ref.tau_obs_nm).max() <= 2.0 ** -13
    assert np.abs(run.result.torsion_est_deg - ref.torsion_est_deg).max() <= 2.0 ** -20


@pytest.mark.parametrize("config", ["I.full", "III.DOB"])
def test_layout_2_lockstep_is_bit_identical_and_its_telemetry_step_samples_are_the_loops_steps(setup, ff, config):
    """Layout 2 (CYCLE, TORQUE_SLIM): torques and plant states bit for bit; the step telemetry is
    what TELEMETRY_STEP carries at its rate (every 5 ms of the drivers' clock here), NaN between,
    each sample the in-process step's at the wire's resolution."""
    run, ref = lockstep_vs_loop(setup, ff, config, grouped=True, telemetry_period_us=5000)
    got = ~np.isnan(run.result.tau_obs_nm)
    assert got.sum(axis=0).min() >= 10 and not got.all()
    assert np.abs(run.result.tau_obs_nm[got] - ref.tau_obs_nm[got]).max() <= 2.0 ** -13
    assert np.abs(run.result.torsion_est_deg[got] - ref.torsion_est_deg[got]).max() <= 2.0 ** -20


@pytest.mark.parametrize("policy,k_fault", [(0, 303), (1, 304)], ids=["safety-first", "availability"])
def test_a_burst_beyond_the_e2e_budget_faults_one_node_once_and_the_rig_resets_it(setup, ff, policy, k_fault):
    """Three ENCODER frames of node 1 lost in a row: EMCY 320 from node 1 only, torque 0 from then
    on, one latched code (HEARTBEAT and EMCY agree); the session's STOP finds and resets it. Under
    safety-first the first frame after the loss trips (303); under availability the frame after it
    confirms the loss (304): a flood's junk frame with a lucky CRC must not trip a joint."""
    bus = MemoryBus()
    drivers = [VirtualDriver(n) for n in NODES]
    for d in drivers:
        bus.attach(d)
    session = RigSession(setup, bus.endpoint, NODES, progress=lambda s: None, limits={"e2e_policy": policy})
    session.configure()
    session.nmt(NmtCommand.START, DriverState.OPERATIONAL)
    sp = quantized_setpoints(setpoints_for("II.FF+PD+VS", ff))
    inj = Targeted("drop", "ENCODER", 1, ks=[300, 301, 302])
    run = session.run("II.FF+PD+VS", ff, sp, "lockstep", injector=inj, cycles=600)
    assert [(e["node"], e["code"], e["k"]) for e in run.plant["emcy"]] == [(1, 320, k_fault)]
    assert np.all(run.result.tau_cmd_nm[k_fault:, 0] == 0.0)
    assert np.any(run.result.tau_cmd_nm[k_fault + 1:, 1] != 0.0)
    assert drivers[0].state == DriverState.FAULT and drivers[0].error_code == 320
    assert drivers[1].state == DriverState.OPERATIONAL
    assert session.nmt(NmtCommand.STOP, DriverState.PRE_OPERATIONAL) == [{"node": 1, "error_code": 320}]
    assert [d.state for d in drivers] == [DriverState.PRE_OPERATIONAL] * 2


def test_a_driver_that_falls_silent_aborts_the_run_naming_it_with_what_was_measured(setup, ff):
    _, drivers, session = rig(setup)
    session.configure()
    session.nmt(NmtCommand.START, DriverState.OPERATIONAL)
    sp = quantized_setpoints(setpoints_for("I.full", ff))

    def on_cycle(k: int) -> None:
        if k == 120:
            drivers[1].silent = True

    with pytest.raises(HilRunFailed, match=r"cycle 120: no TORQUE from node\(s\) \[2\]") as e:
        session.run("I.full", ff, sp, "lockstep", cycles=400, on_cycle=on_cycle)
    assert e.value.partial.result.t_s.size == 120
    assert e.value.partial.frames_sent >= 120 * 5


def test_the_memory_bus_delivers_in_order_to_every_other_endpoint_through_its_filter():
    bus = MemoryBus(record=True)
    a, b, c = bus.endpoint(), bus.endpoint([0x181]), bus.endpoint([0x701])
    a.send(0x181, b"\x01", True)
    a.send(0x701, b"\x02", False)
    assert a.recv(0) is None                        # not to the sender itself
    assert (b.recv(0), b.recv(0)) == ((0x181, b"\x01"), None)
    assert c.recv(0) == (0x701, b"\x02")
    assert [f[0] for f in bus.frames] == [0x181, 0x701]
    c.close()
    a.send(0x701, b"\x03", False)                  # a closed endpoint gets nothing more
    assert c.queue == collections.deque() and b.recv(0) is None
    with pytest.raises(OSError):
        c.send(0x181, b"\x04", True)


def test_a_stored_block_survives_reset_node_and_an_unstored_write_does_not(setup):
    bus, drivers, session = rig(setup)
    session.configure()
    link_bus = bus.endpoint(DriverLink.rx_ids([1]))
    link = DriverLink(link_bus)
    kp = fw.C_PARAM_FIELDS.index("kp_nm_per_rad")
    assert link.param(1, ParamOp.STORE, 0) == session.block_crc[1]      # the value: the block's CRC-32
    link.param(1, ParamOp.WRITE, kp, 2_000_000)
    link.wait_block(1, block_crc32([2_000_000 if i == kp else v for i, v in enumerate(session.blocks[1])]))
    link.nmt(NmtCommand.RESET_NODE, 1)
    link.wait_state(1, DriverState.PRE_OPERATIONAL)
    link.wait_block(1, session.block_crc[1])                            # the stored block, not the write
    assert link.param(1, ParamOp.READ, kp) == session.blocks[1][kp]


def test_a_store_of_a_block_that_does_not_load_is_refused_and_the_stored_block_kept(setup):
    bus, drivers, session = rig(setup)            # out of the box: the factory block, unloadable
    link = DriverLink(bus.endpoint(DriverLink.rx_ids([2])))
    link.wait_state(2, DriverState.PRE_OPERATIONAL)
    with pytest.raises(NodeError, match="STORAGE_ERROR"):
        link.param(2, ParamOp.STORE, 0)
    em = link.wait_emcy(2)
    assert em.emcy_error_code == 106 and em.emcy_detail >> 16 == 1     # 0x10000 + the field that does not load
