"""`flexjoint dashboard` in a real browser (Playwright driving Debian's chromium), against the simulated
paper arm of `flexjoint dashboard --sim paper2link` on python-can's udp_multicast: the page loads
with no console error; the node list shows the drives and their states; the plots' data grow; a
gain edited in the page is what the drive holds when read back over CAN by another process; a value
out of range or of the wrong type is refused in the page and nothing is sent; a stopped master's
cycle shows the drives' fault by name (how soon: host/dashboard/fault_bench.py); the server outlives a bus that
goes away. Screenshots of the page go to out/dashboard/."""
from __future__ import annotations

import os
import random
import subprocess
import time
from pathlib import Path

import pytest
from playwright.sync_api import Error as PlaywrightError
from playwright.sync_api import Page, sync_playwright

from host.canbus import wire
from host.dashboard.page import MAX_BROWSER_LAG_S
from host.dashboard.probe import node_rows, start_dashboard, status
from host.drive import DriveNetwork
from host.drive.cli import open_bus
from host.paths import REPO
from tests.exclusive import cpu_heavy

pytestmark = pytest.mark.browser
OUT = REPO / "out" / "dashboard"
SERVER_LOG = OUT / "server.log"


def server_log_tail(lines: int = 12) -> str:
    """The end of the dashboard's log, for a failure's message: what the server did meanwhile."""
    try:
        tail = SERVER_LOG.read_text(errors="replace").splitlines()[-lines:]
    except OSError:
        return ""
    return "\nthe server's log ends:\n" + "\n".join(tail)
CHROMIUM = "/usr/bin/chromium"


def _udp_channel() -> str:
    return f"239.74.{random.randrange(1, 250)}.{random.randrange(1, 250)}:{random.randrange(45000, 60000)}"


@pytest.fixture(scope="module")
def dashboard():
    """The CLI as a user starts it (its own simulated robot), on a free port; (url, channel). The
    sim at 1 kHz and chromium are CPU-heavy: not beside the fault suite (tests/exclusive.py)."""
    with cpu_heavy():
        yield from _dashboard()


def _dashboard():
    ch = _udp_channel()
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    OUT.mkdir(parents=True, exist_ok=True)
    err = SERVER_LOG.open("w+")                      # the server's log
    p, url = start_dashboard(["--sim", "paper2link", "--interface", "udp_multicast", "--channel", ch,
                              "--seconds", "900"], err, env=env)
    yield url, ch
    p.terminate()
    try:
        p.wait(timeout=15)
    except subprocess.TimeoutExpired:
        p.kill()
    err.seek(0)
    assert p.returncode == 0, err.read()


@pytest.fixture(scope="module")
def browser():
    if not Path(CHROMIUM).exists():
        pytest.fail(f"{CHROMIUM} is missing: `make setup` installs Debian's chromium package")
    with sync_playwright() as pw:
        b = pw.chromium.launch(executable_path=CHROMIUM, headless=True)
        yield b
        b.close()


@pytest.fixture(scope="module")
def page(browser, dashboard):
    url, _ = dashboard
    pg = browser.new_page(viewport={"width": 1400, "height": 1700})
    pg.console_errors = []
    pg.on("console", lambda m: pg.console_errors.append(m.text) if m.type == "error" else None)
    pg.on("pageerror", lambda e: pg.console_errors.append(str(e)))
    pg.goto(url)
    pg.wait_for_function("() => window.Bokeh !== undefined && Bokeh.documents.length > 0", timeout=20_000)
    yield pg
    pg.close()


@pytest.fixture(scope="module")
def net(dashboard):
    """Another process's view of the same bus (this test's): what the drive holds, over CAN."""
    _, ch = dashboard
    with DriveNetwork(open_bus("udp_multicast", ch), own_bus=True) as n:
        yield n


# a page under load (the other test worker's numba and UML on the same two cores) lags the bus by
# seconds: the waits allow 30 s, the one figure of time the issue names (a fault shown within a
# second) is measured, not waited for
WAIT_S = 30.0


def wait_status(pg: Page, text: str, timeout_s: float = WAIT_S) -> str:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        s = status(pg)
        if text in s:
            return s
        time.sleep(0.05)
    raise AssertionError(f"status never said {text!r}; it says {status(pg)!r}{server_log_tail()}")


def wait_until(what: str, cond, timeout_s: float = WAIT_S):
    """cond()'s first true value within timeout_s: the page's time is not the bus's under load."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        got = cond()
        if got:
            return got
        time.sleep(0.05)
    raise AssertionError(f"{what}: not within {timeout_s:.0f} s{server_log_tail()}")


def wait_states(pg: Page, state: str, timeout_s: float = WAIT_S) -> list[list[str]]:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        rows = node_rows(pg)
        if len(rows) == 2 and all(r[1] == state for r in rows):
            return rows
        time.sleep(0.05)
    raise AssertionError(f"the node list never showed both drives {state}: {node_rows(pg)}; the page says "
                         f"{status(pg)!r}{server_log_tail()}")


def last_k(pg: Page, node: int) -> int:
    return pg.evaluate(f"() => {{ const k = Bokeh.documents[0].get_model_by_name('trace_{node}').data.k; "
                       f"return k.length ? k[k.length - 1] : -1 }}")


def rows_of(pg: Page, node: int) -> int:
    return pg.evaluate(f"() => {{ const s = Bokeh.documents[0].get_model_by_name('trace_{node}'); "
                       f"return s ? s.data.k.length : 0 }}")


def edit_param(pg: Page, index: int, text: str) -> None:
    """Double-click the value cell of parameter `index`, type, Enter: as a person edits it."""
    cell = pg.locator(".bk-data-table").nth(1).locator(".slick-row").nth(index).locator(".slick-cell").nth(2)
    for attempt in range(5):
        cell.dblclick()
        box = pg.locator(".bk-data-table").nth(1).locator("input").first
        try:
            box.fill(text, timeout=10_000)
            box.press("Enter", timeout=10_000)
            return
        except PlaywrightError:
            if attempt == 4:       # the grid re-rendered under the editor (a row redrawn): once more
                raise


def shot(pg: Page, name: str) -> None:
    OUT.mkdir(parents=True, exist_ok=True)
    pg.screenshot(path=str(OUT / f"{name}.png"), full_page=True)


# --- the page, in order: it loads, starts the robot, plots, is tuned, faults ------------------------

def test_the_page_loads_with_no_console_error_and_lists_both_drives(page):
    rows = wait_states(page, "PRE_OPERATIONAL")
    assert [r[0] for r in rows] == ["1", "2"]
    assert all(r[5].startswith("0x") and float(r[4]) < 2.0 for r in rows)   # CRC, a fresh heartbeat (10 Hz)
    wait_status(page, "2 drive(s) on the bus: 1, 2")
    assert page.console_errors == []
    shot(page, "01-loaded")


def test_start_runs_the_drives_and_the_plots_data_grow_over_time(page):
    page.get_by_role("button", name="Start", exact=True).click()
    wait_status(page, "NMT START: node 1: OPERATIONAL; node 2: OPERATIONAL")
    wait_states(page, "OPERATIONAL")
    page.get_by_label("trajectory (next pass)").select_option("paper")
    wait_status(page, "trajectory paper: pass from k =")
    k0 = [last_k(page, n) for n in (1, 2)]
    # the newest step shown moves on (the number of rows does not: the window rolls over once
    # it is full, 10 s of robot time); how fast is the bench's (the lockstep sim slows under load)
    wait_until(f"the newest step shown moving 200 on from {k0}",
               lambda: all(last_k(page, n) - a >= 200 for n, a in zip((1, 2), k0)))
    assert all(rows_of(page, n) > 20 for n in (1, 2))
    # the link angle follows the reference and the prediction is drawn beside it
    err = page.evaluate("() => Bokeh.documents[0].get_model_by_name('trace_1').data.err_deg.slice(-50)")
    assert max(abs(e) for e in err) < 1.0, err
    pred = page.evaluate("() => Bokeh.documents[0].get_model_by_name('prediction_1').data.q_deg.length")
    assert pred > 100
    time.sleep(2.0)
    shot(page, "02-running")
    assert page.console_errors == []


def test_a_second_browser_on_the_same_server_plots_too_and_the_first_goes_on(page, browser, dashboard):
    url, _ = dashboard
    second = browser.new_page(viewport={"width": 1400, "height": 1700})
    try:
        second.goto(url)
        second.wait_for_function("() => window.Bokeh !== undefined && Bokeh.documents.length > 0", timeout=20_000)
        deadline = time.monotonic() + WAIT_S
        while time.monotonic() < deadline and rows_of(second, 1) == 0:
            time.sleep(0.1)
        assert rows_of(second, 1) > 0 and rows_of(second, 2) > 0   # each session's plots of its own
        k0 = last_k(page, 1)
        wait_until("the first page updating", lambda: last_k(page, 1) > k0)   # it still updates
    finally:
        second.close()
    assert page.console_errors == []


def test_a_browser_that_stops_applying_updates_is_sent_none_until_it_catches_up(page):
    """A browser short of CPU fell behind without bound (its clicks answered 30 s late): the server
    lets it fall MAX_BROWSER_LAG_S behind, then sends none until it has caught up."""
    log0 = len(SERVER_LOG.read_text().splitlines())
    page.evaluate("() => { const t = Date.now(); while (Date.now() - t < 3000) {} }")   # 3 s busy
    k0 = last_k(page, 1)
    wait_until("the page updating again", lambda: last_k(page, 1) > k0)
    held = wait_until("the server's log saying the page was held back", lambda: [
        ln for ln in SERVER_LOG.read_text().splitlines()[log0:] if "s behind;" in ln])
    n = int(held[0].split("s behind; ")[1].split()[0])
    assert f"was more than {MAX_BROWSER_LAG_S:.1f} s behind" in held[0]
    assert n >= 1                             # 3 s at 80 ms, 1 s let through: ~25 updates not sent, not queued
    assert page.console_errors == []


def test_a_gain_edited_in_the_page_is_read_back_from_the_drive_over_can(page, net):
    page.get_by_label("trajectory (next pass)").select_option("hold")
    page.get_by_role("button", name="Stop", exact=True).click()
    wait_states(page, "PRE_OPERATIONAL")
    page.get_by_label("parameters of node").select_option("1")
    wait_status(page, "node 1: 31 parameters read")
    before = net.drive(1).read("kp_nm_per_rad").text()
    new = "2.75" if before != "2.75" else "2.5"
    edit_param(page, 2, new)                                  # row 2: kp_nm_per_rad
    wait_status(page, f"node 1: kp_nm_per_rad = {new} Nm/rad written and read back")
    assert net.drive(1).read("kp_nm_per_rad").text() == new   # another process, over CAN
    shot(page, "03-tuned")


@pytest.mark.parametrize("text,why", [("9999", "outside the allowed range [0.0, 2047.0] Nm/rad"),
                                      ("fast", "is not a number"), ("1.0000001", "more than 6 decimals")])
def test_a_bad_value_is_refused_in_the_page_and_nothing_is_sent(page, net, text, why):
    held = net.drive(1).read("kp_nm_per_rad").text()
    seen = net.stream((wire.ParamResponse,), nodes=[1])
    edit_param(page, 2, text)
    s = wait_status(page, why)          # the previous case's message says "refused" too
    assert "refused in the page, nothing sent" in s and "Traceback" not in s
    time.sleep(0.3)
    assert seen.get(timeout_s=0.0).samples == []              # no PARAM_RESPONSE: no request went out
    net.close_stream(seen)
    cell = page.locator(".bk-data-table").nth(1).locator(".slick-row").nth(2).locator(".slick-cell").nth(2)
    assert cell.inner_text() == held                          # the cell shows what the drive holds


def test_a_write_the_drive_refuses_is_a_message_and_the_cell_keeps_the_held_value(page, net):
    page.get_by_role("button", name="Start", exact=True).click()           # OPERATIONAL: a write is WRONG_STATE
    wait_states(page, "OPERATIONAL")
    held = net.drive(1).read("kp_nm_per_rad").text()
    edit_param(page, 2, "3.0")
    s = wait_status(page, "WRONG_STATE")
    assert "PRE_OPERATIONAL only" in s and "Traceback" not in s
    assert net.drive(1).read("kp_nm_per_rad").text() == held


def test_a_stopped_master_cycle_shows_the_drives_fault_by_name(page, net):
    # how soon (the second) is host/dashboard/fault_bench.py's figure, make bench's
    emcy = net.stream((wire.Emcy,))
    page.get_by_role("button", name="Stop the master's cycle").click()
    deadline = time.monotonic() + WAIT_S
    got = []
    while time.monotonic() < deadline and not got:
        got = [s for s in emcy.get(timeout_s=0.05).samples if s.msg.emcy_error_code == 310]
    net.close_stream(emcy)
    assert got, "no drive faulted 310 after the master's cycle stopped"
    deadline = time.monotonic() + WAIT_S
    while time.monotonic() < deadline:
        rows = node_rows(page)
        if all(r[1] == "FAULT" and "310" in r[2] for r in rows):
            break
        time.sleep(0.02)
    rows = node_rows(page)
    assert all(r[1] == "FAULT" and r[2].startswith("310 ") for r in rows), rows
    name = rows[0][2].split(" ", 1)[1]
    assert name and name[0].isalpha()                          # the fault by name, not only its number
    shot(page, "04-faulted")
    # back: the cycle runs, the faults cleared, the drives start again
    page.get_by_role("button", name="Run the master's cycle").click()
    wait_status(page, "the master's cycle runs again")
    page.get_by_role("button", name="Clear fault", exact=True).click()
    wait_status(page, "NMT RESET_FAULT: node 1: PRE_OPERATIONAL; node 2: PRE_OPERATIONAL")
    wait_states(page, "PRE_OPERATIONAL")
    page.get_by_role("button", name="Start", exact=True).click()
    wait_states(page, "OPERATIONAL")
    assert page.console_errors == []


def test_a_drive_that_vanished_is_a_message_and_the_server_goes_on(page):
    page.get_by_label("drive off the bus (cable pulled)").select_option("2")
    time.sleep(0.5)
    page.get_by_label("NMT to").select_option("2")
    page.get_by_role("button", name="Stop", exact=True).click()
    s = wait_status(page, "NMT STOP to node(s) 2: ")
    deadline = time.monotonic() + 10.0
    while s.endswith("...") and time.monotonic() < deadline:
        time.sleep(0.1)
        s = status(page)
    assert "still OPERATIONAL" in s and "Traceback" not in s, s
    wait_until("node 2's heartbeat age growing past 1 s",
               lambda: float(next(r for r in node_rows(page) if r[0] == "2")[4]) > 1.0)
    before = last_k(page, 1)
    wait_until("node 1 plotting on", lambda: last_k(page, 1) > before)   # the server went on
    shot(page, "05-vanished")
    page.get_by_label("drive off the bus (cable pulled)").select_option("none")
    page.get_by_label("NMT to").select_option("all")
    wait_status(page, "every drive is on the bus again")
