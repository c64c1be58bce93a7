"""The Linux port's lockstep clock (firmware/port/linux/clock.h): where it reads the TSC instead of
calling clock_gettime (a ~5 us system call inside UML), it stays on CLOCK_MONOTONIC's time base
within a millisecond, never goes back, and survives its re-anchorings (once a second)."""
from __future__ import annotations

import platform
import subprocess

from host.paths import FW_BIN


def test_the_lockstep_clock_follows_clock_monotonic_within_a_millisecond_and_never_goes_back():
    out = subprocess.run([str(FW_BIN / "clock_check"), "2.5"], capture_output=True, text=True, timeout=30,
                         check=True).stdout.split()
    got = dict(zip(out[::2], out[1::2]))
    if platform.machine() == "x86_64" and "nonstop_tsc" in open("/proc/cpuinfo").read():
        assert got["source"] == "tsc"
    # the watchdog's and heartbeat's resolution is a millisecond: the clock's error must be far below
    assert int(got["max_dev_us"]) < 1000
    assert int(got["backwards"]) == 0
    assert int(got["reads"]) > 1000      # sampled every ~1 ms across two re-anchorings
