"""The closed loop's drivers on a bus (host/hil/bus_drivers.py) against a scripted bus master (and I/O link) and
a scripted clock: what each period applies, when a node counts as lost, how the paced clock
counts late periods and restarts after a stall. No bus, no process."""
from __future__ import annotations

import numpy as np
import pytest

from host.errors import ConfigError, LoopAborted, RigError
from host.hil.io_link import IOLinkTimeout
from host.hil.bus_drivers import (PACED_REANCHOR_PERIODS, PACED_TORQUE_LOSS_S, Q_TAU_OBS, Q_TORQUE, Q_TORSION,
                                  LockstepBusDrivers, PacedBusDrivers, WallClockPacer, fill_step_telemetry)
from host.loop.closed_loop import RunResult


class Clock:
    def __init__(self) -> None:
        self.t = 100.0
        self.slept: list[float] = []

    def __call__(self) -> float:
        return self.t

    def sleep(self, s: float) -> None:
        self.slept.append(s)
        self.t += s


class ScriptedNode:
    """A BusMaster whose answers are scripted per period: torques[k] = {node: raw TORQUE tuple}."""

    def __init__(self, nodes, torques=None, timeout_at=None) -> None:
        self.nodes, self.torques, self.timeout_at = list(nodes), torques or {}, timeout_at
        self.grouped = False
        self.step_telemetry: dict[int, list[tuple[int, int, int, int]]] = {n: [] for n in self.nodes}
        self.last_torque: dict[int, tuple] = {}
        self.hb_time: dict[int, float] = {}
        self.sent: list[int] = []
        self.replied = True
        self.triggered = self.nodes

    def send_period(self, k, setpoints, sync=True, counts=None):
        self.sent.append(k)

    def poll_torques(self, k):
        got = self.torques.get(k, {})
        self.last_torque.update(got)
        return {n: t[2] for n, t in got.items()}

    def lockstep_cycle_raw(self, k, setpoints, timeout_s=1.0, counts=None):
        if k == self.timeout_at:
            raise TimeoutError(f"cycle {k}: no TORQUE from node(s) [2] within 1.0 s")
        self.sent.append(k)
        self.last_torque.update(self.torques[k])
        return [self.torques[k][n][2] for n in self.nodes]


def tq(tau_nm, obs_nm=0.0, torsion_deg=0.0, k=0):
    return (0, 0, round(tau_nm * Q_TORQUE), round(obs_nm * Q_TAU_OBS), round(torsion_deg * Q_TORSION), k, 0)


RAW = np.zeros((10, 2, 4), dtype=np.int64)


def rows(n=2):
    return np.zeros(n), np.zeros(n), np.zeros(n)


def test_paced_holds_the_last_torque_of_each_joint_until_a_new_one_arrives():
    clock = Clock()
    node = ScriptedNode([1, 2], {0: {1: tq(1.5, 2.0, 0.01), 2: tq(-3.0)}, 2: {2: tq(4.0)}})
    d = PacedBusDrivers(node, RAW, "x", clock=clock)
    applied = []
    for k in range(3):
        u, r, dt = rows()
        d.period(k, [0, 0], u, r, dt)
        applied.append(u.copy())
        clock.t += 0.001
    assert np.array_equal(np.array(applied), [[1.5, -3.0], [1.5, -3.0], [1.5, 4.0]])
    assert node.sent == [0, 1, 2]


def test_paced_a_node_silent_for_the_loss_time_aborts_naming_it_and_its_last_heartbeat():
    clock = Clock()
    node = ScriptedNode([1, 2], {0: {1: tq(1.0), 2: tq(1.0)}})
    node.hb_time[2] = clock.t
    d = PacedBusDrivers(node, RAW, "II.FF+PD+VS", clock=clock)
    d.period(0, [0, 0], *rows())
    clock.t += PACED_TORQUE_LOSS_S * 0.99
    d.period(1, [0, 0], *rows())               # not yet lost
    clock.t += PACED_TORQUE_LOSS_S * 0.02
    with pytest.raises(LoopAborted, match=r"II.FF\+PD\+VS: period 2: no TORQUE from node\(s\) \[1, 2\].*"
                                          r"node 1: none, node 2: 1.0 s ago"):
        d.period(2, [0, 0], *rows())


def test_paced_a_dead_driver_process_aborts_with_its_own_line():
    def dead():
        raise RigError("joint_fw node 2 (pid 7) exited with status -9\nlog tail")
    node = ScriptedNode([1, 2], {k: {1: tq(0.0), 2: tq(0.0)} for k in range(200)})
    d = PacedBusDrivers(node, RAW.repeat(20, axis=0), "x", check=dead, clock=Clock())
    with pytest.raises(LoopAborted, match=r"period 99: joint_fw node 2 \(pid 7\) exited with status -9$"):
        for k in range(200):                   # the processes are looked at every 100th period
            d.period(k, [0, 0], *rows())


class ScriptedLink:
    """The plant's side of an I/O link whose power stages drive `torques[k]` = {node: raw Q16}."""

    def __init__(self, torques) -> None:
        self.torques_by_k, self.held, self.published = torques, {}, []

    def publish(self, k, counts):
        self.published.append((k, dict(counts)))

    def torques(self, k, nodes, timeout_s=1.0):
        if k not in self.torques_by_k:
            raise IOLinkTimeout(f"cycle {k}: no IO_TORQUE from node(s) {list(nodes)}")
        self.held.update(self.torques_by_k[k])
        return [self.torques_by_k[k][n] for n in nodes]

    def poll(self):
        return dict(self.held)


def test_lockstep_with_an_io_link_applies_the_power_stages_torque_and_counts_a_mismatch():
    node = ScriptedNode([1, 2], {0: {1: tq(1.0), 2: tq(2.0)}, 1: {1: tq(1.0), 2: tq(2.0)}})
    link = ScriptedLink({0: {1: round(1.0 * Q_TORQUE), 2: round(2.0 * Q_TORQUE)},
                         1: {1: round(1.0 * Q_TORQUE), 2: round(-2.0 * Q_TORQUE)}})
    d = LockstepBusDrivers(node, RAW, 1e-3, "x", io_link=link)
    applied = []
    for k in range(2):
        u, r, dt = rows()
        d.period(k, [5, 6], u, r, dt)
        applied.append(u.copy())
    assert np.array_equal(np.array(applied), [[1.0, 2.0], [1.0, -2.0]])
    assert d.torque_mismatch == 1
    assert link.published == [(0, {1: 5, 2: 6}), (1, {1: 5, 2: 6})]     # the counts on the link


def test_lockstep_a_power_stage_silent_on_the_io_link_aborts_naming_the_node():
    node = ScriptedNode([1, 2], {0: {1: tq(0.0), 2: tq(0.0)}})
    d = LockstepBusDrivers(node, RAW, 1e-3, "II.FF+PD+VS", io_link=ScriptedLink({}))
    with pytest.raises(LoopAborted, match=r"II.FF\+PD\+VS: cycle 0: no IO_TORQUE from node\(s\) \[1, 2\]"):
        d.period(0, [0, 0], *rows())


def test_paced_with_an_io_link_applies_the_newest_torque_of_each_power_stage():
    clock = Clock()
    node = ScriptedNode([1, 2], {0: {1: tq(9.0), 2: tq(9.0)}})
    link = ScriptedLink({})
    d = PacedBusDrivers(node, RAW, "x", clock=clock, io_link=link)
    u, r, dt = rows()
    d.period(0, [0, 0], u, r, dt)
    assert np.array_equal(u, [0.0, 0.0])           # nothing on the link yet: the stages hold 0
    link.held = {1: round(0.5 * Q_TORQUE)}
    d.period(1, [0, 0], u, r, dt)
    assert np.array_equal(u, [0.5, 0.0])


def test_lockstep_applies_the_torque_of_the_period_and_books_the_telemetry_at_wire_resolution():
    node = ScriptedNode([1, 2], {0: {1: tq(2.5, -1.25, 0.001), 2: tq(-0.5, 3.0, -0.002)}})
    d = LockstepBusDrivers(node, RAW, 1e-3, "x")
    u, r, dt = rows()
    d.period(0, [0, 0], u, r, dt)
    assert list(u) == [2.5, -0.5] and list(r) == [-1.25, 3.0]
    assert np.allclose(dt, [0.001, -0.002], atol=2 ** -20, rtol=0)


def test_layout_2_leaves_the_step_telemetry_nan_and_fills_it_from_telemetry_step_at_its_steps():
    node = ScriptedNode([1, 2], {0: {1: tq(2.5, -1.25, 0.001), 2: tq(-0.5, 3.0, -0.002)}})
    node.grouped = True
    d = LockstepBusDrivers(node, RAW, 1e-3, "x")
    u, r, dt = rows()
    d.period(0, [0, 0], u, r, dt)
    assert list(u) == [2.5, -0.5] and np.isnan(r).all() and np.isnan(dt).all()
    n = 70000
    res = RunResult("x", *(np.zeros((n, 2)) for _ in range(10)))
    res.tau_obs_nm[:] = np.nan
    # (k it arrived in, k mod 2^16 of its step, tau_obs raw Q13, torsion raw Q20): a sample is
    # of the latest step at or before its arrival with that k_lo, the 16-bit wrap included
    node.step_telemetry = {1: [(5, 3, 8192, 1 << 20), (65540, 65535, -8192, 0)], 2: [(69000, 68999 & 0xFFFF, 4, 8)]}
    assert fill_step_telemetry(res, node) == 3
    assert res.tau_obs_nm[3, 0] == 8192 / Q_TAU_OBS and res.torsion_est_deg[3, 0] == 1.0
    assert res.tau_obs_nm[65535, 0] == -1.0 and res.tau_obs_nm[68999, 1] == 4 / Q_TAU_OBS
    assert np.isnan(res.tau_obs_nm).sum() == 2 * n - 3


def test_lockstep_a_timeout_aborts_and_names_a_dead_process():
    def dead():
        raise RigError("joint_fw node 2 (pid 9) exited with status 1\ntail")
    node = ScriptedNode([1, 2], {0: {1: tq(0), 2: tq(0)}}, timeout_at=1)
    d = LockstepBusDrivers(node, RAW, 1e-3, "I.full", check=dead)
    d.period(0, [0, 0], *rows())
    with pytest.raises(LoopAborted, match=r"I.full: cycle 1: no TORQUE.*; joint_fw node 2 \(pid 9\) exited"):
        d.period(1, [0, 0], *rows())


def test_one_node_drives_joint_one_and_the_plants_other_joint_gets_no_torque():
    node = ScriptedNode([1], {0: {1: tq(5.0)}})
    d = LockstepBusDrivers(node, RAW[:, :1], 1e-3, "hold")
    u, r, dt = rows(2)
    d.period(0, [0, 0], u, r, dt)
    assert list(u) == [5.0, 0.0]
    with pytest.raises(ConfigError, match="1 nodes for setpoints of 2 joints"):
        LockstepBusDrivers(node, RAW, 1e-3, "x")


def test_the_paced_clock_sleeps_to_each_deadline_counts_late_periods_and_restarts_after_a_stall():
    clock = Clock()
    p = WallClockPacer(1e-3, clock=clock, sleep=clock.sleep)
    p.start()
    t0 = clock.t
    clock.t += 0.0004
    p.wait(0)                                        # 0.6 ms early: sleeps to t0 + 1 ms
    assert clock.t == pytest.approx(t0 + 1e-3) and p.late == 0
    clock.t += 0.0015                                # period 1 ends 0.5 ms late
    p.wait(1)
    assert p.late == 1 and p.reanchored == 0 and len(clock.slept) == 1
    clock.t += (PACED_REANCHOR_PERIODS + 5) * 1e-3   # a stall: no burst to catch up
    p.wait(2)
    assert p.late == 2 and p.reanchored == 1
    clock.t += 0.0002
    p.wait(3)                                        # from the stall on, periods are 1 ms again
    assert clock.slept[-1] == pytest.approx(0.0008)
    assert p.extra() == {"plant_late_periods": 2, "plant_reanchored": 1,
                         "plant_late_max_s": pytest.approx((PACED_REANCHOR_PERIODS + 5) * 1e-3 - 0.0005)}
