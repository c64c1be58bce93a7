"""The rig on an authenticated bus (issue 23), in memory: the drives' own node layer (VirtualDriver,
firmware/node) with keys, the master and the link sealing and checking through one HostAuth
(host/canbus/auth.py). The closed loop is the unauthenticated one bit for bit, and an attacker on
the same bus during the run (forged commands, the master's cycles replayed, a forged drive status)
changes nothing of it: every attack frame is counted where it arrives."""
from __future__ import annotations

import numpy as np
import pytest

from host.canbus import wire
from host.canbus.auth import HostAuth, Keyring
from host.canbus.transport import MemoryBus
from host.canbus.wire import DriverState, NmtCommand, ParamOp
from host.hil.session import RigSession, nodes_for, quantized_setpoints
from host.hil.virtual import VirtualDriver
from host.loop.closed_loop import setpoints_for

CONFIG, CYCLES = "II.FF+PD+VS", 400


def rig(setup, keys: Keyring | None, attacker_ids=None):
    bus = MemoryBus()
    nodes = nodes_for(len(setup.joints))
    drivers = [VirtualDriver(n, grouped=True, keys=keys) for n in nodes]
    for d in drivers:
        bus.attach(d)
    attacker = bus.endpoint(attacker_ids if attacker_ids is not None else [])
    session = RigSession(setup, bus.endpoint, progress=lambda s: None, grouped=True,
                         auth=HostAuth(keys) if keys is not None else None)
    session.configure()
    session.nmt(NmtCommand.START, DriverState.OPERATIONAL)
    return drivers, session, attacker


@pytest.fixture(scope="module")
def plain_run(setup, ff):
    _, session, _ = rig(setup, None)
    return session.run(CONFIG, ff, quantized_setpoints(setpoints_for(CONFIG, ff)), "lockstep", cycles=CYCLES)


def test_the_authenticated_closed_loop_is_the_unauthenticated_one_bit_for_bit(setup, ff, plain_run):
    keys = Keyring.generate(nodes_for(len(setup.joints)))
    drivers, session, _ = rig(setup, keys)
    run = session.run(CONFIG, ff, quantized_setpoints(setpoints_for(CONFIG, ff)), "lockstep", cycles=CYCLES)
    assert np.array_equal(run.result.q_rad, plain_run.result.q_rad)
    assert np.array_equal(run.result.tau_cmd_nm, plain_run.result.tau_cmd_nm)
    assert [d.node.auth_fails for d in drivers] == [0, 0] and not session.auth.rejected
    assert run.plant["torque_rejects"] == 0 and run.plant["emcy"] == []


def test_an_attacker_on_the_bus_during_the_run_changes_nothing_and_each_attack_is_counted(setup, ff, plain_run):
    nodes = nodes_for(len(setup.joints))
    keys = Keyring.generate(nodes)
    cycle_id = wire.can_id(wire.Cycle, 1)
    drivers, session, attacker = rig(setup, keys, attacker_ids=[cycle_id])
    recorded: list[bytes] = []
    sent = {"drive": 0, "host": 0}

    def attack(k: int) -> None:
        # what it heard of the master's cycles, replayed (the newest: a duplicate; the first: an old one)
        while (got := attacker.recv(0.0)) is not None:
            recorded.append(got[1])
        if k % 50 != 25 or not recorded:
            return
        for data in (recorded[-1], recorded[0]):
            attacker.send(cycle_id, data, True)
            sent["drive"] += 2                                  # both drives of group 1 check it
        for n in nodes:
            for f in (wire.encode(wire.Nmt(NmtCommand.STOP, n, secoc_fresh=k)),
                      wire.encode(wire.ParamRequest(ParamOp.WRITE, 2, 0, 1, secoc_fresh=k), n)):
                attacker.send(f.can_id, f.data, True)
                sent["drive"] += 1
            # the drive's status as anyone can make it: FAULT 310 with the public CRC, no key
            f = wire.encode(wire.Heartbeat(DriverState.FAULT, 310, k, 0, 1, secoc_fresh=10**6), n)
            attacker.send(f.can_id, f.data, True)
            sent["host"] += 1

    run = session.run(CONFIG, ff, quantized_setpoints(setpoints_for(CONFIG, ff)), "lockstep", cycles=CYCLES,
                      on_cycle=attack)
    assert np.array_equal(run.result.q_rad, plain_run.result.q_rad)
    assert np.array_equal(run.result.tau_cmd_nm, plain_run.result.tau_cmd_nm)
    assert all(d.state == DriverState.OPERATIONAL for d in drivers)
    # (rx_reject_count is no measure here: a MemoryBus gives a drive every frame, the others' answers too)
    assert [d.node.e2e_errors for d in drivers] == [0, 0]
    assert sum(d.node.auth_fails for d in drivers) == sent["drive"] > 0
    # the forged ones, and not one genuine HEARTBEAT
    assert sum(n for cid, n in session.auth.rejected.items()
               if wire.split_id(cid)[0] is wire.Heartbeat) == sent["host"] > 0
    # the drives reported it, at most once a second each (EMCY 206), and the run went on
    assert {e["code"] for e in run.plant["emcy"]} == {206}
