"""A sweep on dask.distributed: by default a LocalCluster of worker processes on this machine,
or an existing cluster by its scheduler address, unchanged. Every design point is one task
(all configurations on one model); rows are written as tasks complete, a resumed sweep skips
the points on disk, and the design depends on the seed alone, so the results are the same
whatever the number of workers.

    summary = run_sweep(spec, Path("out/sweep"), workers=2)          # LocalCluster
    summary = run_sweep(spec, Path("out/sweep"), scheduler="tcp://10.0.0.5:8786")
"""
from __future__ import annotations

import contextlib
import importlib.util
import logging
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Iterator

from distributed import Client, LocalCluster, as_completed

from host.loop.batch import run_batch
from host.loop.runs import feedforward_for, is_paper_robot, load_setup
from host.sweep.design import expand
from host.sweep.freefall import FreeFallTask, run_free_fall_task
from host.sweep.model import run_task, tasks_for
from host.sweep.spec import SweepSpec
from host.sweep.store import ResultStore

FLUSH_EVERY_S = 5.0
HAS_BOKEH = importlib.util.find_spec("bokeh") is not None
Progress = Callable[[str], None]


@dataclass(frozen=True)
class SweepSummary:
    runs_total: int
    runs_done_before: int          # on disk when this call started (a resumed sweep)
    runs_now: int                  # run by this call
    wall_s: float
    workers: int
    dashboard: str

    @property
    def runs_per_s(self) -> float:
        return self.runs_now / self.wall_s if self.wall_s > 0 else 0.0


@contextlib.contextmanager
def dask_client(scheduler: str | None = None, workers: int = 2, silence: int = logging.ERROR) -> Iterator[Client]:
    """A client of the cluster at `scheduler`, or of a LocalCluster of `workers` single-threaded
    processes (dashboard on a free port when bokeh is installed) whose logs below `silence` are not
    shown (logging.CRITICAL: a worker's heartbeat that races the cluster's close logs a
    CommClosedError traceback at ERROR; a task's own failure comes back through its future)."""
    if scheduler:
        with Client(scheduler) as client:
            yield client
        return
    with LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=":0",
                      silence_logs=silence) as cluster, Client(cluster) as client:
        yield client


def _dashboard(client: Client) -> str:
    """The dashboard's address where this machine can serve it (distributed's dashboard needs
    bokeh, which the project does not install: the progress line serves instead)."""
    if not HAS_BOKEH:
        return ""
    try:
        return client.dashboard_link or ""
    except (KeyError, AttributeError):      # a scheduler without a dashboard: the progress line serves
        return ""


class ProgressLine:
    """'[ 12 s] 120/2226 runs, 9.7 runs/s, ETA 3.6 min' every few seconds (one line, redrawn on a tty)."""

    def __init__(self, total: int, label: str, out=sys.stderr, every_s: float = 2.0) -> None:
        self.total, self.label, self.out, self.every = total, label, out, every_s
        self.t0 = time.perf_counter()
        self.last = 0.0
        self.tty = hasattr(out, "isatty") and out.isatty()

    def update(self, done: int, force: bool = False) -> None:
        now = time.perf_counter() - self.t0
        if not force and now - self.last < self.every:
            return
        self.last = now
        rate = done / now if now > 0 else 0.0
        eta = (self.total - done) / rate / 60 if rate > 0 else float("nan")
        msg = (f"[{now:6.1f} s] {self.label}: {done}/{self.total} runs, {rate:.1f} runs/s, "
               f"ETA {eta:.1f} min")
        print(("\r" + msg) if self.tty else msg, end="" if self.tty and not force else "\n",
              file=self.out, flush=True)


def _drain(client: Client, fn, tasks: list, key_of, store: ResultStore, runs_per_task: int,
           label: str, prefix: str) -> int:
    """Submit the tasks, write their rows as they complete; returns the number of runs."""
    futures = [client.submit(fn, t, key=f"{prefix}-{key_of(t)}", pure=False, priority=-i)
               for i, t in enumerate(tasks)]
    bar = ProgressLine(len(tasks) * runs_per_task, label)
    done, last_flush = 0, time.perf_counter()
    try:
        for fut in as_completed(futures):
            rows = fut.result()
            store.add(rows)
            done += len(rows)
            bar.update(done)
            if time.perf_counter() - last_flush > FLUSH_EVERY_S:
                store.flush()
                last_flush = time.perf_counter()
    finally:
        store.flush()          # an interrupted sweep keeps what completed
        for f in futures:
            f.release()
    bar.update(done, force=True)
    return done


def run_sweep(spec: SweepSpec, out: Path, workers: int = 2, scheduler: str | None = None,
              fresh: bool = False, progress: Progress = print, client: Client | None = None) -> SweepSummary:
    """Every point of the spec not yet in out/results (and the free falls not yet in
    out/free_fall), on dask; the rows land in Parquet parts as they complete."""
    paper = is_paper_robot(spec.robot)
    setup = load_setup(mass_convention=spec.mass_convention if paper else None, robot=spec.robot)
    tasks = tasks_for(spec, expand(spec, setup))
    store = ResultStore(out / "results", key="task_id")
    store.claim(spec.fingerprint, fresh)
    done = store.done()
    todo = [t for t in tasks if t.task_id not in done]
    falls = ([FreeFallTask(m, pose, spec.free_fall.t_end_s) for m in spec.free_fall.mass_conventions
              for pose in spec.free_fall.initial_poses_deg] if spec.free_fall else [])
    fstore = ResultStore(out / "free_fall", key="fall_id")
    fstore.claim(spec.fingerprint, fresh)
    fdone = fstore.done()
    falls = [f for f in falls if f.fall_id not in fdone]
    n_cfg = len(spec.configs)
    progress(f"sweep {spec.name}: {len(tasks)} models (points x gain readings) x {n_cfg} configurations = "
             f"{len(tasks) * n_cfg} runs, {len(done) * n_cfg} on disk, {len(todo) * n_cfg} to run; "
             f"{len(falls)} free falls to run")
    with contextlib.ExitStack() as stack:
        if client is None:
            client = stack.enter_context(dask_client(scheduler, workers))
        n_workers = len(client.scheduler_info().get("workers", {}))
        dash = _dashboard(client)
        progress(f"dask: {n_workers} workers at {client.scheduler.address}" +
                 (f", dashboard {dash}" if dash else " (no dashboard: install bokeh for one; progress below)"))
        t0 = time.perf_counter()
        ran = _drain(client, run_task, todo, lambda t: t.task_id, store, n_cfg,
                     "closed-loop runs", f"sweep-{spec.fingerprint}")
        wall = time.perf_counter() - t0
        if falls:
            _drain(client, run_free_fall_task, falls, lambda t: t.fall_id, fstore, 1, "free falls",
                   f"fall-{spec.fingerprint}")
    return SweepSummary(runs_total=len(tasks) * n_cfg, runs_done_before=len(done) * n_cfg, runs_now=ran,
                        wall_s=wall, workers=n_workers, dashboard=dash)


def warm_up() -> bool:
    """Compile the batch loop in this process (client.run(warm_up) on every worker before timing)."""
    setup = load_setup()
    ff = feedforward_for(setup)
    run_batch("II.FF+PD+VS", ff, setup.robot, setup.joints)
    return True
