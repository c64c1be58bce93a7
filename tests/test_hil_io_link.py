"""The robot's bus as a robot has it, in memory: each drive reads its encoder on its own board
through the plant I/O link (host/hil/io_link.py) and the plant applies the torque its power stage
got there; the control bus carries the master's cycle and the drives' answers only. The lockstep run stays bit for bit the in-process loop, in both
layouts; the link's loss trips the encoder watchdog as a lost ENCODER stream does."""
from __future__ import annotations

import numpy as np
import pytest

from host.canbus import wire
from host.canbus.transport import MemoryBus
from host.canbus.wire import DriverState, NmtCommand
from host.control.fw import FixedJointController
from host.hil.io_link import IOLinkTimeout, MemoryIoLink, SocketIoLink, io_can_id, io_database, pack_io
from host.hil.session import RigSession, in_process_reference, nodes_for, quantized_setpoints
from host.hil.virtual import VirtualDriver
from host.loop.closed_loop import setpoints_for

CYCLES = 800        # through the rise of Fig. 6's trajectory (t < 1.1 s)


def _session(setup, grouped: bool, link: MemoryIoLink):
    bus = MemoryBus(record=True)
    nodes = nodes_for(len(setup.joints))
    drivers = [VirtualDriver(n, grouped=grouped, board=link.board(n)) for n in nodes]
    for d in drivers:
        bus.attach(d)
    s = RigSession(setup, bus.endpoint, nodes, progress=lambda m: None, grouped=grouped, io_link=link)
    s.configure()
    s.nmt(NmtCommand.START, DriverState.OPERATIONAL)
    return bus, drivers, s


@pytest.mark.parametrize("grouped", [False, True], ids=["layout1", "layout2"])
def test_a_run_with_the_encoders_on_the_boards_is_the_in_process_loop_bit_for_bit(setup, ff, grouped):
    link = MemoryIoLink()
    bus, drivers, session = _session(setup, grouped, link)
    config = "II.FF+PD+VS"
    sp = quantized_setpoints(setpoints_for(config, ff)).first(CYCLES)
    run = session.run(config, ff, sp, "lockstep")
    ref = in_process_reference(config, ff, setup, sp, FixedJointController)
    assert np.array_equal(run.result.tau_cmd_nm, ref.tau_cmd_nm)
    assert np.array_equal(run.result.q_rad, ref.q_rad)
    assert run.plant["io_torque_mismatch"] == 0        # the power stages got what TORQUE reported
    # the control bus carried no count: no ENCODER frame, every CYCLE's enc_valid clear
    sent = [wire.split_id(cid)[0].DBC_NAME for cid, _, _ in bus.frames]
    assert "ENCODER" not in sent
    cycles = [wire.decode(cid, d)[1] for cid, d, _ in bus.frames if wire.split_id(cid)[0].DBC_NAME == "CYCLE"]
    assert (len(cycles) == CYCLES) == grouped and all(int(m.enc_valid) == 0 for m in cycles)
    # every step read its board and wrote the torque the bus's TORQUE carried
    assert link.lost == 0 and link.reads == CYCLES * len(drivers)
    for i, n in enumerate(session.nodes):
        k, tau = link.torques_written[n]
        assert k == CYCLES - 1 and tau == round(run.result.tau_cmd_nm[-1, i] * 65536)


class _OffByOneLsb(MemoryIoLink):
    """A power stage that drives 1 LSB (2^-16 N m) more than it was told: a plant that took its
    torque from the bus's TORQUE instead of the link would not see it."""

    def torques(self, k, nodes, timeout_s=1.0):
        return [t + 1 for t in super().torques(k, nodes, timeout_s)]


def test_the_plant_applies_the_torque_of_the_power_stage_not_the_one_the_bus_reports(setup, ff):
    link = _OffByOneLsb()
    bus, drivers, session = _session(setup, True, link)
    config = "II.FF+PD+VS"
    sp = quantized_setpoints(setpoints_for(config, ff)).first(200)
    run = session.run(config, ff, sp, "lockstep")
    ref = in_process_reference(config, ff, setup, sp, FixedJointController)
    # every period applied the link's torque, and every period's differed from TORQUE(k)'s
    assert run.plant["io_torque_mismatch"] == 200
    # the first period's inputs are the reference's: its torque is the reference's + 1 LSB exactly
    assert np.array_equal(run.result.tau_cmd_nm[0], ref.tau_cmd_nm[0] + 2.0**-16)


def test_a_drive_whose_io_link_goes_silent_faults_on_its_encoder_watchdog(setup, ff):
    stop_at = 300
    link = MemoryIoLink(drop=lambda node, k: node == 2 and k >= stop_at)
    bus, drivers, session = _session(setup, False, link)
    sp = quantized_setpoints(setpoints_for("I.full", ff)).first(stop_at + 40)
    run = session.run("I.full", ff, sp, "lockstep")
    codes = [(e["node"], e["code"]) for e in run.plant["emcy"]]
    assert codes == [(2, 311)]
    k_fault = next(e["k"] for e in run.plant["emcy"] if e["code"] == 311)
    wd = int(drivers[1].node.params.wd_encoder_timeout_periods) // 1_000_000     # the block's, in periods
    assert stop_at < k_fault <= stop_at + wd + 1
    assert drivers[1].state == DriverState.FAULT and drivers[0].state == DriverState.OPERATIONAL
    assert np.all(run.result.tau_cmd_nm[k_fault + 1:, 1] == 0.0)     # safe torque off from then on
    assert link.torques_written[2][1] == 0                                   # on the drive's power stage too


class _LinkBus:
    """The I/O link's socket, scripted: what recv_many returns in turn; what was sent."""

    def __init__(self, batches) -> None:
        self.batches, self.sent = list(batches), []

    def send_many(self, frames, fd=False):
        self.sent += frames
        return len(frames)

    def recv_many(self, max_n, timeout_s):
        return self.batches.pop(0) if self.batches else []

    def close(self):
        pass


def _tq(node, tau, k):
    return io_can_id("IO_TORQUE", node), pack_io(tau, k)


def test_the_socket_link_applies_the_first_torque_of_the_cycle_and_holds_a_later_torque_off():
    """A drive that faults after its step writes its torque-off with the same cycle: the step's
    torque is the period's, the torque-off is held from the next on; a frame of an older cycle
    (a transition's, before the run) is never taken for this one."""
    bus = _LinkBus([[_tq(1, 99, 6), _tq(1, 500, 7)], [_tq(2, -300, 7), _tq(1, 0, 7)]])
    link = SocketIoLink("vcan1", [1, 2], bus=bus)
    link.publish(7, {1: 10, 2: -20})
    assert bus.sent == [(io_can_id("IO_ENCODER", 1), pack_io(10, 7)), (io_can_id("IO_ENCODER", 2), pack_io(-20, 7))]
    assert link.torques(7, [1, 2]) == [500, -300]
    assert link.held == {1: 0, 2: -300} and link.torques_taken == 2


def test_the_socket_link_names_the_silent_power_stage_and_refuses_a_short_frame():
    bus = _LinkBus([[(io_can_id("IO_TORQUE", 1), b"\x01\x02")], [_tq(1, 5, 3)]])
    link = SocketIoLink("vcan1", [1, 2], bus=bus)
    with pytest.raises(IOLinkTimeout, match=r"cycle 3: no IO_TORQUE from node\(s\) \[2\] on the plant I/O link vcan1"):
        link.torques(3, [1, 2], timeout_s=0.01)
    assert link.torque_rejects == 1 and link.held[1] == 5


def test_the_memory_link_applies_the_first_torque_of_the_cycle_as_the_socket_link_does():
    link = MemoryIoLink()
    board = link.board(1)
    board.torque_write(4, 700)
    board.torque_write(4, 0)                 # the transition's torque-off after the step
    assert link.torques(4, [1]) == [700] and link.held == {1: 0}


@pytest.mark.parametrize("name", ["IO_ENCODER", "IO_TORQUE"])
@pytest.mark.parametrize("value, k", [(0, 0), (-5, 7), (2**31 - 1, 2**32 - 1), (-(2**31), 123456)])
def test_the_io_links_frames_are_the_dbcs_byte_for_byte(name, value, k):
    """plant_io.dbc is the one description of the link: the plant's struct packing (its hot path)
    holds to cantools' encoding of it (the C port's pack/unpack is cantools' own generated code;
    the on_bus runs hold the two ends together)."""
    msg = io_database().get_message_by_name(name)
    sig = "enc_count" if name == "IO_ENCODER" else "tau_cmd_nm"
    phys = value if name == "IO_ENCODER" else value * msg.get_signal_by_name(sig).scale
    assert pack_io(value, k) == msg.encode({sig: phys, "cycle_index": k}, scaling=True, strict=False)
    assert msg.length == 8 and not msg.is_fd
    assert io_can_id(name, 3) == msg.frame_id + 3
