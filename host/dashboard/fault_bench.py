"""How soon does the page show a drive's fault? (`make bench`'s dashboard_fault part, issue 22: a
fault by name within a second of its EMCY.)

`flexjoint dashboard --sim paper2link` on python-can's udp_multicast, its page in chromium, the
drives running; then ROUNDS times: the master's cycle stopped from the page (a dead master), the
drives' EMCY 310 awaited on another process's bus, and the time from the EMCY's arrival there to
the page's node list showing every drive in FAULT with 310 and its name; then the cycle run again,
the faults cleared and the drives started. The tests (tests/test_dashboard.py) check that the page
shows the fault by name; the figure of time is this benchmark's.

    python -m host.dashboard.fault_bench [--out out/bench/dashboard_fault.json] [--rounds 5]
"""
from __future__ import annotations

import argparse
import json
import random
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from playwright.sync_api import Page, sync_playwright

from host.canbus import wire
from host.drive import DriveNetwork
from host.dashboard.probe import node_rows, start_dashboard, status
from host.drive.cli import open_bus

CHROMIUM = "/usr/bin/chromium"
TARGET_S = 1.0
WAIT_S = 60.0
ROUNDS = 5


def _until(what: str, cond, timeout_s: float = WAIT_S, poll_s: float = 0.02):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        got = cond()
        if got:
            return got
        time.sleep(poll_s)
    raise TimeoutError(f"{what} did not happen within {timeout_s:.0f} s")


def _states(pg: Page, state: str) -> None:
    _until(f"both drives {state}", lambda: (lambda r: len(r) == 2 and all(x[1] == state for x in r))(node_rows(pg)))


def _faulted(rows: list[list[str]]) -> bool:
    return len(rows) == 2 and all(r[1] == "FAULT" and r[2].startswith("310 ") for r in rows)


def measure(rounds: int = ROUNDS) -> dict:
    ch = f"239.75.{random.randrange(1, 250)}.{random.randrange(1, 250)}:{random.randrange(45000, 60000)}"
    err = tempfile.TemporaryFile(mode="w+")
    dash, url = start_dashboard(["--sim", "paper2link", "--interface", "udp_multicast", "--channel", ch,
                                 "--seconds", "900"], err)
    shown: list[float] = []
    try:
        with DriveNetwork(open_bus("udp_multicast", ch), own_bus=True) as net, sync_playwright() as pw:
            b = pw.chromium.launch(executable_path=CHROMIUM, headless=True)
            pg = b.new_page(viewport={"width": 1400, "height": 1700})
            pg.goto(url)
            pg.wait_for_function("() => window.Bokeh !== undefined && Bokeh.documents.length > 0", timeout=20_000)
            _states(pg, "PRE_OPERATIONAL")
            for i in range(rounds):
                pg.get_by_role("button", name="Start", exact=True).click()
                _states(pg, "OPERATIONAL")
                time.sleep(1.0)                  # the page plotting, as a person watches it
                emcy = net.stream((wire.Emcy,))
                pg.get_by_role("button", name="Stop the master's cycle").click()
                _until("an EMCY 310", lambda: [s for s in emcy.get(timeout_s=0.02).samples
                                               if s.msg.emcy_error_code == 310], poll_s=0.0)
                t_emcy = time.monotonic()
                net.close_stream(emcy)
                _until("the page showing FAULT 310", lambda: _faulted(node_rows(pg)))
                shown.append(time.monotonic() - t_emcy)
                print(f"round {i + 1}/{rounds}: the fault shown {shown[-1]:.3f} s after its EMCY", flush=True)
                pg.get_by_role("button", name="Run the master's cycle").click()
                _until("the cycle running again", lambda: "the master's cycle runs again" in status(pg))
                pg.get_by_role("button", name="Clear fault", exact=True).click()
                _states(pg, "PRE_OPERATIONAL")
            b.close()
    finally:
        dash.terminate()
        try:
            dash.wait(timeout=15)
        except subprocess.TimeoutExpired:
            dash.kill()
    return {"what": "time from a drive's EMCY 310 (the master's cycle stopped from the page) reaching another "
                    "process on the bus to the page's node list showing every drive in FAULT 310 by name; "
                    "flexjoint dashboard --sim paper2link on udp_multicast, chromium headless",
            "target_s": TARGET_S, "rounds_s": shown, "median_s": statistics.median(shown), "max_s": max(shown),
            "met": max(shown) <= TARGET_S}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m host.dashboard.fault_bench", description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", default="out/bench/dashboard_fault.json")
    ap.add_argument("--rounds", type=int, default=ROUNDS)
    ns = ap.parse_args(argv)
    res = measure(ns.rounds)
    out = Path(ns.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(res, indent=2))
    print(json.dumps({k: v for k, v in res.items() if k != "what"}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
