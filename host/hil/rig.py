"""The HIL rig, `make hil`: joint_fw processes and the Python plant on one CAN bus.

One command brings the bus up (host/hil/bus.py: an existing vcan, one created on this kernel, or
User Mode Linux where the kernel has no CAN), re-runs itself on that bus, starts one joint_fw per
joint and the bus logger, and hands the protocol to host/hil/session.py (configuration over CAN,
NMT, the closed loop with the plant node); every frame goes into candump's log format, and
everything is torn down at the end (host/hil/procs.py: no orphan, even on Ctrl-C or a failure).
Each configuration is also run in-process with the same fixed-point core (through cffi) and the
same wire quantization, so the HIL result can be checked bit for bit.

Lockstep (default): the plant sends ENCODER(k) and the host SETPOINT(k) per joint, then SYNC(k);
each driver runs one step and answers TORQUE(k) (ARCHITECTURE.md, timing). Paced: the drivers run
on their own 1 kHz clocks on the latest frames and the plant on its own, as on a real rig.

Watchdogs: the core's defaults serve both modes (host/hil/params_file.py says why); before every
START the rig sees in each driver's HEARTBEAT the CRC-32 of the block it wrote.

Failures: a driver that stops answering (no TORQUE(k) within 1 s in lockstep, none for
PACED_TORQUE_LOSS_S in paced, or its process gone) fails the run with a reason naming the node;
every process is stopped, the CAN log is flushed, metrics.json holds what was measured until then
plus "failed": the reason, and `make hil` exits non-zero with that reason on one line. Driver
faults (EMCY, torque 0) do not stop a run: they are recorded and reset between configurations.
Fault injection on this path: host/hil/faults.
"""
from __future__ import annotations

import json
import os
import signal
import sys
import time
import warnings
from pathlib import Path
from typing import Callable, Mapping, Sequence

import numpy as np

from host.canbus import busload, canlog
from host.canbus.auth import HostAuth, Keyring
from host.canbus.transport import RawCanBus
from host.canbus.wire import DriverState, NmtCommand
from host.control.feedforward import FeedForward
from host.control.fw import FixedJointController
from host.control.params import JointControlParams
from host.errors import BusError, ConfigError, RealtimeBudgetExceeded, RigError
from host.hil import bus, ping
from host.hil.io_link import SocketIoLink
from host.hil.params_file import params_file_text
from host.hil.plots import plot_hil_vs_inprocess
from host.hil.procs import Child, ProcessGroup
from host.hil.session import (NODES, HilRun, HilRunFailed, PlantFactory, Progress, RigSession, default_plant_factory,
                              in_process_reference, nodes_for, quantized_setpoints, warm_plant)
from host.paths import CAN_LOG, JOINT_FW, REPO
from host.loop.closed_loop import CONFIGS, MAIN_CONFIGS, RunResult, Setpoints, setpoints_for
from host.loop.runs import StudySetup, feedforward_for, load_setup, run_metrics, vs_torsion_rms_err_deg

BITRATE = "CAN FD, 1 Mbit/s arbitration, 5 Mbit/s data (BRS)"
CANDUMP_RCVBUF_BYTES = 8 << 20
LOGGER = "can logger"


# ---------------------------------------------------------------------------------------------
# the processes of a run: the drivers and the bus logger

def start_drivers(pg: ProcessGroup, iface: str, folder: Path, joints: Sequence[JointControlParams],
                  mode: str = "lockstep", limits: Mapping[str, float] | None = None,
                  nodes: Sequence[int] = NODES, grouped: bool = False, io_iface: str | None = None, *,
                  keys: Keyring | None) -> dict[int, Child]:
    """One joint_fw per joint (node i drives joint i): its parameter file folder/node<N>.params
    (with `limits`, units as the field names say), its output in folder/joint_fw_node<N>.log;
    `grouped`: layout 2 of the cyclic wire; `io_iface`: each drive reads its encoder on its board
    over the plant I/O link on that interface (joint_fw --io-iface). `keys`: each drive
    authenticates the bus with its keys of this keyring (its key file folder/node<N>.keys, mode
    600: joint_fw --keys); None runs them with --no-auth. No default: the choice is the caller's."""
    children = {}
    for node, jp in zip(nodes, joints):
        pf = folder / f"node{node}.params"
        pf.write_text(params_file_text(jp, limits))
        argv = [str(JOINT_FW), "--iface", iface, "--node", str(node), "--params", str(pf)]
        if keys is None:
            argv.append("--no-auth")
        else:
            argv += ["--keys", str(keys.write_drive_file(node, folder / f"node{node}.keys"))]
        if mode == "paced":
            argv.append("--paced")
        if grouped:
            argv.append("--grouped")
        if io_iface is not None:
            argv += ["--io-iface", io_iface]
        children[node] = pg.start(f"joint_fw node {node}", argv, log_path=folder / f"joint_fw_node{node}.log")
    return children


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


# ---------------------------------------------------------------------------------------------
# the whole run (inside the bus)

def run_inside(configs: Sequence[str], iface: str, out: Path, mode: str = "lockstep",
               compare: bool = True, progress: Progress = print, cycles: int | None = None,
               on_cycle: Callable[[int, ProcessGroup], None] | None = None,
               plant_toml: str | Path | None = None, control_toml: str | Path | None = None,
               setup: StudySetup | None = None, plant_factory: PlantFactory | None = None,
               grouped: bool = False, pingpong: bool = False, robot: str | Path | None = None,
               io_iface: str | None = None, limits: Mapping[str, float] | None = None,
               authenticated: bool = True) -> dict:
    """The whole HIL run on `iface` (inside the bus). `cycles` truncates every configuration and
    `on_cycle(k, pg)` runs before each period (both for fault injection, host/hil/faults). A run
    that fails still writes metrics.json (what was measured, "failed": the reason) and the CAN
    log, stops every process, and then raises RigError with the reason.

    N joints (N = len(setup.joints)): one joint_fw per joint, nodes 1..N. `robot`: a shipped robot
    (sim_plant/robots/NAME) or a robot.toml, with its control file (`control_toml`, default the
    robot's own; default robot: the paper's arm from `plant_toml`). `setup` and `plant_factory`
    (q0 -> a plant with session.HilPlant's interface) replace what the files give; the in-process
    reference runs on a plant of the same factory. `io_iface`: the drives read their encoders on
    their boards over the plant I/O link on that interface (host/hil/io_link.py), the control bus
    carries no count. `limits`: the drives' limit, watchdog and policy fields that differ from
    their defaults (e.g. trace_period_periods for a live view). `grouped`: layout 2
    of the cyclic wire. `pingpong`: after the runs, the C-to-C round trips on the same
    bus (host/hil/ping.py), and the lockstep rate's ratio to them. `authenticated` (layout 2
    only): the drives and the master authenticate the bus with keys made for this run (issue 23;
    the drives' key files beside their parameter files); False runs them with --no-auth."""
    if not JOINT_FW.exists():
        raise RigError(f"{JOINT_FW} is missing: run `make` first")
    out.mkdir(parents=True, exist_ok=True)
    if setup is None:
        setup = load_setup(plant_toml=plant_toml, control_toml=control_toml, robot=robot)
    make_plant = plant_factory if plant_factory is not None else default_plant_factory(setup)
    ff = feedforward_for(setup)
    nodes = nodes_for(len(setup.joints))
    log = out / "can.log"
    hil: dict[str, HilRun] = {}
    failed: str | None = None
    n_params = 0
    t_start = time.perf_counter()
    io_link = None
    keys: Keyring | None = None
    with ProcessGroup() as pg:
        logf = open(log, "wb")
        try:
            start_logger(pg, iface, logf)
            keys = Keyring.generate(nodes) if authenticated and grouped else None   # layout 1 carries no MAC
            start_drivers(pg, iface, out, setup.joints, mode, limits, nodes=nodes, grouped=grouped, io_iface=io_iface,
                          keys=keys)
            if io_iface is not None:
                try:
                    io_link = SocketIoLink(io_iface, nodes)
                except OSError as e:
                    raise RigError(f"the plant I/O link {io_iface}: {e}") from e
            session = RigSession(setup, lambda ids: RawCanBus(iface, ids), nodes, pg.check_alive, progress, mode=mode,
                                 plant_factory=make_plant, grouped=grouped, io_link=io_link, limits=limits,
                                 auth=HostAuth(keys) if keys is not None else None)
            n_params = session.configure()
            for config in configs:
                sp = _setpoints(config, ff, cycles)
                session.nmt(NmtCommand.START, DriverState.OPERATIONAL)
                try:
                    hook = None if on_cycle is None else (lambda k: on_cycle(k, pg))
                    run = session.run(config, ff, sp, mode, cycles=cycles, on_cycle=hook)
                except HilRunFailed as e:
                    # the run is over, but not the report: what was measured until now goes to
                    # disk with the reason, the other processes are stopped below
                    failed = str(e).splitlines()[0]
                    progress(f"  {config}: FAILED: {failed}")
                    if e.partial is not None:
                        e.partial.result.extra["failed"] = failed
                        hil[config] = e.partial
                    break
                faults = session.nmt(NmtCommand.STOP, DriverState.PRE_OPERATIONAL)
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
            if io_link is not None:
                io_link.close()
    periods_run = sum(r.result.t_s.size for r in hil.values())
    if failed is not None:
        metrics = build_failed_metrics(setup, hil, log, periods_run, mode, n_params, time.perf_counter() - t_start, failed)
        (out / "metrics.json").write_text(json.dumps(metrics, indent=2))
        raise RigError(f"HIL run failed: {failed} (partial metrics in {out / 'metrics.json'}, CAN log {log})")

    inproc: dict[str, RunResult] = {}
    identical: dict[str, dict] = {}
    if compare:
        for config in configs:
            sp = _setpoints(config, ff, cycles)
            inproc[config] = in_process_reference(config, ff, setup, sp, FixedJointController, make_plant)
            a, b = hil[config].result, inproc[config]
            identical[config] = {
                "bit_identical": bool(np.array_equal(a.q_rad, b.q_rad) and np.array_equal(a.tau_cmd_nm, b.tau_cmd_nm)),
                "max_link_error_diff_deg": float(np.abs(a.link_error_deg - b.link_error_deg).max()),
                "max_torque_diff_nm": float(np.abs(a.tau_cmd_nm - b.tau_cmd_nm).max()),
                **telemetry_diff(a, b)}
    metrics = build_metrics(setup, hil, identical, log, periods_run, mode, n_params, time.perf_counter() - t_start,
                            "grouped" if grouped else "per_joint", encoder_on_bus=io_iface is None)
    metrics["robot"] = setup.robot.name
    metrics["authenticated"] = keys is not None
    if keys is not None:
        # frames the host dropped for their MAC or freshness (none in a run without an attacker)
        metrics["auth_rejected_by_host"] = {f"0x{cid:03X}": n for cid, n in session.auth.rejected.items()}
    metrics["encoder"] = (f"each drive's board, over the plant I/O link {io_iface} (no count on the control bus)"
                          if io_iface is not None else "on the control bus")
    if pingpong:
        # the bus's own C-to-C rate, same bus and same machine load as the runs just done
        rates = ping.pingpong_rates(iface)
        metrics["pingpong_same_bus"] = rates
        metrics["hil_vs_pingpong_ratio"] = metrics["cycles_per_s"] / rates["c_to_c_round_trips_per_s"]
    metrics["can_logger"] = {"program": CAN_LOG.name if CAN_LOG.exists() else "candump",
                             "exit_status": log_status,
                             "kernel_dropped_frames": log_status == 2 if CAN_LOG.exists() else None}
    (out / "metrics.json").write_text(json.dumps(metrics, indent=2))
    if inproc:
        plot_hil_vs_inprocess(hil, inproc, out)
    progress(format_table(metrics))
    return metrics


def _setpoints(config: str, ff: FeedForward, cycles: int | None) -> Setpoints:
    """The drivers' setpoints of one configuration as they travel (quantized), the first `cycles`
    periods where given: the HIL run and its in-process reference take the same ones."""
    sp = quantized_setpoints(setpoints_for(config, ff))
    return sp if cycles is None else sp.first(cycles)


def compile_kernels(robot: str | Path | None, plant_toml: str | Path | None = None,
                    control_toml: str | Path | None = None) -> None:
    """Compile (or load from numba's cache) the kernels a HIL run of this setup needs: the
    feed-forward's, the plant's and the delay line's.

    Run on the host before a bus inside User Mode Linux comes up (`bus.run_on_bus(prepare=...)`):
    compiling UR5's kernels inside UML maps so much memory through UML's host process that it hits
    the host's vm.max_map_count and the guest's process is killed (exit status 137). Compiled here,
    in the environment the command will have inside, the run inside finds them in the cache."""
    # the feed-forward too: its inverse hysteresis map is a numba kernel (host/control/hysteresis.py)
    setup = load_setup(plant_toml=plant_toml, control_toml=control_toml, robot=robot)
    feedforward_for(setup)
    warm_plant(setup, default_plant_factory(setup))


def telemetry_diff(a: RunResult, b: RunResult) -> dict:
    """The step telemetry of a HIL run against the in-process loop's at the steps it reports (every
    step in layout 1's TORQUE; layout 2: TELEMETRY_STEP's samples, NaN between)."""
    got = ~np.isnan(a.tau_obs_nm) & ~np.isnan(a.torsion_est_deg)
    if not got.any():
        return {"telemetry_samples": 0, "max_tau_obs_diff_nm": None, "max_torsion_est_diff_deg": None}
    return {"telemetry_samples": int(got.sum()),
            "max_tau_obs_diff_nm": float(np.abs(a.tau_obs_nm[got] - b.tau_obs_nm[got]).max()),
            "max_torsion_est_diff_deg": float(np.abs(a.torsion_est_deg[got] - b.torsion_est_deg[got]).max())}


def build_metrics(setup: StudySetup, hil: dict[str, HilRun], identical: dict, log: Path, cycles: int,
                  mode: str, n_params: int, wall_s: float, layout: str = "per_joint",
                  encoder_on_bus: bool = True) -> dict:
    runs = {c: r.result for c, r in hil.items()}
    m: dict = {"runs": run_metrics(runs, setup.traj.p.t_return_end_s),
               "free_fall": {"not_run": "the free fall has u = 0: no driver in the loop (see out/paper)"}}
    if "II.FF+PD+VS" in runs:
        m["vs_torsion_rms_err_deg"] = vs_torsion_rms_err_deg(runs["II.FF+PD+VS"])
    stats = canlog.log_stats(log, cycles)
    load = busload.cycle_bus_load(len(setup.joints), layout=layout, encoder_on_bus=encoder_on_bus)
    sent = sum(r.frames_sent for r in hil.values())
    received = sum(r.frames_received for r in hil.values())
    m.update({
        "transport": os.environ.get("FLEXJOINT_BUS", "existing") + ":" + os.environ.get("FLEXJOINT_IFACE", "vcan0"),
        "mode": mode,
        "layout": layout,
        "joints": len(setup.joints),
        "cycles_per_s": min(r.cycles_per_s for r in hil.values()),
        "cycles_per_s_by_run": {c: r.cycles_per_s for c, r in hil.items()},
        "frames_per_cycle": (sent + received) / cycles if mode == "lockstep" else stats["frames_per_cycle_logged"],
        "frames_per_cycle_logged": stats["frames_per_cycle_logged"],
        "bus_load": load["load"],
        "bus_load_note": "worst-case bit stuffing at 1 kHz with the frames of one lockstep period, "
                         "plus heartbeat and telemetry at 10 Hz (host/canbus/busload.py cycle_bus_load)",
        "bitrate": BITRATE,
        "can_log": str(log), "can_log_frames": stats["frames"], "can_log_by_message": stats["by_message"],
        "driver_telemetry_last": stats["telemetry_last"],
        "deadline_misses": driver_deadline_misses(hil),
        "plant_late_periods": {c: r.result.extra.get("plant_late_periods", 0) for c, r in hil.items()},
        # the master's view of each run (rejects, EMCY, heartbeats) and the plant's I/O link
        "plant": {c: r.plant for c, r in hil.items()},
        "realtime": realtime_verdict(hil, setup.ts_s) if mode == "paced" else None,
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
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)     # a run shorter than t_return_end: empty mean
        m: dict = {"failed": failed, "runs": _finite_or_none(run_metrics(runs, setup.traj.p.t_return_end_s))}
    stats = canlog.log_stats(log, cycles) if log.exists() else {"frames": 0, "by_message": {}, "telemetry_last": {}}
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
    nj = max((len(r["rms_deg"]) for r in m["runs"].values()), default=0)
    cols = "".join(f"{f'{what} j{j + 1}':>9}" for what in ("RMS", "max", "final") for j in range(nj))
    ratio = m.get("hil_vs_pingpong_ratio")
    lines = [f"HIL ({m['mode']}, layout {m.get('layout', 'per_joint')}, {m['transport']}, {m['bitrate']}): "
             f"{m['cycles_per_s']:.0f} cycles/s, {m['frames_per_cycle']:.1f} frames/cycle, bus load {100 * m['bus_load']:.1f} %"
             + (f"; C-to-C ping-pong on the same bus {m['pingpong_same_bus']['c_to_c_round_trips_per_s']:.0f}/s, "
                f"ratio {ratio:.3f}" if ratio is not None else ""),
             f"{'configuration':<14}{cols}  HIL = in-process",
             "-" * (14 + len(cols) + 18)]
    for c, r in m["runs"].items():
        same = m["hil_vs_in_process"].get(c, {}).get("bit_identical")
        lines.append(f"{c:<14}" + "".join(f"{v:9.4f}" for v in (*r["rms_deg"], *r["max_deg"], *r["final_deg"]))
                     + f"  {'bit-identical' if same else ('differs' if same is not None else '-')}")
    lines.append("link errors q_r - q in deg; final = mean |error| over t > 3.2 s")
    if m["mode"] == "paced":
        lines.append(f"paced: driver deadline misses {m['deadline_misses']}, plant late periods {m['plant_late_periods']}")
        lines.append(m["realtime"]["line"])
    return "\n".join(lines)


# A paced run is a result only if it ran in real time, as a drive does: at most 1 % of the periods
# late (plant and each driver) and none by more than one period. Beyond that the physics is not the
# one the controllers were designed for (measured: a loaded machine turned 0.005 deg into 0.086
# deg, exit 0, before this verdict), so the run says so and `make hil` exits non-zero.
REALTIME_BUDGET = {"late_periods_fraction": 0.01, "late_max_periods": 1.0}


def driver_deadline_misses(hil: dict[str, HilRun]) -> dict[str, int]:
    """Per driver, the deadline misses of every run summed: each run's TELEMETRY counts from its
    NMT START, so the last frame of the log alone would be the last run's."""
    out: dict[str, int] = {}
    for r in hil.values():
        for n, misses in r.plant.get("driver_deadline_misses", {}).items():
            out[n] = out.get(n, 0) + int(misses)
    return out


def realtime_verdict(hil: dict[str, HilRun], ts_s: float) -> dict:
    """Each run against REALTIME_BUDGET: the plant's own late periods, and each driver's as its
    TELEMETRY of that run reports them (counted from NMT START: the configuration before does not
    count), summed over the runs."""
    periods = sum(r.result.t_s.size for r in hil.values())
    frac, late_max = REALTIME_BUDGET["late_periods_fraction"], REALTIME_BUDGET["late_max_periods"]
    plant_late = sum(r.result.extra.get("plant_late_periods", 0) for r in hil.values())
    plant_worst = max((r.result.extra.get("plant_late_max_s", 0.0) for r in hil.values()), default=0.0) / ts_s
    drivers = {n: {"deadline_misses": misses,
                   "late_max_periods": max(r.plant.get("driver_late_max_us", {}).get(n, 0) for r in hil.values()) * 1e-6 / ts_s}
               for n, misses in driver_deadline_misses(hil).items()}
    over = []
    if plant_late > frac * periods or plant_worst > late_max:
        over.append(f"plant late in {plant_late}/{periods} periods, worst {plant_worst:.1f} periods")
    for n, d in drivers.items():
        if d["deadline_misses"] > frac * periods or d["late_max_periods"] > late_max:
            over.append(f"driver {n} late in {d['deadline_misses']}/{periods} periods, worst "
                        f"{d['late_max_periods']:.1f} periods")
    if not drivers:
        over.append("no TELEMETRY from the drivers: their timing is unknown")
    line = ("paced: within the real-time budget (<= 1 % of the periods late, none by more than a period)"
            if not over else "PACED RUN OVER ITS REAL-TIME BUDGET (not a result, its physics is not real time): "
            + "; ".join(over))
    return {"budget": REALTIME_BUDGET, "periods": periods, "plant": {"late_periods": plant_late,
            "late_max_periods": plant_worst}, "drivers": drivers, "within_budget": not over, "line": line}


# ---------------------------------------------------------------------------------------------
# entry points

def _robot_dir_name(robot: str) -> str:
    p = Path(robot)
    return p.parent.name if p.suffix == ".toml" else p.name


def main_hil(args) -> int:
    io_iface = None if getattr(args, "encoder_on_bus", False) else args.io_iface
    if io_iface is not None and io_iface == args.iface:
        raise ConfigError(f"--io-iface {io_iface}: the plant I/O link is a bus of its own, not the control bus")
    configs = list(CONFIGS) if args.all else list(MAIN_CONFIGS)
    out = Path(args.out if args.out is not None else ("out/hil" if args.robot is None else f"out/hil/{_robot_dir_name(args.robot)}"))
    if args.robot is not None and args.plant_params:
        raise ConfigError("--robot brings its own plant (robot.toml): --plant-params is for the paper's arm")
    if args.compile_only:
        t0 = time.perf_counter()
        compile_kernels(args.robot, args.plant_params, args.control_params)
        print("kernels of the run (feed-forward, plant, delay line) compiled or loaded from numba's cache "
              f"on the host: {time.perf_counter() - t0:.1f} s", flush=True)
        return 0
    if args.inside_bus:
        run_inside(configs, args.iface, out, mode=args.mode, progress=lambda s: print(s, flush=True),
                   plant_toml=args.plant_params, control_toml=args.control_params,
                   grouped=args.layout == "grouped", pingpong=True, robot=args.robot, cycles=args.cycles,
                   io_iface=io_iface, authenticated=not getattr(args, "no_auth", False))
        return 0
    if args.cycles is not None and args.cycles < 1:
        raise ConfigError(f"--cycles: {args.cycles}; allowed: 1 or more periods")
    # bad configuration: a one-line error before any process starts
    load_setup(plant_toml=args.plant_params, control_toml=args.control_params, robot=args.robot)
    if not JOINT_FW.exists():
        raise RigError(f"{JOINT_FW} is missing: run `make` first")
    argv = [sys.executable, "-m", "host", "hil", "--inside-bus", "--iface", args.iface, "--out", str(out),
            "--mode", args.mode, "--layout", args.layout] + (["--all"] if args.all else [])
    for flag, v in (("--plant-params", args.plant_params), ("--control-params", args.control_params)):
        if v:
            argv += [flag, str(Path(v).resolve())]
    if args.robot is not None:   # a shipped robot's name as it is, a robot.toml by its absolute path
        argv += ["--robot", str(Path(args.robot).resolve()) if Path(args.robot).suffix == ".toml" else args.robot]
    if args.cycles is not None:
        argv += ["--cycles", str(args.cycles)]
    argv += ["--encoder-on-bus"] if io_iface is None else ["--io-iface", io_iface]
    if getattr(args, "no_auth", False):
        argv.append("--no-auth")
    try:
        res = bus.run_on_bus(argv, iface=args.iface, timeout_s=1800.0, cwd=str(REPO),
                             prepare=argv + ["--compile-only"], io_iface=io_iface)
    except bus.BusUnavailable as e:
        raise BusError(str(e)) from e
    if res.returncode != 0:
        if not res.prepared:
            why = ""                                # the run did not start: out/ is an earlier run's
        else:
            try:
                why = ": " + json.loads((out / "metrics.json").read_text())["failed"]
            except (OSError, ValueError, KeyError) as e:
                why = f" (no reason recorded: {e})"     # the exit status is all there is
        if res.diagnosis:
            why += f"; {res.diagnosis}"
        raise RigError(f"the HIL run failed on the bus ({res.method}) with exit status {res.returncode}{why}")
    print(f"bus: {res.method} ({res.iface}), boot {res.boot_s:.1f} s, total {res.elapsed_s:.1f} s; "
          f"results in {out}/metrics.json, {out}/can.log, {out}/hil_vs_in_process.png")
    m = json.loads((out / "metrics.json").read_text())
    if args.mode == "paced":
        if not m["realtime"]["within_budget"]:
            raise RealtimeBudgetExceeded(m["realtime"]["line"])
    else:
        # lockstep is deterministic: a run that is not the in-process loop's, bit for bit, is a
        # failed run (a driver that faulted on the way, a frame lost), not a result to print
        differ = [c for c, v in m["hil_vs_in_process"].items() if not v.get("bit_identical")]
        if differ:
            faults = {c: m.get("driver_faults", {}).get(c, []) for c in differ}
            raise RigError(f"the lockstep HIL differs from the in-process loop in {', '.join(differ)} "
                           f"(driver faults: {faults}); results in {out}/metrics.json")
    return 0


def prepare_kernels_argv(robots: Sequence[str | None] = (None, "ur5")) -> list[str]:
    """A `run_on_bus(prepare=...)` command compiling every kernel a run of these robots needs (the
    paper's arm: None) on the host, in the environment the bus's command will have: inside UML
    with a cold numba cache, the simulated robot's kernels took ~3 min to compile there, and a run
    that waited for it ran out of its time."""
    calls = "; ".join(f"compile_kernels({r!r})" for r in robots)
    return [sys.executable, "-c", f"from host.hil.rig import compile_kernels; {calls}"]


def bench_on_bus(module: str, out_json: Path, timeout_s: float) -> dict:
    """`python -m module OUT_JSON` on the bus (vcan0 and the I/O link vcan1; UML where the kernel
    has no CAN), and the JSON it wrote."""
    res = bus.run_on_bus([sys.executable, "-m", module, str(out_json)], cwd=str(REPO), timeout_s=timeout_s,
                         io_iface="vcan1", prepare=prepare_kernels_argv())
    if res.returncode != 0:
        raise RigError(f"{module} failed on the bus with exit status {res.returncode}")
    return json.loads(out_json.read_text())


def bench(out: Path) -> dict:
    """out/bench/hil.json: the lockstep rate of a HIL run beside a raw C-to-C ping-pong, same bus, same run."""
    return bench_on_bus("host.hil.rig_bench", out / "hil.json", 900.0)
