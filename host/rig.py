"""The HIL rig, `make hil`: joint_fw processes and the Python plant on one CAN bus.

One command brings the bus up (host/bus.py: an existing vcan, one created on this kernel, or User
Mode Linux where the kernel has no CAN), re-runs itself on that bus, starts one joint_fw per joint,
configures them over CAN (every parameter written and read back), streams the setpoints, runs the
plant, records every frame in candump's log format, and tears everything down (host/procs.py: no orphan, even
on Ctrl-C or a failure). Each configuration is also run in-process with the same fixed-point core
(through cffi) and the same wire quantization, so the HIL result can be checked bit for bit.

Lockstep (default): the plant sends ENCODER(k) and the host SETPOINT(k) per joint, then SYNC(k);
each driver runs one step and answers TORQUE(k) (ARCHITECTURE.md, timing). Paced: the drivers run
on their own 1 kHz clocks on the latest frames and the plant on its own, as on a real rig.

Watchdogs (issue 5): the rig writes the timeouts with the other parameters (watchdog_limits): a
lockstep driver supervises SYNC in wall time and UML stalls for up to ~0.2 s, so lockstep gets
2000 periods; paced drivers get 50 for ENCODER/SETPOINT (the Python plant's jitter in UML).

Failures: a driver that stops answering (no TORQUE(k) within 1 s in lockstep, none for
PACED_TORQUE_LOSS_S in paced, or its process gone) fails the run with a reason naming the node;
every process is stopped, the CAN log is flushed, metrics.json holds what was measured until then
plus "failed": the reason, and `make hil` exits non-zero with that reason on one line. Driver
faults (EMCY, torque 0) do not stop a run: they are recorded and reset between configurations.
Fault injection on this path: host/faults.py.
"""
from __future__ import annotations

import collections
import dataclasses
import json
import os
import signal
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Sequence

import numpy as np

from host import wire
from host.errors import BusError, ConfigError, RigError
from host.feedforward import FeedForward
from host.procs import ProcessGroup
from host.simulate import CONFIGS, MAIN_CONFIGS, Recorder, RunResult, Setpoints, run_closed_loop, setpoints_for
from host.study import StudySetup, feedforward_for, load_setup, run_metrics

REPO = Path(__file__).resolve().parent.parent
JOINT_FW = REPO / "firmware" / "build" / "linux" / "joint_fw"
NODES = (1, 2)
BITRATE = "CAN FD, 1 Mbit/s arbitration, 5 Mbit/s data (BRS)"
CANDUMP_RCVBUF_BYTES = 8 << 20
CAN_LOG = REPO / "firmware" / "build" / "linux" / "can_log"
LOGGER = "can logger"
PACED_REANCHOR_PERIODS = 10
Q24, Q18, Q16 = 1 << 24, 1 << 18, 1 << 16
Progress = Callable[[str], None]


# ---------------------------------------------------------------------------------------------
# setpoints as the wire carries them

def quantized_setpoints(sp: Setpoints) -> Setpoints:
    """The setpoints rounded to the wire's resolution (the core's own Q formats, see the DBC), so
    the in-process loop gets exactly what a driver decodes from the bus."""
    def q(x: np.ndarray, lsb: float) -> np.ndarray:
        return np.round(x * lsb) / lsb            # round half to even, as cantools and wire.quantize
    return Setpoints(pos_ref_rad=q(sp.pos_ref_rad, Q24), vel_ref_rad_s=q(sp.vel_ref_rad_s, Q18),
                     tau_ff_nm=q(sp.tau_ff_nm, Q16), mode=sp.mode)


def raw_setpoints(sp: Setpoints) -> np.ndarray:
    """[N, joints, 4] int64: (pos_ref Q24, vel_ref Q18, tau_ff Q16, mode) per sample and joint."""
    n, nj = sp.pos_ref_rad.shape
    out = np.empty((n, nj, 4), dtype=np.int64)
    out[..., 0] = np.round(sp.pos_ref_rad * Q24)
    out[..., 1] = np.round(sp.vel_ref_rad_s * Q18)
    out[..., 2] = np.round(sp.tau_ff_nm * Q16)
    out[..., 3] = int(sp.mode)
    for name, col, lim in (("pos_ref_rad", 0, 6.3 * Q24), ("vel_ref_rad_s", 1, 20 * Q18), ("tau_ff_nm", 2, 400 * Q16)):
        if np.abs(out[..., col]).max() > lim:
            raise ConfigError(f"setpoints: {name} exceeds the DBC's range (+-{lim / (Q24, Q18, Q16)[col]:g})")
    return out


# ---------------------------------------------------------------------------------------------
# one configuration over the bus

@dataclass
class HilRun:
    result: RunResult
    cycles_per_s: float
    frames_sent: int
    frames_received: int
    plant: dict = dataclasses.field(default_factory=dict)   # the plant node's view (rejects, EMCY...)


class HilRunFailed(RigError):
    """A run stopped before its end; `partial` is what was measured until then."""

    def __init__(self, message: str, partial: "HilRun | None" = None) -> None:
        super().__init__(message)
        self.partial = partial


# Paced: a node whose TORQUE frames stop for this long (wall time; UML stalls up to ~0.2 s) is lost.
PACED_TORQUE_LOSS_S = 1.0
# Paced: the drivers tick their watchdog on their own clock while the Python plant sends on its
# own, which inside UML is late by tens of periods now and then (measured: up to ~40 in a 5 s run);
# 50 periods keep such a run from faulting spuriously. A drive with a real-time host keeps the
# core's default of 10.
PACED_LIMITS = {"wd_encoder_timeout_periods": 50, "wd_setpoint_timeout_periods": 50}


def watchdog_limits(mode: str) -> dict[str, int]:
    """The limit/watchdog fields the rig writes for a timing mode (values in their units)."""
    from sim_plant.node import LOCKSTEP_LIMITS
    return dict(LOCKSTEP_LIMITS) if mode == "lockstep" else dict(PACED_LIMITS)


def _plant_view(pnode) -> dict:
    return {"torque_rejects": pnode.torque_rejects, "tx_failed": pnode.tx_failed, "emcy": list(pnode.emcy),
            "heartbeat_state": {str(n): s for n, s in pnode.hb_state.items()},
            "heartbeat_error": {str(n): e for n, e in pnode.hb_error.items()}}


def _lockstep_run(config: str, setup: StudySetup, ff: FeedForward, sp: Setpoints, iface: str,
                  pg: ProcessGroup, progress: Progress, injector=None, cycles: int | None = None,
                  on_cycle: Callable[[int], None] | None = None) -> HilRun:
    """One configuration in lockstep; `cycles` truncates it, `injector` (host/faults.py) sits in
    the plant's sender, `on_cycle(k)` is called before period k (fault injection: kill a process).
    A run that cannot go on raises HilRunFailed with what was measured until then."""
    from sim_plant.node import FastPlantNode
    from sim_plant.plant import Plant

    raw = raw_setpoints(sp)
    n, nj = sp.pos_ref_rad.shape
    n = n if cycles is None else min(n, cycles)
    ts = setup.ts_s
    delay = setup.joints[0].actuation_delay_periods
    plant = Plant(setup.plant, q0_rad=ff.q_r[0])
    pending: collections.deque[np.ndarray] = collections.deque([np.zeros(nj)] * delay)
    rec = Recorder(config, ff, n, nj)
    pnode = FastPlantNode(iface, NODES[:nj], injector=injector)
    t0 = time.perf_counter()
    k = 0
    try:
        for k in range(n):
            if on_cycle is not None:
                on_cycle(k)
            counts = rec.plant_state(k, plant)
            try:
                tq = pnode.lockstep_cycle_raw(k, counts, [tuple(int(v) for v in raw[k, j]) for j in range(nj)])
            except TimeoutError as e:
                why = str(e)
                try:
                    pg.check_alive()       # a dead driver is named with its log tail
                except RigError as dead:
                    why = f"{e}; {str(dead).splitlines()[0]}"
                raise HilRunFailed(f"{config}: {why}",
                                   HilRun(rec.result(k, time.perf_counter() - t0), k / max(time.perf_counter() - t0, 1e-9),
                                          pnode.frames_sent, pnode.frames_received, _plant_view(pnode))) from e
            if not pnode.replied:
                # no SYNC went out (injected): nothing paces this period but the clock
                time.sleep(ts)
            u = np.array(tq, dtype=np.float64) / Q16
            rec.rec["u"][k] = u
            for j, node in enumerate(NODES[:nj]):
                t = pnode.last_torque.get(node)       # (crc, counter, tau_cmd, tau_obs, torsion, k_lo, sat)
                if t is not None:
                    rec.rec["r"][k, j] = t[3] / (1 << 13)
                    rec.rec["dtilde"][k, j] = t[4] / (1 << 20)
            pending.append(u)
            plant.advance(pending.popleft(), ts)
            if (k + 1) % 1000 == 0 or k + 1 == n:
                el = time.perf_counter() - t0
                progress(f"  {config:<12} {k + 1:5d}/{n} cycles  {(k + 1) / el:6.0f} cycles/s")
    finally:
        pnode.close()
    wall = time.perf_counter() - t0
    return HilRun(result=rec.result(n, wall), cycles_per_s=n / wall, frames_sent=pnode.frames_sent,
                  frames_received=pnode.frames_received, plant=_plant_view(pnode))


def _paced_run(config: str, setup: StudySetup, ff: FeedForward, sp: Setpoints, iface: str,
               pg: ProcessGroup, progress: Progress, injector=None, cycles: int | None = None,
               on_cycle: Callable[[int], None] | None = None) -> HilRun:
    """The plant on its own 1 kHz clock, the drivers on theirs: nothing waits for anything. A node
    whose TORQUE frames stop for PACED_TORQUE_LOSS_S is lost (HilRunFailed naming it)."""
    from sim_plant.node import FastPlantNode
    from sim_plant.plant import Plant

    raw = raw_setpoints(sp)
    n, nj = sp.pos_ref_rad.shape
    n = n if cycles is None else min(n, cycles)
    ts = setup.ts_s
    plant = Plant(setup.plant, q0_rad=ff.q_r[0])
    nodes = NODES[:nj]
    pnode = FastPlantNode(iface, nodes, injector=injector)
    rec = Recorder(config, ff, n, nj)
    u = np.zeros(nj)
    late = 0
    t0 = time.perf_counter()
    last_tq = {node: time.monotonic() for node in nodes}
    try:
        for k in range(n):
            if on_cycle is not None:
                on_cycle(k)
            counts = rec.plant_state(k, plant)
            pnode.send_period(k, counts, [tuple(int(v) for v in raw[k, j]) for j in range(nj)], sync=False)
            # take every torque that arrived; the latest one per joint holds for this period
            got = pnode.poll_torques(k)
            now = time.monotonic()
            for j, node in enumerate(nodes):
                if node in got:
                    last_tq[node] = now
                    t = pnode.last_torque[node]
                    u[j], rec.rec["r"][k, j], rec.rec["dtilde"][k, j] = t[2] / Q16, t[3] / (1 << 13), t[4] / (1 << 20)
            rec.rec["u"][k] = u
            lost = [node for node in nodes if now - last_tq[node] > PACED_TORQUE_LOSS_S]
            dead = None
            if lost or (k + 1) % 100 == 0:
                try:
                    pg.check_alive()
                except RigError as e:
                    dead = str(e).splitlines()[0]
            if lost or dead:
                why = f"{config}: period {k}: " + "; ".join(
                    ([f"no TORQUE from node(s) {lost} for {PACED_TORQUE_LOSS_S} s (last heartbeat "
                      + ", ".join(f"node {n}: {now - pnode.hb_time[n]:.1f} s ago" if n in pnode.hb_time else f"node {n}: none"
                                  for n in lost) + ")"] if lost else []) + ([dead] if dead else []))
                raise HilRunFailed(why, HilRun(rec.result(k, time.perf_counter() - t0), k / max(time.perf_counter() - t0, 1e-9),
                                               pnode.frames_sent, pnode.frames_received, _plant_view(pnode)))
            plant.advance(u.copy(), ts)
            wait = t0 + (k + 1) * ts - time.perf_counter()
            if wait > 0:
                time.sleep(wait)
            else:
                late += 1
                if wait < -PACED_REANCHOR_PERIODS * ts:
                    # The process was stalled (UML does that for up to 0.2 s): physics does not
                    # catch up in a burst, which would look like a jump to the drivers; it resumes.
                    t0 -= wait
            if (k + 1) % 1000 == 0:
                progress(f"  {config:<12} {k + 1:5d}/{n} periods (paced, plant late {late} times)")
        # Stop the drivers while the stream still runs: a paced driver whose frames stop is right
        # to fault (watchdog), and that is not what ending a run means.
        pnode.bus.send(wire.can_id(wire.Nmt), wire.pack_raw("NMT", (int(wire.NmtCommand.STOP), 0)), False)
    finally:
        pnode.close()
    wall = time.perf_counter() - t0
    return HilRun(result=rec.result(n, wall, {"plant_late_periods": late}), cycles_per_s=n / wall,
                  frames_sent=pnode.frames_sent, frames_received=pnode.frames_received, plant=_plant_view(pnode))


# ---------------------------------------------------------------------------------------------
# drivers: start, configure over CAN, start/stop per configuration

def _configure_over_can(setup: StudySetup, iface: str, pg: ProcessGroup, progress: Progress,
                        limits: dict | None = None) -> int:
    """Write every parameter of every driver over CAN and read it back; returns how many.
    `limits`: the limit/watchdog fields that differ from the core's defaults (watchdog_limits)."""
    from host import fw
    from sim_plant.node import DriverLink, open_bus
    from host.wire import DriverState, ParamOp

    ffi, _ = fw.load_library()
    written = 0
    with open_bus(iface, NODES) as bus:
        link = DriverLink(bus)
        for node in NODES:
            link.wait_state(node, DriverState.PRE_OPERATIONAL, timeout_s=10.0, check=pg.check_alive)
        for node, jp in zip(NODES, setup.joints):
            # the same micro-units the in-process core gets; the watchdog timeouts do not touch the step
            block = fw.params_to_c(ffi, jp, limits)
            for index, name in enumerate(fw.C_PARAM_FIELDS):
                value = int(getattr(block, name))
                got = link.param(node, ParamOp.WRITE, index, value)
                back = link.param(node, ParamOp.READ, index)
                if got != value or back != value:
                    raise RigError(f"node {node}: parameter {index} written {value}, holds {back}")
                written += 1
    progress(f"configured {len(NODES)} drivers over CAN: {written} parameters written and read back")
    return written


def _nmt(iface: str, command: "wire.NmtCommand", state: "wire.DriverState", pg: ProcessGroup) -> list[dict]:
    """Send an NMT command to all drivers and wait for `state`. A driver found in FAULT instead is
    recorded (node, error code), reset (RESET_FAULT) and brought to `state`; the faults are returned."""
    from sim_plant.node import DriverLink, open_bus
    from host.wire import DriverState, NmtCommand
    faults = []
    with open_bus(iface, NODES) as bus:
        link = DriverLink(bus)
        link.nmt(command)
        for node in NODES:
            try:
                link.wait_state(node, state, timeout_s=2.0, check=pg.check_alive)
            except TimeoutError:
                if link.state.get(node) != DriverState.FAULT:
                    raise
                faults.append({"node": node, "error_code": link.last_error.get(node, 0)})
                link.nmt(NmtCommand.RESET_FAULT, node)
                link.wait_state(node, DriverState.PRE_OPERATIONAL, timeout_s=5.0, check=pg.check_alive)
                if state != DriverState.PRE_OPERATIONAL:
                    link.nmt(command, node)
                    link.wait_state(node, state, timeout_s=5.0, check=pg.check_alive)
    return faults


def start_logger(pg: ProcessGroup, iface: str, logf) -> None:
    """Record every frame of the bus in candump's -L format: the port's can_log (one recvmmsg per
    wake-up, where candump needs two system calls per frame: ~40 % of the lockstep rate inside
    UML) when it is built, candump otherwise. Both get an 8 MiB receive buffer: a 10k frames/s
    burst overruns the default one (measured: 4 % of the frames lost inside UML)."""
    if CAN_LOG.exists():
        pg.start(LOGGER, [str(CAN_LOG), "--iface", iface, "--rcvbuf", str(CANDUMP_RCVBUF_BYTES)], stdout=logf)
    else:
        pg.start(LOGGER, ["candump", "-L", "-r", str(CANDUMP_RCVBUF_BYTES), iface], stdout=logf)


def stop_logger(pg: ProcessGroup) -> int | None:
    """Stop the logger (it flushes on SIGINT); can_log's status 2 means the kernel dropped frames."""
    logger = next((c for c in pg.children if c.name == LOGGER), None)
    return pg.stop(logger, signal.SIGINT) if logger is not None else None


def _log_stats(log: Path, cycles: int) -> dict:
    """Count the frames of the candump log by message, and the drivers' last TELEMETRY."""
    by_msg: collections.Counter[str] = collections.Counter()
    telemetry: dict[int, dict] = {}
    with open(log) as fh:
        for line in fh:
            parts = line.split()
            if len(parts) != 3:
                continue
            cid_s, _, data_s = parts[2].partition("#")
            cid = int(cid_s, 16)
            data = bytes.fromhex(data_s[2:] if data_s.startswith("#") else data_s)
            try:
                msg_type, node = wire.split_id(cid)
            except wire.WireError:
                by_msg["unknown"] += 1
                continue
            by_msg[msg_type.DBC_NAME] += 1
            if msg_type is wire.Telemetry:
                _, msg = wire.decode(cid, data)
                telemetry[node] = dataclasses.asdict(msg)
    total = sum(by_msg.values())
    return {"frames": total, "by_message": dict(by_msg), "telemetry_last": telemetry,
            "frames_per_cycle_logged": total / cycles if cycles else 0.0}


# ---------------------------------------------------------------------------------------------
# the whole run (inside the bus)

def run_inside(configs: Sequence[str], iface: str, out: Path, mode: str = "lockstep",
               compare: bool = True, progress: Progress = print, cycles: int | None = None,
               on_cycle: Callable[[int, ProcessGroup], None] | None = None) -> dict:
    """The whole HIL run on `iface` (inside the bus). `cycles` truncates every configuration and
    `on_cycle(k, pg)` runs before each period (both for fault injection, host/faults.py). A run
    that fails still writes metrics.json (what was measured, "failed": the reason) and the CAN
    log, stops every process, and then raises RigError with the reason."""
    from host import fw
    from sim_plant.node import params_file_text
    from sim_plant.plant import Plant

    if not JOINT_FW.exists():
        raise RigError(f"{JOINT_FW} is missing: run `make` first")
    out.mkdir(parents=True, exist_ok=True)
    setup = load_setup()
    ff = feedforward_for(setup)
    Plant(setup.plant, q0_rad=ff.q_r[0]).advance(np.zeros(2), setup.ts_s)  # JIT before the drivers run
    log = out / "can.log"
    hil: dict[str, HilRun] = {}
    failed: str | None = None
    n_params = 0
    t_start = time.perf_counter()
    with ProcessGroup() as pg:
        logf = open(log, "wb")
        try:
            start_logger(pg, iface, logf)
            for node, jp in zip(NODES, setup.joints):
                pf = out / f"node{node}.params"
                pf.write_text(params_file_text(jp))
                argv = [str(JOINT_FW), "--iface", iface, "--node", str(node), "--params", str(pf)]
                if mode == "paced":
                    argv.append("--paced")
                pg.start(f"joint_fw node {node}", argv, log_path=out / f"joint_fw_node{node}.log")
            n_params = _configure_over_can(setup, iface, pg, progress, watchdog_limits(mode))
            for config in configs:
                sp = quantized_setpoints(setpoints_for(config, ff))
                _nmt(iface, wire.NmtCommand.START, wire.DriverState.OPERATIONAL, pg)
                try:
                    hook = None if on_cycle is None else (lambda k: on_cycle(k, pg))
                    run = (_lockstep_run if mode == "lockstep" else _paced_run)(
                        config, setup, ff, sp, iface, pg, progress, cycles=cycles, on_cycle=hook)
                except HilRunFailed as e:
                    # the run is over, but not the report: what was measured until now goes to
                    # disk with the reason, the other processes are stopped below
                    failed = str(e).splitlines()[0]
                    progress(f"  {config}: FAILED: {failed}")
                    if e.partial is not None:
                        e.partial.result.extra["failed"] = failed
                        hil[config] = e.partial
                    break
                faults = _nmt(iface, wire.NmtCommand.STOP, wire.DriverState.PRE_OPERATIONAL, pg)
                run.result.extra["driver_faults"] = faults
                if faults:
                    progress(f"  {config}: driver fault(s) during the run: {faults}")
                hil[config] = run
            time.sleep(0.2)  # the last heartbeats into the log
        except RigError as e:
            if failed is None:       # e.g. a driver died while being configured
                failed = str(e).splitlines()[0]
        finally:
            log_status = stop_logger(pg)
            logf.close()
    cycles = sum(r.result.t_s.size for r in hil.values())
    if failed is not None:
        metrics = build_failed_metrics(setup, hil, log, cycles, mode, n_params, time.perf_counter() - t_start, failed)
        (out / "metrics.json").write_text(json.dumps(metrics, indent=2))
        raise RigError(f"HIL run failed: {failed} (partial metrics in {out / 'metrics.json'}, CAN log {log})")

    inproc: dict[str, RunResult] = {}
    identical: dict[str, dict] = {}
    if compare:
        for config in configs:
            sp = quantized_setpoints(setpoints_for(config, ff))
            inproc[config] = run_closed_loop(config, ff, setup.plant, setup.joints,
                                             controller_factory=fw.FixedJointController, setpoints=sp)
            a, b = hil[config].result, inproc[config]
            identical[config] = {
                "bit_identical": bool(np.array_equal(a.q_rad, b.q_rad) and np.array_equal(a.tau_cmd_nm, b.tau_cmd_nm)),
                "max_link_error_diff_deg": float(np.abs(a.link_error_deg - b.link_error_deg).max()),
                "max_torque_diff_nm": float(np.abs(a.tau_cmd_nm - b.tau_cmd_nm).max())}
    metrics = build_metrics(setup, hil, identical, log, cycles, mode, n_params, time.perf_counter() - t_start)
    metrics["can_logger"] = {"program": CAN_LOG.name if CAN_LOG.exists() else "candump",
                             "exit_status": log_status,
                             "kernel_dropped_frames": log_status == 2 if CAN_LOG.exists() else None}
    (out / "metrics.json").write_text(json.dumps(metrics, indent=2))
    if inproc:
        plot_hil_vs_inprocess(hil, inproc, out)
    progress(format_table(metrics))
    return metrics


def build_metrics(setup: StudySetup, hil: dict[str, HilRun], identical: dict, log: Path, cycles: int,
                  mode: str, n_params: int, wall_s: float) -> dict:
    from host.study import vs_torsion_rms_err_deg
    runs = {c: r.result for c, r in hil.items()}
    m: dict = {"runs": run_metrics(runs, setup.traj.p.t_return_end_s),
               "free_fall": {"not_run": "the free fall has u = 0: no driver in the loop (see out/paper)"}}
    if "II.FF+PD+VS" in runs:
        m["vs_torsion_rms_err_deg"] = vs_torsion_rms_err_deg(runs["II.FF+PD+VS"])
    stats = _log_stats(log, cycles)
    load = wire.cycle_bus_load(len(NODES))
    sent = sum(r.frames_sent for r in hil.values())
    received = sum(r.frames_received for r in hil.values())
    m.update({
        "transport": os.environ.get("FLEXJOINT_BUS", "existing") + ":" + os.environ.get("FLEXJOINT_IFACE", "vcan0"),
        "mode": mode,
        "cycles_per_s": min(r.cycles_per_s for r in hil.values()),
        "cycles_per_s_by_run": {c: r.cycles_per_s for c, r in hil.items()},
        "frames_per_cycle": (sent + received) / cycles if mode == "lockstep" else stats["frames_per_cycle_logged"],
        "frames_per_cycle_logged": stats["frames_per_cycle_logged"],
        "bus_load": load["load"],
        "bus_load_note": "worst-case bit stuffing at 1 kHz with the frames of one lockstep period, "
                         "plus heartbeat and telemetry at 10 Hz (host/wire.py cycle_bus_load)",
        "bitrate": BITRATE,
        "can_log": str(log), "can_log_frames": stats["frames"], "can_log_by_message": stats["by_message"],
        "driver_telemetry_last": stats["telemetry_last"],
        "deadline_misses": {str(n): t["deadline_misses"] for n, t in stats["telemetry_last"].items()},
        "plant_late_periods": {c: r.result.extra.get("plant_late_periods", 0) for c, r in hil.items()},
        "driver_faults": {c: r.result.extra.get("driver_faults", []) for c, r in hil.items()},
        "parameters_written_over_can": n_params,
        "hil_vs_in_process": identical,
        "wall_s": wall_s,
    })
    return m


def _finite_or_none(x):
    """JSON has no NaN: a metric of an empty (partial) run is null."""
    if isinstance(x, dict):
        return {k: _finite_or_none(v) for k, v in x.items()}
    if isinstance(x, list):
        return [_finite_or_none(v) for v in x]
    if isinstance(x, float) and not np.isfinite(x):
        return None
    return x


def build_failed_metrics(setup: StudySetup, hil: dict[str, HilRun], log: Path, cycles: int, mode: str,
                         n_params: int, wall_s: float, failed: str) -> dict:
    """The metrics of a run that failed: what was measured until the failure, and why."""
    runs = {c: r.result for c, r in hil.items() if r.result.t_s.size}
    import warnings
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)     # a run shorter than t_return_end: empty mean
        m: dict = {"failed": failed, "runs": _finite_or_none(run_metrics(runs, setup.traj.p.t_return_end_s))}
    stats = _log_stats(log, cycles) if log.exists() else {"frames": 0, "by_message": {}, "telemetry_last": {}}
    m.update({
        "transport": os.environ.get("FLEXJOINT_BUS", "existing") + ":" + os.environ.get("FLEXJOINT_IFACE", "vcan0"),
        "mode": mode, "bitrate": BITRATE,
        "cycles_completed": {c: int(r.result.t_s.size) for c, r in hil.items()},
        "failed_in": next((c for c, r in hil.items() if "failed" in r.result.extra), None),
        "can_log": str(log), "can_log_frames": stats["frames"], "can_log_by_message": stats["by_message"],
        "driver_telemetry_last": stats["telemetry_last"],
        "plant": {c: r.plant for c, r in hil.items()},
        "driver_faults": {c: r.result.extra.get("driver_faults", []) for c, r in hil.items()},
        "parameters_written_over_can": n_params,
        "wall_s": wall_s,
    })
    return m


def format_table(m: dict) -> str:
    lines = [f"HIL ({m['mode']}, {m['transport']}, {m['bitrate']}): "
             f"{m['cycles_per_s']:.0f} cycles/s, {m['frames_per_cycle']:.1f} frames/cycle, bus load {100 * m['bus_load']:.1f} %",
             f"{'configuration':<14}{'RMS j1':>9}{'RMS j2':>9}{'max j1':>9}{'max j2':>9}{'final j1':>9}{'final j2':>9}  HIL = in-process",
             "-" * 82]
    for c, r in m["runs"].items():
        same = m["hil_vs_in_process"].get(c, {}).get("bit_identical")
        lines.append(f"{c:<14}" + "".join(f"{v:9.4f}" for v in (*r["rms_deg"], *r["max_deg"], *r["final_deg"]))
                     + f"  {'bit-identical' if same else ('differs' if same is not None else '-')}")
    lines.append("link errors q_r - q in deg; final = mean |error| over t > 3.2 s")
    if m["mode"] == "paced":
        lines.append(f"paced: driver deadline misses {m['deadline_misses']}, plant late periods {m['plant_late_periods']}")
    return "\n".join(lines)


def plot_hil_vs_inprocess(hil: dict[str, HilRun], inproc: dict[str, RunResult], out: Path) -> Path:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(len(hil), 2, figsize=(11, 2.8 * len(hil)), squeeze=False)
    for i, (c, run) in enumerate(hil.items()):
        for j in range(2):
            ax = axes[i, j]
            ax.plot(inproc[c].t_s, inproc[c].link_error_deg[:, j], lw=2.5, alpha=0.5, label="in-process (cffi)")
            ax.plot(run.result.t_s, run.result.link_error_deg[:, j], lw=0.9, label="HIL over CAN")
            ax.set_title(f"{c}, joint {j + 1}", fontsize=9)
            ax.set_ylabel("q_r - q (deg)")
            ax.grid(alpha=0.3)
            ax.legend(fontsize=7)
        axes[i, 0].set_xlabel("t (s)")
        axes[i, 1].set_xlabel("t (s)")
    fig.tight_layout()
    path = out / "hil_vs_in_process.png"
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


# ---------------------------------------------------------------------------------------------
# entry points

def main_hil(args) -> int:
    from host import bus
    configs = list(CONFIGS) if args.all else list(MAIN_CONFIGS)
    out = Path(args.out)
    if args.inside_bus:
        run_inside(configs, args.iface, out, mode=args.mode, progress=lambda s: print(s, flush=True))
        return 0
    load_setup()   # bad configuration: a one-line error before any process starts
    if not JOINT_FW.exists():
        raise RigError(f"{JOINT_FW} is missing: run `make` first")
    argv = [sys.executable, "-m", "host", "hil", "--inside-bus", "--iface", args.iface, "--out", str(out),
            "--mode", args.mode] + (["--all"] if args.all else [])
    try:
        res = bus.run_on_bus(argv, iface=args.iface, timeout_s=1800.0, cwd=str(REPO))
    except bus.BusUnavailable as e:
        raise BusError(str(e)) from e
    if res.returncode != 0:
        why = ""
        try:
            why = ": " + json.loads((out / "metrics.json").read_text())["failed"]
        except (OSError, ValueError, KeyError):
            pass        # no metrics of this run: the exit status is all there is
        raise RigError(f"the HIL run failed on the bus ({res.method}) with exit status {res.returncode}{why}")
    print(f"bus: {res.method} ({res.iface}), boot {res.boot_s:.1f} s, total {res.elapsed_s:.1f} s; "
          f"results in {out}/metrics.json, {out}/can.log, {out}/hil_vs_in_process.png")
    return 0


def bench(out: Path) -> dict:
    """out/bench/hil.json: the lockstep rate of a HIL run beside a raw C-to-C ping-pong, same bus, same run."""
    from host import bus
    argv = [sys.executable, "-m", "host.rig_bench", str(out / "hil.json")]
    res = bus.run_on_bus(argv, cwd=str(REPO), timeout_s=900.0)
    if res.returncode != 0:
        raise RigError(f"HIL bench failed with exit status {res.returncode}")
    return json.loads((out / "hil.json").read_text())
