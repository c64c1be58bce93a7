"""Does the dashboard disturb the robot? (`make bench`'s dashboard part, issue 22 item 3.)

Inside the bus (User Mode Linux here, with an Ethernet link to this host), the lockstep HIL of
`make hil` (II.FF+PD+VS, layout 2, the drives on their boards over vcan1) with every drive's TRACE
every 10th step (what the dashboard plots): five runs of REPEAT passes one after the other,
alternating without a dashboard and with `flexjoint dashboard` attached to the same bus and its
page open in chromium. The figure is the median rate with the page open against the median
without (target >= 0.9), measured twice: with UML (the robot) on CPU 0 and the dashboard and
chromium (the operator's PC) on CPU 1, as a robot and the PC watching it are two computers; and
with all of them on the same two CPUs. The dashboard and the browser run on this host, as on an
operator's PC with a CAN adapter: the adapter is host.drive.bridge inside UML (its native gateway:
the drives' status frames to the host, a person's requests back). A dashboard server inside UML, on
the one CPU the plant, the master and the drives share, halved the rate (0.48-0.59 measured with
the page open; 0.77-0.94 with no page).

    python -m host.dashboard.bench [--out out/bench/dashboard.json] [--cpus both|separate|shared]
"""
from __future__ import annotations

import argparse
import json
import math
import os
import random
import shutil
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

from playwright.sync_api import sync_playwright

from host.dashboard import probe
from host.hil import bus
from host.hil.rig import prepare_kernels_argv, run_inside
from host.paths import REPO

LIMITS = {"trace_period_periods": 10}
PORT = 5006
ORDER = ("without", "with", "without", "with", "without")   # the machine's load drifts: alternated, medians
CHROMIUM = "/usr/bin/chromium"
WAIT_S = 300.0
# passes of the trajectory (5 s, ~3 s of HIL here) per run, the page open across them: one pass
# was shorter than the page's own start (its plots made at the first TRACE), and a run was over
# before the page drew
REPEAT = 3
GROUP = "239.77.0.1"          # the host's udp_multicast group, routed over UML's link (HostNet.routes)
ROUTE = "239.77.0.0/16"


def _wait_file(path: Path, timeout_s: float, alive=lambda: True) -> None:
    deadline = time.monotonic() + timeout_s
    while not path.exists():
        if not alive():
            raise RuntimeError(f"the other side stopped before {path.name} appeared (its error is above)")
        if time.monotonic() > deadline:
            raise TimeoutError(f"{path.name} did not appear within {timeout_s:.0f} s")
        time.sleep(0.1)


def inside(run_dir: Path, cycles: int | None, group: str) -> int:
    """The runs, inside the bus; for the middle one the gateway of the dashboard on the host (the
    drives' status frames to the host's udp_multicast group over the link). To run_dir/result.json."""
    iface = os.environ.get("FLEXJOINT_IFACE", "vcan0")
    io_iface = os.environ.get("FLEXJOINT_IO_IFACE", "vcan1")
    runs = []
    for i, label in enumerate(ORDER):
        gw = None
        if label == "with":
            gw = subprocess.Popen([sys.executable, "-m", "host.drive.bridge", "--robot-side", f"socketcan:{iface}",
                                   "--tool-side", f"udp_multicast:{group}"],
                                  stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
            print(gw.stdout.readline().strip(), flush=True)
            (run_dir / f"ready-{i}").write_text("bridge up\n")
            _wait_file(run_dir / f"page-open-{i}", WAIT_S, lambda: gw.poll() is None)
        try:
            rates, fpc = [], None
            for _ in range(REPEAT):
                with tempfile.TemporaryDirectory(prefix="flexjoint-dash-bench-") as tmp:
                    m = run_inside(["II.FF+PD+VS"], iface, Path(tmp), compare=False, grouped=True, io_iface=io_iface,
                                   limits=LIMITS, cycles=cycles, progress=lambda s: None)
                rates.append(m["cycles_per_s"])
                fpc = m["frames_per_cycle"]
            # the trajectory's periods per second over the REPEAT passes (harmonic mean: the time they took)
            rate = len(rates) / sum(1.0 / r for r in rates)
            runs.append({"run": i, "dashboard": label, "cycles_per_s": rate, "passes_cycles_per_s": rates,
                         "frames_per_cycle": fpc})
            print(f"run {i} ({label} the dashboard): {rate:.0f} cycles/s (passes {', '.join(f'{r:.0f}' for r in rates)})",
                  flush=True)
        finally:
            if gw is not None:
                (run_dir / f"run-done-{i}").write_text("done\n")
                _wait_file(run_dir / f"page-closed-{i}", 60.0)
                gw.terminate()
                try:
                    print(gw.communicate(timeout=15)[0].strip(), flush=True)
                except subprocess.TimeoutExpired:
                    gw.kill()
    (run_dir / "result.json").write_text(json.dumps(runs))
    return 0


def update_rate(updates: list[list[float]]) -> dict:
    """The page's updates a second while the robot's stream flows, from (time in s, newest cycle
    index shown) at each update the page took. The server streams only what is new: between the
    passes of a run (the drives stopped, the next pass's processes starting) there is nothing to
    draw, and a rate over the whole time the page was open counts those pauses as missed updates.
    A pause is a gap after which the cycle index starts over (a new pass); every other gap, however
    long, is the page's or the server's own and counts."""
    gaps, pauses = [], []
    for (t0, k0), (t1, k1) in zip(updates, updates[1:]):
        (pauses if k1 < k0 else gaps).append(t1 - t0)
    q = statistics.quantiles(gaps, n=20) if len(gaps) >= 2 else [math.nan] * 19
    return {"page_updates": len(updates),
            "page_updates_per_s": len(gaps) / sum(gaps) if gaps and sum(gaps) > 0 else 0.0,
            "update_interval_ms": {"median": 1e3 * statistics.median(gaps) if gaps else math.nan,
                                   "p95": 1e3 * q[18], "max": 1e3 * max(gaps, default=math.nan)},
            "pauses_between_passes_s": [round(g, 2) for g in pauses]}


def _chromium_cpu_s() -> float:
    """CPU seconds of every chromium process of this host, so far."""
    tick, total = os.sysconf("SC_CLK_TCK"), 0.0
    for pid in filter(str.isdigit, os.listdir("/proc")):
        try:
            if b"chromium" not in Path(f"/proc/{pid}/cmdline").read_bytes():
                continue
            f = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue           # the process ended between the listing and the read: nothing to count
        total += (int(f[11]) + int(f[12])) / tick
    return total


def _watch_page(start_dashboard, i: int, run_dir: Path, page_log: dict, alive) -> None:
    """This host's side: the dashboard, and its page open in chromium while run i runs."""
    _wait_file(run_dir / f"ready-{i}", WAIT_S, alive)
    url = start_dashboard()
    with sync_playwright() as pw:
        b = pw.chromium.launch(executable_path=CHROMIUM, headless=True)
        try:
            pg = b.new_page(viewport={"width": 1400, "height": 1400})
            errors: list[str] = []
            pg.on("console", lambda m: errors.append(m.text) if m.type == "error" else None)
            pg.goto(url)
            pg.wait_for_function("() => window.Bokeh !== undefined && Bokeh.documents.length > 0", timeout=60_000)
            # the drives exist only while the run runs (run_inside starts and stops them): the page is
            # open from before the run's first frame to after its last
            # the page's update rate as the page itself sees it: the rows streamed into node 1's
            # plots (one stream an update of the server, every update_ms at most), counted in the page
            # (polling the page from here waits behind its paint and undercounts; a count of the
            # PATCH-DOC messages overcounts, one message per joint's stream)
            pg.evaluate("() => { window.__fj_streams = []; const hook = setInterval(() => { "
                        "const s = Bokeh.documents[0].get_model_by_name('trace_1'); if (s) { "
                        "s.streaming.connect(() => window.__fj_streams.push([performance.now() / 1000, s.data.k[s.data.k.length - 1]])); "
                        "clearInterval(hook) } }, 20) }")
            (run_dir / f"page-open-{i}").write_text("open\n")
            t0 = time.monotonic()
            cpu0 = _chromium_cpu_s()
            ks, nodes = [], 0
            while not (run_dir / f"run-done-{i}").exists() and alive():
                got = pg.evaluate("() => { const d = Bokeh.documents[0]; const s = d.get_model_by_name('trace_1'); "
                                  "const n = d.get_model_by_name('nodes'); "
                                  "return [s && s.data.k.length ? s.data.k[s.data.k.length - 1] : -1, "
                                  "n.data.node.length] }")
                ks.append((time.monotonic() - t0, got[0]))
                nodes = max(nodes, got[1])
                time.sleep(0.1)
            span = time.monotonic() - t0
            shown = [(t, k) for t, k in ks if k >= 0]
            page_log.update({"page_open_s": span, "polls": len(ks), "drives_shown": nodes,
                             "trace_k_shown": [shown[0][1], shown[-1][1]] if shown else None,
                             **update_rate(pg.evaluate("() => window.__fj_streams")),
                             # every chromium process of this host: the bench runs one
                             "chromium_cpu_cores": (_chromium_cpu_s() - cpu0) / span if span else 0.0,
                             "console_errors": errors})
            out = REPO / "out" / "dashboard"
            out.mkdir(parents=True, exist_ok=True)
            pg.screenshot(path=str(out / f"attached-to-hil-run{i}.png"), full_page=True)
        finally:
            b.close()
            (run_dir / f"page-closed-{i}").write_text("closed\n")


def measure(cycles: int | None = None, separate_cpus: bool = True) -> dict:
    """The five runs; `separate_cpus`: UML (the robot) on CPU 0, the dashboard and chromium (the
    operator's PC) on CPU 1, as a robot and the PC watching it are two computers."""
    pin = separate_cpus
    mine = os.sched_getaffinity(0)
    if pin and not {0, 1} <= mine:
        raise RuntimeError(f"separate CPUs need CPUs 0 and 1; this process may run on {sorted(mine)} "
                           f"(--cpus shared measures without them)")
    run_dir = Path(tempfile.mkdtemp(prefix="dash-bench-", dir=REPO / "out"))
    page_log: dict = {}
    result: dict = {}
    group = f"{GROUP}:{random.randrange(45000, 60000)}"
    procs: dict[str, subprocess.Popen] = {}

    def start_dashboard() -> str:
        # once the link and its route exist: the multicast group is joined on the interface its
        # route names at the time of the join
        if "dash" in procs:
            return procs["url"]
        procs["err"] = tempfile.TemporaryFile(mode="w+")
        procs["dash"], procs["url"] = probe.start_dashboard(
            ["--interface", "udp_multicast", "--channel", group], procs["err"])
        return procs["url"]

    def on_bus() -> None:
        if pin:
            os.sched_setaffinity(0, {0})        # this thread's children: UML, the robot, on CPU 0
        argv = [sys.executable, "-m", "host.dashboard.bench", "--inside", str(run_dir), "--group", group]
        if cycles is not None:
            argv += ["--cycles", str(cycles)]
        result["bus"] = bus.run_on_bus(argv, iface="vcan0", io_iface="vcan1", cwd=str(REPO), timeout_s=1200.0,
                                       host_net=bus.HostNet(routes=(ROUTE,)), prepare=prepare_kernels_argv((None,)))

    t = threading.Thread(target=on_bus, name="dashboard-bench-bus")
    t.start()
    if pin:
        os.sched_setaffinity(0, {1})            # the operator's side: the dashboard, chromium, on CPU 1
    try:
        for i, label in enumerate(ORDER):
            if label == "with":
                page_log[f"run {i}"] = {}
                _watch_page(start_dashboard, i, run_dir, page_log[f"run {i}"], t.is_alive)
    finally:
        t.join()
        if "dash" in procs:
            procs["dash"].terminate()
            procs["dash"].wait(timeout=15)
        os.sched_setaffinity(0, mine)
    try:
        r = result.get("bus")
        if r is None or r.returncode != 0:
            raise RuntimeError(f"the runs inside the bus failed: {r}")
        runs = json.loads((run_dir / "result.json").read_text())
    finally:
        shutil.rmtree(run_dir, ignore_errors=True)
    without = [x["cycles_per_s"] for x in runs if x["dashboard"] == "without"]
    with_ = [x["cycles_per_s"] for x in runs if x["dashboard"] == "with"]
    return {"cpus": "separate: UML on CPU 0, the dashboard and chromium on CPU 1" if pin else
                    "shared: UML, the dashboard and chromium on the same two CPUs",
            "transport": r.method, "order": list(ORDER), "runs": runs,
            "ratio_with_page_open": statistics.median(with_) / statistics.median(without),
            "ratio_spread": [min(with_) / max(without), max(with_) / min(without)],
            "page": page_log}


def measure_both(out_json: Path, cycles: int | None = None, modes: tuple[bool, ...] = (True, False)) -> dict:
    res: dict = {"what": "lockstep HIL rate, II.FF+PD+VS, layout 2 on the I/O link, TRACE every 10th step, "
                         f"{REPEAT} passes a run; the dashboard and its page in chromium on the host, attached "
                         "to the bus inside UML through host.drive.bridge's native gateway (the drives' status "
                         "frames over UML's link to the host)",
                 "ratio_target": 0.9, "modes": {}}
    for separate in modes:
        name = "separate_cpus" if separate else "shared_cpus"
        print(f"== {name}", flush=True)
        res["modes"][name] = measure(cycles, separate)
    first = next(iter(res["modes"].values()))
    # the robot and the operator's PC are two computers: the figure is the separate CPUs' one when measured
    res["ratio_with_page_open"] = res["modes"].get("separate_cpus", first)["ratio_with_page_open"]
    out_json.parent.mkdir(parents=True, exist_ok=True)
    out_json.write_text(json.dumps(res, indent=2))
    return res


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m host.dashboard.bench", description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", default="out/bench/dashboard.json")
    ap.add_argument("--cycles", type=int, default=None, help="periods per run (default: the whole trajectory)")
    ap.add_argument("--cpus", choices=("both", "separate", "shared"), default="both",
                    help="separate: UML on CPU 0, the dashboard and chromium on CPU 1 (a robot and the PC "
                         "watching it are two computers); shared: all on both CPUs; both (default)")
    ap.add_argument("--inside", metavar="DIR", default=None, help=argparse.SUPPRESS)
    ap.add_argument("--group", default=None, help=argparse.SUPPRESS)
    ns = ap.parse_args(argv)
    if ns.inside:
        return inside(Path(ns.inside), ns.cycles, ns.group)
    modes = {"both": (True, False), "separate": (True,), "shared": (False,)}[ns.cpus]
    res = measure_both(Path(ns.out), ns.cycles, modes)
    print(json.dumps({"ratio_with_page_open": res["ratio_with_page_open"], "ratio_target": res["ratio_target"],
                      **{m: {k: v for k, v in r.items() if k in ("ratio_with_page_open", "ratio_spread", "cpus")}
                         for m, r in res["modes"].items()}}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
