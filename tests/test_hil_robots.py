"""`make hil ROBOT=...` (issue 13 item 5): the HIL of a URDF arm, one driver per joint. Here the
drivers are the firmware's own node layer through cffi on a MemoryBus (host/hil/virtual.py), the
plant is the robot's (sim_plant.plant), the references and the feed-forward are the robot's; the
lockstep run must equal the in-process loop on a plant of the same robot bit for bit, as the
paper's arm does in `make hil`. The UML run of the same code is `make hil ROBOT=ur5`."""
from __future__ import annotations

import numpy as np
import pytest

from host.canbus.transport import MemoryBus
from host.canbus.wire import DriverState, NmtCommand
from host.control.fw import FixedJointController
from host.hil.session import RigSession, default_plant_factory, in_process_reference, nodes_for, quantized_setpoints
from host.hil.virtual import VirtualDriver
from host.loop.closed_loop import setpoints_for
from host.loop.runs import feedforward_for, load_setup
from tests.exclusive import cpu_heavy


@pytest.mark.parametrize("config", ["I.full", "II.FF+PD+VS"])
def test_ur5_over_the_node_layer_is_bit_identical_to_the_in_process_loop(config):
    """Six drivers, nodes 1..6, on one bus with UR5's plant: the torques and the link angles of
    every period equal the in-process loop's, and every joint moves."""
    cycles = 1200                                   # through the rise (t < 1.1 s) into the hold
    with cpu_heavy():
        setup = load_setup(robot="ur5")
        ff, make_plant = feedforward_for(setup), default_plant_factory(setup)
        nodes = nodes_for(len(setup.joints))
        assert nodes == (1, 2, 3, 4, 5, 6)
        bus = MemoryBus()
        drivers = [VirtualDriver(n) for n in nodes]
        for d in drivers:
            bus.attach(d)
        session = RigSession(setup, bus.endpoint, progress=lambda s: None, plant_factory=make_plant)
        session.configure()
        session.nmt(NmtCommand.START, DriverState.OPERATIONAL)
        sp = quantized_setpoints(setpoints_for(config, ff)).first(cycles)
        run = session.run(config, ff, sp, "lockstep")
        ref = in_process_reference(config, ff, setup, sp, FixedJointController, make_plant)
    assert run.result.tau_cmd_nm.shape == (cycles, 6)
    assert np.array_equal(run.result.tau_cmd_nm, ref.tau_cmd_nm)
    assert np.array_equal(run.result.q_rad, ref.q_rad)
    assert np.ptp(run.result.q_rad, axis=0).min() > 0.1          # every joint on its way to +90 deg
    assert run.plant["torque_rejects"] == 0 and run.plant["emcy"] == []
    assert all(d.state == DriverState.OPERATIONAL for d in drivers)
