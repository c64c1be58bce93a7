"""A `flexjoint dashboard` started as a user starts it, and what its page shows as a person reads
it: the one place the benchmarks (bench.py, fault_bench.py) and tests/test_dashboard.py start a
server and read its status line and node list."""
from __future__ import annotations

import select
import subprocess
import sys
from typing import IO

from playwright.sync_api import Page

from host.paths import REPO

START_S = 300.0              # a cold numba cache compiles the sim's plant before the server is up


def start_dashboard(args: list[str], log: IO[str], env: dict[str, str] | None = None,
                    start_s: float = START_S) -> tuple[subprocess.Popen, str]:
    """`python -m host dashboard ARGS --port 0` with its log on `log` (a file: a pipe nobody reads
    fills), and the URL of its first line; RuntimeError with the log when that line does not come
    within start_s (the process killed)."""
    p = subprocess.Popen([sys.executable, "-m", "host", "dashboard", *args, "--port", "0"], cwd=REPO, env=env,
                         stdout=subprocess.PIPE, stderr=log, text=True)
    ready, _, _ = select.select([p.stdout], [], [], start_s)
    line = p.stdout.readline() if ready else ""
    if not line.startswith("flexjoint dashboard: http"):
        p.kill()
        p.wait()
        log.seek(0)
        raise RuntimeError(f"the dashboard did not start: {line!r} {log.read()}")
    return p, line.split()[2]


def status(pg: Page) -> str:
    return pg.locator("#fj-status").inner_text()


def node_rows(pg: Page) -> list[list[str]]:
    """The node list as shown: per row node, state, fault, last EMCY, heartbeat age, CRC, uptime."""
    return pg.locator(".bk-data-table").nth(0).locator(".slick-row").evaluate_all(
        "rows => rows.map(r => Array.from(r.querySelectorAll('.slick-cell')).map(c => c.innerText.trim()))")
