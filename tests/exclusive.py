"""One lock for the tests that must not run beside each other on the suite's two xdist workers:
the HIL fault suite judges wall-clock timing inside UML (a 1 s SYNC watchdog, floods at full rate),
and the PIL and random-parameter tests keep a core busy for tens of seconds. A file lock (the
workers are processes), in the build folder so other work trees' runs are not serialized with it."""
from __future__ import annotations

import fcntl
from contextlib import contextmanager
from typing import Iterator

from host.paths import FW_BUILD

LOCK = FW_BUILD / ".wallclock-tests.lock"


@contextmanager
def wallclock_exclusive() -> Iterator[None]:
    LOCK.parent.mkdir(parents=True, exist_ok=True)
    with open(LOCK, "w") as f:
        fcntl.flock(f, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(f, fcntl.LOCK_UN)
