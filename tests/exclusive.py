"""Locks for the tests that must not run beside each other on the suite's two xdist workers: the
HIL fault suite judges wall-clock timing inside UML (a 1 s SYNC watchdog, floods at full rate), so
it holds the lock exclusively; the CPU-heavy tests (PIL, random parameter sets, the other UML runs,
the dask sweep, identification) hold it shared: beside each other, never beside the fault suite.
A file lock (the workers are processes), in the build folder so other work trees' runs are not
serialized with it. (xdist's --dist loadgroup would say this in markers, but with pytest 9.2 and
xdist 3.8 it does not group: it sets item._nodeid, which pytest no longer reads.)"""
from __future__ import annotations

import fcntl
import os
from contextlib import AbstractContextManager, contextmanager
from typing import Callable, Iterator, TypeVar

from host.paths import FW_BUILD

LOCK = FW_BUILD / ".wallclock-tests.lock"
# The order the suite's files are handed to the two workers (tests/conftest.py; make test runs
# xdist with --no-loadscope-reorder): the fault suite first, the files that take no lock next, the
# CPU-heavy ones last, longest first. In file-name order a worker reached a CPU-heavy test while
# the fault suite held the lock and waited for it, idle, for minutes (the UR5 sweep test, 7 s
# alone, took 121 s so in make test). Every file that takes a lock is named here
# (tests/test_architecture.py checks it).
EXCLUSIVE_FILES = ("test_hil_faults.py",)
HEAVY_FILES_LONGEST_FIRST = ("test_identify.py", "test_drive_on_bus.py", "test_hil.py", "test_dashboard.py",
                             "test_bus_joint_fw.py", "test_hil_robots.py", "test_sweep.py", "test_pil.py",
                             "test_closed_loop.py", "test_commission_flow.py", "test_fw_dob.py",
                             "test_commission_verify.py")
T = TypeVar("T")


def schedule_rank(file_name: str, uses_bus: bool = False) -> int:
    """Where a test file goes in the suite's order: 0 the fault suite, 1 a file that takes no lock,
    2 one that takes none but runs UML, QEMU or a browser (after the plain ones: beside the fault
    suite as late as may be), 3 + its place among the CPU-heavy ones."""
    if file_name in EXCLUSIVE_FILES:
        return 0
    if file_name in HEAVY_FILES_LONGEST_FIRST:
        return 3 + HEAVY_FILES_LONGEST_FIRST.index(file_name)
    return 2 if uses_bus else 1


@contextmanager
def _locked(mode: int) -> Iterator[None]:
    LOCK.parent.mkdir(parents=True, exist_ok=True)
    with open(LOCK, "a") as f:
        fcntl.flock(f, mode)
        try:
            yield
        finally:
            fcntl.flock(f, fcntl.LOCK_UN)


def wallclock_exclusive() -> AbstractContextManager[None]:
    """The fault suite: nothing CPU-heavy beside it."""
    return _locked(fcntl.LOCK_EX)


def cpu_heavy() -> AbstractContextManager[None]:
    """A CPU-heavy test: beside others of its kind, not beside the fault suite."""
    return _locked(fcntl.LOCK_SH)


def once_per_run(name: str, compute: Callable[[], T], dump: Callable[[T], str], load: Callable[[str], T]) -> T:
    """`compute()` once per test run, whatever the xdist worker asking: a module's fixture is built
    once per worker that runs any of its tests, and the fault suite (minutes inside UML) must not
    run twice. The first worker computes under a file lock and leaves `dump(result)` for the
    others, keyed by xdist's run id (every worker of one run has the same)."""
    run = os.environ.get("PYTEST_XDIST_TESTRUNUID") or f"solo-{os.getpid()}"
    path = FW_BUILD / ".once" / f"{run}-{name}"
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path.with_suffix(".lock"), "a") as f:
        fcntl.flock(f, fcntl.LOCK_EX)
        try:
            if path.exists():
                return load(path.read_text())
            result = compute()
            path.write_text(dump(result))
            return result
        finally:
            fcntl.flock(f, fcntl.LOCK_UN)
