"""`python -m host sweep SPEC.toml`: the sweep's command line (the parser and what it runs)."""
from __future__ import annotations

import argparse
import json
import os
import signal
import time
from pathlib import Path

from host.errors import ConfigError
from host.paths import REPO
from host.sweep.report import write_report
from host.sweep.runner import run_sweep
from host.sweep.spec import load_spec
from host.sweep.store import ResultStore

DEFAULT_SPEC = REPO / "host" / "sweep" / "studies" / "default.toml"


def _interrupted(signum, frame) -> None:
    raise KeyboardInterrupt(f"signal {signum}")


def run(args: argparse.Namespace) -> int:
    # SIGTERM (a batch system's stop) as Ctrl-C: the rows of every completed task are flushed to
    # disk on the way out, and the same command resumes from them
    signal.signal(signal.SIGTERM, _interrupted)
    if args.workers < 1:
        raise ConfigError(f"--workers: {args.workers} must be at least 1")
    spec = load_spec(args.spec)
    out = Path(args.out)
    timing = None
    if not args.report_only:
        t0 = time.perf_counter()
        load_before = os.getloadavg()[0]
        s = run_sweep(spec, out, workers=args.workers, scheduler=args.scheduler, fresh=args.fresh)
        timing = {"wall_s": s.wall_s, "total_s": time.perf_counter() - t0, "workers": s.workers,
                  "runs_now": s.runs_now, "runs_total": s.runs_total, "runs_per_s": s.runs_per_s,
                  "cpus": len(os.sched_getaffinity(0)),
                  "load_avg_1min_before_after": [round(load_before, 2), round(os.getloadavg()[0], 2)]}
        (out / "timing.json").write_text(json.dumps(timing, indent=1))
        print(f"sweep: {s.runs_now} runs in {s.wall_s:.1f} s on {s.workers} workers ({s.runs_per_s:.1f} runs/s); "
              f"{s.runs_total} in the study")
    elif (out / "timing.json").exists():
        timing = json.loads((out / "timing.json").read_text())
    rows = ResultStore(out / "results", key="task_id").rows()
    falls = ResultStore(out / "free_fall", key="fall_id").rows()
    if not args.no_report:
        path = write_report(spec, rows, falls, out, timing)
        print(f"report: {path}")
    return 0


def add_parser(sub) -> None:
    p = sub.add_parser(
        "sweep", help="robustness sweep on dask: a TOML study of model errors and operating conditions",
        description="Run the study described in SPEC (factors, levels or distributions, configurations, draws, "
                    "seed; host/sweep/studies/default.toml is the worked example) on dask.distributed: a "
                    "LocalCluster of worker processes on this machine, or an existing cluster with --scheduler. "
                    "Rows (one per run, every factor and metric) are written to OUT/results/*.parquet as runs "
                    "complete; run the same command again to resume an interrupted sweep (points on disk are "
                    "skipped). Then OUT/REPORT.md and its plots are written from the results.",
        epilog="Example: python -m host sweep host/sweep/studies/default.toml --workers 2  |  on a cluster: "
               "dask scheduler (on one machine), dask worker tcp://HOST:8786 --nthreads 1 (on each, from a "
               "clone with `make firmware`), then python -m host sweep SPEC --scheduler tcp://HOST:8786")
    p.add_argument("spec", nargs="?", default=str(DEFAULT_SPEC), help="the study, TOML (default: %(default)s)")
    p.add_argument("--out", default="out/sweep", help="output folder (default: %(default)s)")
    p.add_argument("--workers", type=int, default=2,
                   help="worker processes of the LocalCluster, one thread each (default: %(default)s); "
                        "ignored with --scheduler")
    p.add_argument("--scheduler", metavar="ADDRESS", default=None,
                   help="use the existing dask cluster at ADDRESS (e.g. tcp://10.0.0.5:8786) as it is")
    p.add_argument("--fresh", action="store_true", help="delete the results in OUT first instead of resuming")
    p.add_argument("--report-only", action="store_true", help="only write the report from the results on disk")
    p.add_argument("--no-report", action="store_true", help="only run; no REPORT.md")
    p.set_defaults(fn=run)
