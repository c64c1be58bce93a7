"""The dashboard's model and the simulated robot's trajectories, without a browser: a reader's
cursor and decimation of the history in order, one TRACE frame as one row with its step's link
angle, reference and error across the 16-bit index wrap, every trajectory the page offers on the
wire and at rest where passes join."""
from __future__ import annotations

import math
import random
import time

import can
import numpy as np
import pytest

from host.canbus import wire
from host.control.feedforward import compute_feedforward
from host.dashboard.live import History, LiveModel, RobotScale
from host.drive.sim import TRAJECTORIES, trajectory_for
from host.errors import ConfigError
from host.hil.session import quantized_setpoints, raw_setpoints
from host.loop.closed_loop import setpoints_for
from host.loop.runs import load_setup


def test_history_gives_each_reader_the_rows_after_its_cursor_decimated_in_order():
    h = History(capacity=1000)
    for k in range(1500):
        h.append(tuple([k] * 9))
    cur, cols = h.since(0)                      # fell behind: what is left, the newest 1000
    assert cur == 1500 and cols["k"][0] == 500 and cols["k"][-1] == 1499
    cur2, cols2 = h.since(1400, max_rows=30)    # 100 new rows to 30: every 4th, in order
    assert cur2 == 1500 and cols2["k"] == list(range(1400, 1500, 4))
    assert h.since(1500)[1]["k"] == []


def test_a_trace_is_one_row_with_its_steps_link_angle_reference_and_error_across_the_index_wrap():
    ch = f"dash-{random.random()}"
    bus = can.Bus(interface="virtual", channel=ch, receive_own_messages=False)
    tx = can.Bus(interface="virtual", channel=ch, receive_own_messages=False)
    model = LiveModel.open_network(bus, RobotScale({1: 16384}, 1e-3))
    ks = list(range(65530, 65545))          # across the 16-bit wrap of TRACE's index
    try:
        for k in ks:
            f = wire.encode(wire.Trace(enc_count=k % 100, tau_cmd_nm=1.0, cycle_index_lo=k & 0xFFFF,
                                       torsion_est_deg=0.125, pos_ref_rad=(k % 100) * 1e-3), 1)
            tx.send(can.Message(arbitration_id=f.can_id, data=f.data, is_fd=True, is_extended_id=False))
        deadline = time.monotonic() + 2.0
        while time.monotonic() < deadline and sum(h.appended for h in model.history.values()) < len(ks):
            model.pump()
            time.sleep(0.02)
        _, cols = model.history[1].since(0)
        k0 = cols["k"][0]
        assert [k - k0 for k in cols["k"]] == [k - ks[0] for k in ks]     # in order, no jump at the wrap
        for k, ref, q_hat, err in zip(ks, cols["ref_deg"], cols["q_hat_deg"], cols["err_deg"]):
            q = math.degrees(2 * math.pi * (k % 100) / 16384) - 0.125
            assert abs(q_hat - q) < 1e-9
            assert abs(ref - math.degrees((k % 100) * 1e-3)) < 1e-5       # Q24 of the wire
            assert abs(err - (ref - q_hat)) < 1e-9
    finally:
        model.close()
        tx.shutdown()


@pytest.mark.parametrize("robot", ["paper2link", "ur5"])
@pytest.mark.parametrize("name", TRAJECTORIES)
def test_every_trajectory_the_page_offers_fits_the_wire_and_its_passes_join_at_the_start_pose(robot, name):
    setup = load_setup(robot=robot)
    traj = trajectory_for(name, setup)
    ff = compute_feedforward(traj, setup.robot, setup.joints, setup.ts_s)
    raw = raw_setpoints(quantized_setpoints(setpoints_for("II.FF+PD+VS", ff)))   # ConfigError off the wire
    assert raw.shape[1] == len(setup.joints)
    # a pass starts and ends at the start pose with no velocity: passes run back to back
    assert np.allclose(ff.q_r[0], np.radians(setup.traj.p.start_deg)) and np.allclose(ff.q_r[-1], ff.q_r[0])
    assert np.abs(ff.dq_r[[0, -1]]).max() < 1e-9
    if name == "paper":
        # the sample a hold holds (SimRobot.select(None)): at rest in acceleration too, its
        # feed-forward the static one alone (the sine's first sample has its acceleration's)
        assert np.abs(ff.ddq_r[[0, -1]]).max() < 1e-9


def test_an_unknown_trajectory_is_refused_naming_the_choices():
    with pytest.raises(ConfigError, match="choose one of paper, step, sine"):
        trajectory_for("zigzag", load_setup())
