"""Fixtures shared by the suite (the study's setup, Table I/II, and its feed-forward, built once),
and the suite's rule that nothing passes by skipping.

Where the bus is: a test marked `on_bus` needs the CAN interface in its own process; where there is
none (this kernel has no CAN) it is deselected, because a test marked `via_bus` runs it inside a
bus (User Mode Linux) and counts its passes. Where the interface exists, the `on_bus` tests run
directly and the `via_bus` wrappers are deselected. Deselected is not skipped: every other skip
fails the session, since `make setup` installs every tool the suite needs (UML, QEMU, clang, ...)
and a skipped bus, QEMU or tool test would be a green suite that checked nothing there."""
from __future__ import annotations

import os

import pytest

from host.hil import bus
from host.loop.runs import feedforward_for, load_setup
from tests.exclusive import schedule_rank

IFACE = os.environ.get("FLEXJOINT_IFACE", "vcan0")
# what needs the bus or the emulator: counted apart in the summary
NEEDS_BUS_OR_QEMU = ("hil", "pil", "uml", "on_bus", "via_bus", "browser")


@pytest.fixture(scope="session")
def setup():
    return load_setup()


@pytest.fixture(scope="session")
def ff(setup):
    return feedforward_for(setup)


def pytest_collection_modifyitems(config, items):
    here = bus.iface_exists(IFACE)
    keep, drop = [], []
    for item in items:
        runs_elsewhere = (item.get_closest_marker("on_bus") is not None and not here) or \
                         (item.get_closest_marker("via_bus") is not None and here)
        (drop if runs_elsewhere else keep).append(item)
    if drop:
        config.hook.pytest_deselected(items=drop)
    # the fault suite first, then the files that take no lock, the CPU-heavy ones last (tests/exclusive.py)
    on_bus = {it.path.name for it in keep if any(it.get_closest_marker(m) for m in NEEDS_BUS_OR_QEMU)}
    items[:] = sorted(keep, key=lambda it: schedule_rank(it.path.name, it.path.name in on_bus))


class NothingPassesBySkipping:
    """Counts the skips (each fails the session) and the bus and QEMU tests' outcomes (printed)."""

    def __init__(self) -> None:
        self.skipped: list[tuple[str, str]] = []
        self.bus_or_qemu = {"passed": 0, "failed": 0, "skipped": 0}

    def pytest_runtest_logreport(self, report) -> None:
        # on the xdist controller too: the workers' reports arrive here with their keywords
        outcome = "skipped" if report.skipped else ("failed" if report.failed else "passed")
        if outcome == "passed" and report.when != "call":
            return                              # set-up and teardown that passed: not an outcome
        if outcome == "skipped":
            reason = report.longrepr[2] if isinstance(report.longrepr, tuple) else str(report.longrepr)
            self.skipped.append((report.nodeid, reason))
        if any(m in report.keywords for m in NEEDS_BUS_OR_QEMU):
            self.bus_or_qemu[outcome] += 1

    @pytest.hookimpl(trylast=True)
    def pytest_sessionfinish(self, session, exitstatus) -> None:
        if self.skipped and exitstatus == pytest.ExitCode.OK:
            session.exitstatus = pytest.ExitCode.TESTS_FAILED

    def pytest_terminal_summary(self, terminalreporter) -> None:
        b = self.bus_or_qemu
        terminalreporter.write_line(
            f"tests that need the CAN bus, QEMU or a browser (markers {', '.join(NEEDS_BUS_OR_QEMU)}): "
            f"{b['passed']} passed, {b['failed']} failed, {b['skipped']} skipped")
        if self.skipped:
            terminalreporter.write_line(f"FAILED: {len(self.skipped)} test(s) skipped; this suite skips nothing "
                                        "(a skip is a check that did not run):", red=True)
            for nodeid, reason in self.skipped:
                terminalreporter.write_line(f"  {nodeid}: {reason}")


def pytest_configure(config):
    if not hasattr(config, "workerinput"):      # the xdist controller, or a run without xdist
        config.pluginmanager.register(NothingPassesBySkipping(), "flexjoint-nothing-passes-by-skipping")
