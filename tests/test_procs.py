"""A HIL run's children never outlive it: stopped on exit, on error, and on the rig's own death."""
import os
import subprocess
import sys
import textwrap
import time

import pytest

from host.errors import RigError
from host.hil.procs import ProcessGroup


def _gone(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return True
    # a zombie still answers kill 0; it is dead for our purposes if its state is Z
    try:
        with open(f"/proc/{pid}/stat") as fh:
            return fh.read().split()[2] == "Z"
    except FileNotFoundError:
        return True


def test_children_are_stopped_when_the_block_exits_by_exception(tmp_path):
    with pytest.raises(ValueError):
        with ProcessGroup(grace_s=0.5) as pg:
            c = pg.start("sleeper", ["sleep", "60"], log_path=tmp_path / "s.log")
            raise ValueError("boom")
    assert not c.alive()


def test_a_child_that_ignores_sigterm_is_killed_after_the_grace_period(tmp_path):
    with ProcessGroup(grace_s=0.3) as pg:
        c = pg.start("stubborn", [sys.executable, "-c",
                                  "import signal,time; signal.signal(signal.SIGTERM, signal.SIG_IGN); time.sleep(60)"])
        time.sleep(0.3)
    assert not c.alive()


def test_a_dead_child_is_reported_by_name_with_its_output(tmp_path):
    with ProcessGroup() as pg:
        pg.start("crasher", ["sh", "-c", "echo about to fail; exit 3"], log_path=tmp_path / "c.log")
        time.sleep(0.3)
        with pytest.raises(RigError, match=r"crasher .*status 3[\s\S]*about to fail"):
            pg.check_alive()


def test_children_die_with_the_rig_even_when_it_is_killed(tmp_path):
    pidfile = tmp_path / "pid"
    rig = textwrap.dedent(f"""
        import time
        from host.hil.procs import ProcessGroup
        with ProcessGroup() as pg:
            c = pg.start("sleeper", ["sleep", "60"])
            open({str(pidfile)!r}, "w").write(str(c.pid))
            time.sleep(60)
    """)
    p = subprocess.Popen([sys.executable, "-c", rig])
    for _ in range(100):
        if pidfile.exists() and pidfile.read_text():
            break
        time.sleep(0.05)
    child = int(pidfile.read_text())
    p.kill()  # SIGKILL: no cleanup code runs in the rig
    p.wait()
    for _ in range(100):
        if _gone(child):
            break
        time.sleep(0.05)
    assert _gone(child)
