"""The study's commands of `flexjoint` (figures, run, bench, pil, hil): their parsers and what they run.
host/__main__.py loads this module only when one of them is asked for."""
from __future__ import annotations

import argparse
import json
from pathlib import Path

from host import bench
from host.hil import rig
from host.loop.closed_loop import CONFIGS, MAIN_CONFIGS
from host.loop.runs import CONTROLLERS, feedforward_for, load_setup, run_configs
from host.pil import run as pil_run
from host.study import paper
from sim_plant.robot import shipped_robots


def _cmd_figures(args: argparse.Namespace) -> int:
    m = paper.run(Path(args.out), free_fall_s=args.free_fall_s)
    print(json.dumps({c: r["rms_deg"] for c, r in m["runs"].items()}, indent=1))
    return 0


def _cmd_run(args: argparse.Namespace) -> int:
    setup = load_setup(mass_convention=args.mass_convention, gain_unit=args.gain_unit,
                       plant_toml=args.plant_params, control_toml=args.control_params, robot=args.robot)
    r = setup.robot
    source = r.urdf_path.name if r.urdf_path is not None else "plant.toml"
    print(f"{r.name}: {r.n_joints} joints from {source} ({', '.join(r.joint_names)})")
    runs = run_configs(setup, args.config, ff=feedforward_for(setup), controller_factory=CONTROLLERS[args.controller],
                       progress=print)
    for c, res in runs.items():
        print(c, json.dumps(res.metrics(setup.traj.p.t_return_end_s)))
    return 0


def _cmd_bench(args: argparse.Namespace) -> int:
    bench.run_all(Path(args.out), skip=set(args.skip))
    return 0


def _cmd_pil(args: argparse.Namespace) -> int:
    plan = pil_run.PilPlan.short() if args.short else pil_run.PilPlan(reps=args.reps)
    return pil_run.main(Path(args.out), plan)


def _cmd_hil(args: argparse.Namespace) -> int:
    return rig.main_hil(args)


def _param_file_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--plant-params", metavar="TOML", default=None,
                   help="plant parameters (default: sim_plant/robots/paper2link/plant.toml, Table II)")
    p.add_argument("--control-params", metavar="TOML", default=None,
                   help="controller parameters (default: sim_plant/robots/paper2link/control.toml, Table I + driver)")


def _add_figures(sub) -> None:
    f = sub.add_parser("figures", help="reproduce Figs. 2, 4-9, metrics.json and REPORT.md (in-process, float)")
    f.add_argument("--out", default="out/paper", help="output folder (default: %(default)s)")
    f.add_argument("--free-fall-s", type=float, default=900.0, help="simulated free-fall time, s (default: %(default)s)")
    f.set_defaults(fn=_cmd_figures)


def _add_run(sub) -> None:
    r = sub.add_parser("run", help="one or more closed-loop runs in-process, printing their link errors")
    r.add_argument("config", nargs="+", choices=list(CONFIGS), help="configuration(s): the six of Sec. V, III.DOB (issue 11)")
    r.add_argument("--controller", choices=("float", "fixed"), default="float",
                   help="float reference or the C fixed-point firmware through cffi (default: %(default)s)")
    r.add_argument("--mass-convention", choices=("equal", "half"), default=None,
                   help="override links.mass_convention of sim_plant/robots/paper2link/plant.toml")
    r.add_argument("--gain-unit", choices=("rad", "deg"), default=None,
                   help="read Table I's gains as Nm/rad or Nm/deg (overrides sim_plant/robots/paper2link/control.toml)")
    r.add_argument("--robot", metavar="NAME", default=None,
                   help=f"a robot (sim_plant/robots/NAME: {', '.join(shipped_robots())}) or a robot.toml path, "
                        "with the control.toml beside it; default: paper2link, the paper's arm, from its plant.toml")
    _param_file_args(r)
    r.set_defaults(fn=_cmd_run)


def _add_bench(sub) -> None:
    b = sub.add_parser("bench", help="benchmarks to out/bench/*.json")
    b.add_argument("--out", default="out/bench", help="output folder (default: %(default)s)")
    b.add_argument("--skip", nargs="*", default=[], choices=("plant", "firmware", "fixed_vs_float", "pil", "sweep", "canlayout", "hil", "drive", "dashboard", "dashboard_fault"), help="parts to skip")
    b.set_defaults(fn=_cmd_bench)


def _add_pil(sub) -> None:
    pl = sub.add_parser("pil", help="processor-in-the-loop: the core on QEMU's Cortex-M4 (mps2-an386) against x86, "
                                    "bit for bit, and its cost per step (out/bench/pil.json)")
    pl.add_argument("--out", default="out/bench", help="output folder (default: %(default)s)")
    pl.add_argument("--reps", type=int, default=8, help="runs of each step per measurement (default: %(default)s)")
    pl.add_argument("--short", action="store_true", help="the short case of make test (400 periods, thinned sweeps)")
    pl.set_defaults(fn=_cmd_pil)


def _add_hil(sub) -> None:
    h = sub.add_parser("hil", help="the HIL run over CAN (vcan, or User Mode Linux where the kernel has no CAN)")
    h.add_argument("--all", action="store_true", help=f"every configuration: the six of Sec. V and III.DOB (default: {', '.join(MAIN_CONFIGS)})")
    h.add_argument("--iface", default="vcan0", help="CAN interface (default: %(default)s)")
    h.add_argument("--out", default=None, help="output folder (default: out/hil, out/hil/NAME with --robot)")
    h.add_argument("--robot", metavar="NAME", default=None,
                   help=f"the HIL of a robot (sim_plant/robots/NAME: {', '.join(shipped_robots())}) or a robot.toml "
                        "path: one joint_fw per joint, the control.toml beside it; default: paper2link, the "
                        "paper's arm, from its plant.toml")
    h.add_argument("--mode", choices=("lockstep", "paced"), default="lockstep",
                   help="lockstep: one step per SYNC, deterministic; paced: drivers on their own 1 kHz clock "
                        "(exit status 3 when the run was late beyond its real-time budget: not a result)")
    h.add_argument("--layout", choices=("per_joint", "grouped"), default="grouped",
                   help="the cyclic frames: grouped (layout 2: one CYCLE per group of 3 joints with the "
                        "references, a slim TORQUE_SLIM per joint) or per_joint (layout 1: SETPOINT per joint "
                        "and SYNC, TORQUE with the step telemetry in every frame; firmware/dbc/README.md); "
                        "default: %(default)s")
    h.add_argument("--io-iface", metavar="IFACE", default="vcan1",
                   help="the drives' plant I/O link: each drive reads its encoder and drives its torque on its "
                        "own board, over IFACE (firmware/dbc/plant_io.dbc), and the control bus carries what a "
                        "robot's bus carries; default: %(default)s (made beside the control bus, inside User "
                        "Mode Linux too)")
    h.add_argument("--encoder-on-bus", action="store_true",
                   help="no I/O link: the counts travel in the master's cycle on the control bus (ENCODER frames, "
                        "CYCLE's encoder slots), the mode of the fault suite's ENCODER cases and of a bench drive "
                        "fed by another node's encoder")
    h.add_argument("--cycles", type=int, default=None, metavar="N",
                   help="run only the first N periods of each configuration (a short run; default: the whole trajectory)")
    h.add_argument("--no-auth", action="store_true",
                   help="the drives and the master without authentication (joint_fw --no-auth); by default layout "
                        "2 runs authenticated with keys made for the run: the MACs of firmware/dbc/README.md "
                        "\"Authentication\" on NMT, PARAM_REQUEST, CYCLE, TORQUE_SLIM, HEARTBEAT and EMCY")
    h.add_argument("--inside-bus", action="store_true", help=argparse.SUPPRESS)
    h.add_argument("--compile-only", action="store_true", help=argparse.SUPPRESS)
    _param_file_args(h)
    h.set_defaults(fn=_cmd_hil)


ADD = {"figures": _add_figures, "run": _add_run, "bench": _add_bench, "pil": _add_pil, "hil": _add_hil}


def add_parser(sub, name: str) -> None:
    ADD[name](sub)
