"""Locks for the tests that must not run beside each other on the suite's two xdist workers: the
HIL fault suite judges wall-clock timing inside UML (a 1 s SYNC watchdog, floods at full rate), so
it holds the lock exclusively; the CPU-heavy tests (PIL, random parameter sets, the other UML runs,
the dask sweep, identification) hold it shared: beside each other, never beside the fault suite.
A file lock (the workers are processes), in the build folder so other work trees' runs are not
serialized with it. (xdist's --dist loadgroup would say this in markers, but with pytest 9.2 and
xdist 3.8 it does not group: it sets item._nodeid, which pytest no longer reads.)"""
from __future__ import annotations

import fcntl
from contextlib import AbstractContextManager, contextmanager
from typing import Iterator

from host.paths import FW_BUILD

LOCK = FW_BUILD / ".wallclock-tests.lock"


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
