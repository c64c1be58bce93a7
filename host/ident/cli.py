"""`python -m host identify`: the identification experiments over the HIL, the fit, the parameter
files, the validation on hidden parameter sets and the report (README "Identification")."""
from __future__ import annotations

import argparse
import dataclasses
import shutil
import sys
import time
from pathlib import Path

from host.errors import BusError, IdentificationError, RigError
from host.hil import bus
from host.ident import fit, pipeline, report, runner
from host.ident.description import load_description
from host.ident.experiments import TORQUE_NOISE_NM, default_plan
from host.ident.logdata import LogFrames, count_dropped
from host.paths import CONTROL_TOML, REPO
from host.loop.runs import load_setup
from sim_plant.params import PlantParams, load_plant_params

CRITERIA = {"rel_error": 0.05, "closed_loop_ratio": 1.10}
RESOLUTION_BITS = (14, 16, 18, 20, 22, 24)


def add_parser(sub) -> None:
    p = sub.add_parser("identify", help="identify friction and torsion parameters from logged CAN data "
                                        "(experiments over the HIL, or a user's own log)",
                       description=(
        "Without --log: runs the identification experiments (decoupled drive: friction and inertia; "
        "clamped link with the 14-bit encoder and with a 24-bit calibration encoder: torsion) through "
        "joint_fw drivers on the CAN bus against the plant simulator, every frame in a candump log, "
        "then fits the parameters from the log alone and writes plant.toml/control.toml for "
        "`python -m host run`/`make hil`, the closed-loop check, plots, metrics.json and REPORT.md. "
        "With --log and --description: fits a log you recorded on your own robot (README "
        "\"Identification\" says what to record)."))
    p.add_argument("--out", default="out/identify", help="output folder (default: %(default)s)")
    p.add_argument("--log", default=None, help="candump -L log of your own experiments (fit only); read instead "
                                               "of the description's `log`")
    p.add_argument("--description", default=None, help="the experiment description TOML that comes with --log")
    p.add_argument("--true-plant", default=None, metavar="TOML",
                   help="the simulated plant of the experiments (default: Table II); with --log: the "
                        "true parameters to compare with, if known")
    p.add_argument("--prior-plant", default=None, metavar="TOML",
                   help="the model before identification: gamma and the links, which are not "
                        "identified (default: sim_plant/robots/paper2link/plant.toml)")
    p.add_argument("--control-params", default=None, metavar="TOML", help="the control TOML the drivers use")
    p.add_argument("--hidden", type=int, default=0, metavar="N",
                   help="also identify N seeded hidden parameter sets (on a MemoryBus) and validate")
    p.add_argument("--seed", type=int, default=1, help="seed of the hidden sets and the torque noise")
    p.add_argument("--noise-nm", type=float, default=TORQUE_NOISE_NM,
                   help="white torque noise the plant adds per period, Nm RMS (default: %(default)s)")
    p.add_argument("--in-memory", action="store_true",
                   help="run the experiments on a MemoryBus (the drivers' C node layer through cffi) "
                        "instead of the CAN bus")
    p.add_argument("--iface", default="vcan0", help="the control bus (default: %(default)s)")
    p.add_argument("--io-iface", metavar="IFACE", default="vcan1",
                   help="the drives' plant I/O link: each drive reads its encoder on its board over IFACE, "
                        "and the fit reads the drives' TRACE on the control bus (default: %(default)s, made "
                        "beside the control bus)")
    p.add_argument("--inside-bus", action="store_true", help=argparse.SUPPRESS)
    p.add_argument("--resolution-study", nargs="*", type=int, default=None, metavar="BITS",
                   help="also run the clamped-link experiment with a motor encoder of each resolution "
                        f"(bits; none given: {' '.join(map(str, RESOLUTION_BITS))}) on the main set's "
                        "plant and show which one identifies the torsion")
    p.add_argument("--workers", type=int, default=2, help="processes for the per-joint fits (default: 2)")
    p.set_defaults(fn=main)


def _say(s: str) -> None:
    print(s, flush=True)


def _fit_set(name: str, desc_path: Path, prior: PlantParams, true: PlantParams | None, control: Path | None,
             out: Path, workers: int, path_label: str, experiments_wall_s: float, log: Path | None = None) -> dict:
    desc = load_description(desc_path)
    if log is not None:
        # the log the user names is the one read: the description's `log =` is where it was written
        desc = dataclasses.replace(desc, log=log.resolve())
    _say(f"[{name}] fitting {desc.log} ({desc_path})")
    ident = pipeline.identify(desc, prior, workers=workers, progress=_say)
    folder = (out / name).resolve()
    folder.mkdir(parents=True, exist_ok=True)
    plant_toml = folder / "plant.toml"
    ip, missing = pipeline.write_identified_plant(
        plant_toml, prior, ident, f"Identified by `python -m host identify` from {desc.log.name} ({name}).\n"
                                  "Friction and J: the decoupled segment; torsion: the finest clamped segment (REPORT.md).\n")
    for r in missing:
        _say(f"[{name}] {r.text()}")
    control_toml = folder / "control.toml"
    shutil.copyfile(control if control is not None else CONTROL_TOML, control_toml)
    pipeline.joint_params_loadable(plant_toml, control_toml)
    s: dict = {"path": path_label, "experiments_wall_s": experiments_wall_s, "fit_wall_s": ident.wall_s,
               "log": _log_metrics(ident.log),
               "not_identified": [dataclasses.asdict(r) | {"text": r.text()} for r in missing],
               "plant_toml": str(plant_toml), "control_toml": str(control_toml),
               "identified": {str(j): {**f.friction.value, **f.torsion[f.torsion_source].value}
                              for j, f in ident.fits.items()},
               "torsion_source": {str(j): f.torsion_source for j, f in ident.fits.items()}}
    if true is not None:
        s["comparison"] = pipeline.comparison(true, ident)
        _say(f"[{name}] closed loop: I.full and II.FF+PD+VS with the identified vs the true model")
        s["closed_loop"] = pipeline.closed_loop(true, ip, control_toml, folder / "models")
        s["true"] = true.as_dict()
        errs = pipeline.identifiable_errors(s["comparison"])
        worst = max(errs, key=lambda e: e[2])
        _say(f"[{name}] worst identified parameter: joint {worst[0]} {worst[1]} {100 * worst[2]:.2f} %; "
             f"closed-loop ratio (worst) {pipeline.worst_ratio(s['closed_loop']):.4f}")
    s["plots"] = [f"{name}/{p}" for p in report.plots(ident, prior, true, folder, "")]
    return s


def _log_metrics(log: LogFrames) -> dict:
    return {"frames_judged": log.checked, "dropped": count_dropped(log.dropped), "skipped_lines": log.skipped,
            "not_e2e_protected": list(log.unprotected), "summary": log.summary()}


def _user_files(args: argparse.Namespace) -> tuple[Path, Path]:
    """--log and --description, both there, before anything else runs."""
    if args.description is None:
        raise IdentificationError("--log needs --description (README \"Identification\")")
    for flag, v in (("--log", args.log), ("--description", args.description)):
        if not Path(v).is_file():
            raise IdentificationError(f"{flag} {v}: no such file")
    return Path(args.log), Path(args.description)


def main(args: argparse.Namespace) -> int:
    out = Path(args.out)
    user = _user_files(args) if args.log is not None else None
    prior_setup = load_setup(plant_toml=args.prior_plant, control_toml=args.control_params)
    prior = prior_setup.plant
    control = Path(args.control_params) if args.control_params else None
    true = load_plant_params(args.true_plant) if args.true_plant else None
    plan = default_plan(prior_setup.ts_s, prior.encoder.counts_per_rev)
    if args.inside_bus:
        runner.run_on_iface(plan, true if true is not None else load_plant_params(), prior_setup, args.iface,
                            out, seed=args.seed, noise_nm=args.noise_nm, progress=_say, io_iface=args.io_iface)
        return 0
    t_all = time.perf_counter()
    metrics: dict = {"criteria": CRITERIA, "sets": {}}
    if user is not None:
        log, desc_path = user
        metrics["sets"]["log"] = _fit_set("log", desc_path, prior, true, control, out, args.workers,
                                          f"user log {log}", 0.0, log=log)
    else:
        true = true if true is not None else load_plant_params()
        t0 = time.perf_counter()
        folder = out / "table2" / "experiments"
        if args.in_memory:
            desc = runner.run_in_memory(plan, true, prior_setup, folder, seed=args.seed, noise_nm=args.noise_nm,
                                        progress=_say)
            label = "MemoryBus (C node layer)"
        else:
            argv = [sys.executable, "-m", "host", "identify", "--inside-bus", "--iface", args.iface,
                    "--io-iface", args.io_iface, "--out", str(folder), "--seed", str(args.seed), "--noise-nm", repr(args.noise_nm)]
            for flag, v in (("--true-plant", args.true_plant), ("--control-params", args.control_params)):
                if v:
                    argv += [flag, v]
            _say(f"experiments on the robot's bus ({args.iface}, layout 2; the plant I/O link {args.io_iface}), "
                 "joint_fw drivers tracing every step, the control bus logged")
            try:
                res = bus.run_on_bus(argv, iface=args.iface, timeout_s=1200.0, cwd=str(REPO), io_iface=args.io_iface)
            except bus.BusUnavailable as e:
                raise BusError(str(e)) from e
            if res.returncode != 0:
                raise RigError(f"the identification experiments failed on the bus ({res.method}) with exit "
                               f"status {res.returncode}")
            desc = folder / "experiments.toml"
            label = f"HIL over {res.method} ({res.iface})"
        metrics["sets"]["table2"] = _fit_set("table2", desc, prior, true, control, out, args.workers, label,
                                             time.perf_counter() - t0)
    if args.resolution_study is not None and args.log is None:
        bits = tuple(args.resolution_study) or RESOLUTION_BITS
        _say(f"[resolution] the clamped-link experiment with {', '.join(f'{b}-bit' for b in bits)} encoders")
        t0 = time.perf_counter()
        friction = {int(j): {n: v for n, v in vals.items() if n in fit.FRICTION}
                    for j, vals in metrics["sets"]["table2"]["identified"].items()}
        metrics["resolution_study"] = {
            "noise_nm": args.noise_nm, "plant": "table2",
            "results": pipeline.resolution_study(true, prior_setup, prior, friction, bits, out / "resolution",
                                                 args.noise_nm, args.seed, args.workers, progress=_say),
            "wall_s": time.perf_counter() - t0}
    for i in range(args.hidden):
        name = f"hidden{i + 1}"
        hp = pipeline.hidden_plant(load_plant_params(), args.seed * 1000 + i)
        t0 = time.perf_counter()
        _say(f"[{name}] experiments on a MemoryBus (hidden set, seed {args.seed * 1000 + i})")
        desc = runner.run_in_memory(plan, hp, prior_setup, out / name / "experiments", seed=args.seed + i,
                                    noise_nm=args.noise_nm, progress=_say)
        metrics["sets"][name] = _fit_set(name, desc, prior, hp, control, out, args.workers,
                                         "MemoryBus (C node layer)", time.perf_counter() - t0)
    metrics["wall_s"] = time.perf_counter() - t_all
    report.write_report(metrics, out)
    _say(f"identify: {len(metrics['sets'])} set(s) in {metrics['wall_s']:.1f} s; {out}/REPORT.md, metrics.json")
    return 0
