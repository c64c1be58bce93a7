"""`flexjoint commission`: a joint from drives on a bus to identified, designed, verified, stored and
validated parameters (README "Commissioning")."""
from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

from host.commission import report
from host.commission.design import APPROACHES
from host.commission.run import RATED_PAYLOAD_KG, Commissioning, Options, model_files, paper_arm_prior
from host.commission.study import HIDDEN_SEEDS, run_study
from host.commission.target import SimulatedRobot
from host.errors import CommissionFailed, CommissionRefused, ConfigError
from host.hil.session import nodes_for
from host.ident import pipeline
from host.ident import report as ident_report
from sim_plant.params import load_plant_params


def add_parser(sub) -> None:
    p = sub.add_parser("commission", help="commission a robot's drives: identify, design the gains, verify, STORE, validate",
                       description=(
        "Checks the drives (scan, state, parameter CRC; refuses a drive in FAULT), runs the identification "
        "experiments over the bus and fits them, designs the gains of the approach from the identified model "
        "(README \"How the gains are designed\"), verifies their robustness on dask around the identified "
        "model before it writes anything, writes each drive's block, STOREs it and checks its CRC in "
        "HEARTBEAT (and after a RESET_NODE boots it from storage), runs a validation trajectory over the bus "
        "and writes out/commission/ROBOT/REPORT.md, metrics.json, plots and the stored parameter files. "
        "Exit status 0: commissioned; 4: refused (nothing stored, the report says why); 5: failed after "
        "storing (the report names the drives that hold the new block and why); 2: bad input."),
        epilog="The robot is simulated: the firmware's node layer per drive on python-can's virtual bus, the "
               "plant behind the boards (Table II, or --true-plant / --hidden); its fixtures (the link off, "
               "clamped, a calibration encoder) are the lab's.")
    p.add_argument("--robot", default="paper2link", help="the robot (default: %(default)s; the identification "
                                                          "is built for the paper's arm)")
    p.add_argument("--nodes", default=None, help="the drives' node ids, comma-separated (default: 1..n)")
    p.add_argument("--approach", default="III.DOB", choices=APPROACHES, help="the control approach (default: %(default)s)")
    p.add_argument("--out", default="out/commission", help="output folder; the report goes to OUT/ROBOT (default: %(default)s)")
    p.add_argument("--payload-kg", type=float, default=None,
                   help="the rated payload the verification holds to, kg (default: the robot's, "
                        + ", ".join(f"{k} {v:g}" for k, v in RATED_PAYLOAD_KG.items()) + ")")
    p.add_argument("--draws", type=int, default=32, help="verification plants within the intervals (default: %(default)s)")
    p.add_argument("--seed", type=int, default=1, help="seed of the experiments' noise and the draws (default: %(default)s)")
    p.add_argument("--workers", type=int, default=2, help="dask workers and fit processes (default: %(default)s)")
    p.add_argument("--model", metavar="DIR", default=None,
                   help="skip the experiments: the identified model of a previous commissioning (DIR with its "
                        "plant.toml and identification.json, e.g. out/commission/paper2link)")
    p.add_argument("--study", action="store_true",
                   help="instead: commission Table II and the hidden plants of --study-seeds for every approach "
                        "(issue 24 item 3; `make commission-study`): OUT/study/REPORT.md, metrics.json")
    p.add_argument("--study-seeds", type=int, nargs="+", default=list(HIDDEN_SEEDS), metavar="SEED",
                   help="the hidden plants' seeds of --study (default: %(default)s)")
    src = p.add_mutually_exclusive_group()
    src.add_argument("--true-plant", metavar="TOML", default=None,
                     help="the simulated robot's true plant (default: the robot's plant.toml, Table II)")
    src.add_argument("--hidden", type=int, metavar="SEED", default=None,
                     help="a hidden true plant drawn from SEED within the identification's ranges "
                          "(host.ident.pipeline.hidden_plant)")
    p.set_defaults(fn=main)


def _nodes(text: str | None, n: int) -> tuple[int, ...]:
    if text is None:
        return tuple(nodes_for(n))
    try:
        nodes = tuple(int(x) for x in text.split(","))
    except ValueError:
        raise ConfigError(f"--nodes {text}: comma-separated node ids, e.g. 1,2") from None
    if len(nodes) != n or len(set(nodes)) != n or not all(1 <= x <= 127 for x in nodes):
        raise ConfigError(f"--nodes {text}: {n} distinct node ids in 1..127, one per joint of the robot")
    return nodes


def main(args: argparse.Namespace) -> int:
    for flag, v in (("--seed", args.seed), ("--hidden", args.hidden), ("--payload-kg", args.payload_kg)):
        if v is not None and not (math.isfinite(v) and v >= 0):
            raise ConfigError(f"{flag} {v}: a number >= 0")
    if any(x < 0 for x in args.study_seeds):
        raise ConfigError(f"--study-seeds {args.study_seeds}: numbers >= 0")
    if Path(args.out).exists() and not Path(args.out).is_dir():
        raise ConfigError(f"--out {args.out}: a file is there, not a folder")
    opts = Options(robot=args.robot, approach=args.approach, out=Path(args.out), payload_kg=args.payload_kg,
                   draws=args.draws, seed=args.seed, workers=args.workers,
                   model=None if args.model is None else Path(args.model))
    if opts.draws < 1 or opts.workers < 1:
        raise ConfigError("--draws and --workers: at least 1")
    if args.study:
        result = run_study(Path(args.out) / "study", opts, seeds=tuple(args.study_seeds),
                           progress=lambda s: print(s, flush=True))
        print(f"commission study: {Path(args.out) / 'study' / 'REPORT.md'} ({result['wall_s'] / 60:.1f} min)")
        return 0
    prior = paper_arm_prior(args.robot)
    nodes = _nodes(args.nodes, prior.n_joints)
    if opts.model is not None:
        model_files(opts.model)             # refused before the robot starts
    if args.hidden is not None:
        true = pipeline.hidden_plant(prior.plant, args.hidden)
    elif args.true_plant is not None:
        true = load_plant_params(args.true_plant)
    else:
        true = prior.plant
    with SimulatedRobot(true, nodes, prior.joints) as robot:
        c = Commissioning(robot, opts, progress=lambda s: print(s, flush=True))
        refused: CommissionRefused | CommissionFailed | None = None
        try:
            rec = c.run()
        except (CommissionRefused, CommissionFailed) as e:
            refused, rec = e, c.rec
            rec.refused = rec.refused or [str(e), *e.reasons]
            rec.failed_after_store = isinstance(e, CommissionFailed)
        plots = []
        if c.ident is not None:
            plots = [f"identification/{p}" for p in ident_report.plots(c.ident, prior.plant, None,
                                                                        opts.folder / "identification", "")]
        path = report.write(rec, opts, plots)
    print(f"commission: {path}, {opts.folder / 'metrics.json'} ({sum(rec.steps_s.values()):.0f} s)")
    if refused is not None:
        print(f"{'failed' if isinstance(refused, CommissionFailed) else 'refused'}: {refused}", file=sys.stderr)
        for r in refused.reasons:
            print(f"  {r}", file=sys.stderr)
        return 5 if isinstance(refused, CommissionFailed) else 4
    return 0
