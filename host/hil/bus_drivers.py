"""The drivers of the closed loop (host/loop/closed_loop.py) when they are on a bus: one period of
the simulated robot, its two roles apart: the plant on the drives' plant I/O link (counts out,
the power stages' torque in: host/hil/io_link.py) and the bus master on the control bus
(host/hil/master.py); lockstep or paced, and the paced rig's wall clock.

Lockstep: the counts of k on the I/O link, SETPOINT(k) per joint and SYNC(k), the master waits
for every TORQUE(k), the plant takes every drive's IO_TORQUE(k) (the torque it applies; counted
in `torque_mismatch` where it differs from what TORQUE(k) reported); the loop applies the
actuation delay. Without an I/O link (encoder over CAN, host/hil/master.py) the counts go in the
master's cycle and the plant applies TORQUE(k). Layout 2: CYCLE(k) per group, then every TORQUE_SLIM(k); the step
telemetry (tau_obs, torsion) is not in the torque frame: its per-step traces are NaN but at the
steps a TELEMETRY_STEP reported (fill_step_telemetry, after the run). Paced: the drivers run on their own clocks; the plant publishes its counts and the master
sends its frames, the plant takes the newest torque per joint (IO_TORQUE, or TORQUE without a
link; held until the next) and the loop applies it at once (delay 0): the delay is the drivers'
and the bus's own.
"""
from __future__ import annotations

import time
from typing import Callable

import numpy as np

from host.errors import ConfigError, LoopAborted, RigError
from host.hil.io_link import IOLinkTimeout
from host.hil.master import Q_TAU_OBS, Q_TORQUE, Q_TORSION, BusMaster, DriverReply
from host.loop.closed_loop import RunResult

# Paced: a node whose TORQUE frames stop for this long (wall time; UML stalls up to ~0.2 s) is lost.
PACED_TORQUE_LOSS_S = 1.0
# Paced: a plant stalled for longer than this (UML does that for up to 0.2 s) resumes from now:
# physics does not catch up in a burst, which would look like a jump to the drivers.
PACED_REANCHOR_PERIODS = 10
Check = Callable[[], None]          # raises RigError naming a process that died


def _joints(pnode: BusMaster, raw_setpoints: np.ndarray) -> int:
    """One node per joint of the setpoints: node i drives joint i."""
    if raw_setpoints.shape[1] != len(pnode.nodes):
        raise ConfigError(f"{len(pnode.nodes)} nodes for setpoints of {raw_setpoints.shape[1]} joints")
    return len(pnode.nodes)


def _dead(check: Check | None) -> str | None:
    """The first line of what `check` raises, None while every process lives."""
    if check is None:
        return None
    try:
        check()
    except RigError as e:
        return str(e).splitlines()[0]
    return None


class LockstepBusDrivers:
    """Period k as one lockstep exchange on the bus; raw setpoints [N, joints, 4] int64
    (pos_ref Q24, vel_ref Q18, tau_ff Q16, mode). `io_link`: the plant's side of the drives' I/O
    link; None: encoder over CAN."""

    def __init__(self, pnode: BusMaster, raw_setpoints: np.ndarray, ts_s: float, config: str,
                 check: Check | None = None, io_link=None) -> None:
        self.pnode, self.ts_s, self.config, self.check, self.io_link = pnode, ts_s, config, check, io_link
        self.raw = np.asarray(raw_setpoints, dtype=np.int64)
        self.nj = _joints(pnode, raw_setpoints)
        self.torque_mismatch = 0     # periods where a power stage's torque differed from TORQUE(k)

    def period(self, k, counts, u_nm, tau_obs_nm, torsion_est_deg) -> None:
        pnode, io = self.pnode, self.io_link
        try:
            # one row as Python ints (~0.5 us; a generator per value was ~2.5 us). Not the whole run
            # converted up front: 40,000 ints allocated at once took up to 1.4 s inside UML, after
            # the drivers' START, and their SYNC watchdog (1 s) tripped
            if io is None:
                tq = pnode.lockstep_cycle_raw(k, self.raw[k].tolist(), counts=counts)
            else:
                io.publish(k, dict(zip(pnode.nodes, counts)))
                tq_bus = pnode.lockstep_cycle_raw(k, self.raw[k].tolist())
                if pnode.replied:
                    # the drives wrote their power stages before they answered: already waiting
                    tq = io.torques(k, pnode.nodes)
                elif pnode.triggered:
                    # a group's CYCLE lost: its drives hold their torque, the others stepped on k
                    got = dict(zip(pnode.triggered, io.torques(k, pnode.triggered)))
                    tq = [got[n] if n in got else io.held.get(n, 0) for n in pnode.nodes]
                else:
                    io.poll()
                    tq = [io.held.get(n, 0) for n in pnode.nodes]
                if pnode.triggered and tq != tq_bus:
                    self.torque_mismatch += 1
        except (TimeoutError, IOLinkTimeout) as e:
            dead = _dead(self.check)         # a dead driver is named with its log tail
            raise LoopAborted(f"{self.config}: {e}" + (f"; {dead}" if dead else "")) from e
        if not pnode.triggered:
            time.sleep(self.ts_s)            # no SYNC went out (injected): only the clock paces this period
        # rows of the plant's joints without a driver (a demo with one node) stay 0
        for j, v in enumerate(tq):
            u_nm[j] = v / Q_TORQUE
        if pnode.grouped:                    # TELEMETRY_STEP's samples fill these after the run
            tau_obs_nm[:self.nj] = np.nan
            torsion_est_deg[:self.nj] = np.nan
            return
        for j, node in enumerate(pnode.nodes):
            t = pnode.last_torque.get(node)
            if t is not None:
                r = DriverReply.of_torque(t)
                tau_obs_nm[j] = r.tau_obs_nm
                torsion_est_deg[j] = r.torsion_est_deg


def fill_step_telemetry(result: RunResult, pnode: BusMaster) -> int:
    """Layout 2: write each TELEMETRY_STEP's tau_obs and torsion into the run's traces at the step
    it reports (k_lo = k mod 2^16 of its step, which ran at or before the period it arrived in);
    returns the samples written."""
    written = 0
    n = result.tau_obs_nm.shape[0]
    for j, node in enumerate(pnode.nodes):
        for k_rx, k_lo, obs, tor in pnode.step_telemetry.get(node, ()):
            k = k_rx - ((k_rx - k_lo) & 0xFFFF)
            if 0 <= k < n:
                result.tau_obs_nm[k, j] = obs / Q_TAU_OBS
                result.torsion_est_deg[k, j] = tor / Q_TORSION
                written += 1
    return written


class PacedBusDrivers:
    """Period k on a paced bus: send, take what arrived, hold the last torque per joint. A node
    silent for PACED_TORQUE_LOSS_S (on the control bus), or a dead process, aborts the run naming
    it. `io_link`: the plant's side of the drives' I/O link (the torque applied is the newest
    IO_TORQUE); None: encoder over CAN."""

    def __init__(self, pnode: BusMaster, raw_setpoints: np.ndarray, config: str,
                 check: Check | None = None, clock: Callable[[], float] = time.monotonic,
                 io_link=None) -> None:
        self.pnode, self.raw, self.config, self.check, self.clock = pnode, raw_setpoints, config, check, clock
        self.io_link = io_link
        self.nj = _joints(pnode, raw_setpoints)
        self.u = np.zeros(self.nj)
        self.last_tq = {node: clock() for node in pnode.nodes}

    def period(self, k, counts, u_nm, tau_obs_nm, torsion_est_deg) -> None:
        pnode, io = self.pnode, self.io_link
        if io is not None:
            io.publish(k, dict(zip(pnode.nodes, counts)))
        # layout 2's CYCLE carries the setpoints: sent every period, the data of the paced drivers'
        # newest inputs (their steps run on their own clocks, not on it); layout 1 sends no SYNC
        pnode.send_period(k, [tuple(int(v) for v in self.raw[k, j]) for j in range(self.nj)],
                          sync=pnode.grouped, counts=counts if io is None else None)
        got = pnode.poll_torques(k)
        now = self.clock()
        if io is not None:
            io.poll()
        if pnode.grouped:
            # TORQUE_SLIM carries the command alone; a paced driver numbers its steps on its own
            # clock, so its TELEMETRY_STEP samples are not placed in the plant's periods: none
            tau_obs_nm[:self.nj] = np.nan
            torsion_est_deg[:self.nj] = np.nan
        for j, node in enumerate(pnode.nodes):
            if node in got:
                self.last_tq[node] = now
                if pnode.grouped:
                    self.u[j] = got[node] / Q_TORQUE
                else:
                    r = DriverReply.of_torque(pnode.last_torque[node])
                    self.u[j], tau_obs_nm[j], torsion_est_deg[j] = r.tau_cmd_nm, r.tau_obs_nm, r.torsion_est_deg
            if io is not None:
                self.u[j] = io.held.get(node, 0) / Q_TORQUE      # what the power stage drives
        u_nm[:self.nj] = self.u
        lost = [node for node in pnode.nodes if now - self.last_tq[node] > PACED_TORQUE_LOSS_S]
        dead = _dead(self.check) if lost or (k + 1) % 100 == 0 else None
        if lost or dead:
            parts = []
            if lost:
                ago = ", ".join(f"node {n}: {now - pnode.hb_time[n]:.1f} s ago" if n in pnode.hb_time
                                else f"node {n}: none" for n in lost)
                parts.append(f"no TORQUE from node(s) {lost} for {PACED_TORQUE_LOSS_S} s (last heartbeat {ago})")
            if dead:
                parts.append(dead)
            raise LoopAborted(f"{self.config}: period {k}: " + "; ".join(parts))


class WallClockPacer:
    """Period k ends at t0 + (k+1) Ts of the wall clock; a period that ends late is counted, and a
    stall longer than PACED_REANCHOR_PERIODS restarts the clock from now (`reanchored` counts it).
    The clock and the sleep are injected for tests."""

    def __init__(self, ts_s: float, clock: Callable[[], float] = time.perf_counter,
                 sleep: Callable[[float], None] = time.sleep) -> None:
        self.ts_s, self.clock, self.sleep = ts_s, clock, sleep
        self.late = self.reanchored = 0
        self.late_max_s = 0.0
        self.t0 = clock()

    def start(self) -> None:
        self.t0 = self.clock()

    def wait(self, k: int) -> None:
        wait = self.t0 + (k + 1) * self.ts_s - self.clock()
        if wait > 0:
            self.sleep(wait)
        else:
            self.late += 1
            self.late_max_s = max(self.late_max_s, -wait)
            if wait < -PACED_REANCHOR_PERIODS * self.ts_s:
                self.t0 -= wait
                self.reanchored += 1

    def extra(self) -> dict:
        return {"plant_late_periods": self.late, "plant_reanchored": self.reanchored,
                "plant_late_max_s": self.late_max_s}
