"""Child processes of a HIL run that cannot outlive it.

Every child gets its own process group (so a kill reaches its children too) and PR_SET_PDEATHSIG
(so it receives SIGTERM if the rig itself dies without cleaning up, e.g. SIGKILL). `ProcessGroup`
is a context manager: leaving it, normally, by exception or by Ctrl-C, terminates every child
(SIGTERM, then SIGKILL after a grace period) and reaps it.
"""
from __future__ import annotations

import ctypes
import functools
import os
import signal
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Sequence

from host.errors import RigError
from host.hil.signals import signal_group

_PR_SET_PDEATHSIG = 1


def _child_setup(parent_pid: int) -> None:
    os.setpgid(0, 0)
    # PR_SET_PDEATHSIG is Linux's; elsewhere the context manager still cleans up on every normal path
    if sys.platform.startswith("linux"):
        ctypes.CDLL(None, use_errno=True).prctl(_PR_SET_PDEATHSIG, signal.SIGTERM, 0, 0, 0)
    # The parent may have died between fork and prctl: then no signal will ever come (the child
    # was re-parented already), so do not start at all.
    if os.getppid() != parent_pid:
        os._exit(1)


@dataclass
class Child:
    name: str
    proc: subprocess.Popen
    log_path: Path | None = None
    _log: IO[bytes] | None = field(default=None, repr=False)

    @property
    def pid(self) -> int:
        return self.proc.pid

    def alive(self) -> bool:
        return self.proc.poll() is None

    def tail(self, n_bytes: int = 2000) -> str:
        if self.log_path is None or not self.log_path.exists():
            return ""
        data = self.log_path.read_bytes()[-n_bytes:]
        return data.decode(errors="replace")


class ProcessGroup:
    """Start named children; stop all of them on exit, whatever the exit."""

    def __init__(self, grace_s: float = 2.0) -> None:
        self.children: list[Child] = []
        self.grace_s = grace_s
        self._old_handlers: dict[int, object] = {}

    def __enter__(self) -> "ProcessGroup":
        # SIGTERM becomes KeyboardInterrupt-like, so `with` blocks unwind and clean up.
        self._old_handlers[signal.SIGTERM] = signal.signal(signal.SIGTERM, self._on_sigterm)
        return self

    def __exit__(self, *exc) -> None:
        self.stop_all()
        for sig, h in self._old_handlers.items():
            signal.signal(sig, h)  # type: ignore[arg-type]

    @staticmethod
    def _on_sigterm(signum, frame) -> None:
        raise KeyboardInterrupt(f"signal {signum}")

    def start(self, name: str, argv: Sequence[str], log_path: Path | None = None,
              stdout: int | IO | None = None, env: dict[str, str] | None = None) -> Child:
        log = open(log_path, "wb") if log_path is not None else None
        try:
            proc = subprocess.Popen(list(argv), stdin=subprocess.DEVNULL,
                                    stdout=log if log is not None else stdout,
                                    stderr=subprocess.STDOUT if log is not None else None,
                                    preexec_fn=functools.partial(_child_setup, os.getpid()), env=env)
        except OSError as e:
            if log is not None:
                log.close()
            raise RigError(f"{name}: cannot start {argv[0]}: {e}") from e
        child = Child(name=name, proc=proc, log_path=log_path, _log=log)
        self.children.append(child)
        return child

    def check_alive(self) -> None:
        """Raise RigError naming the first child that exited, with the tail of its log."""
        for c in self.children:
            rc = c.proc.poll()
            if rc is not None:
                raise RigError(f"{c.name} (pid {c.pid}) exited with status {rc}\n{c.tail()}")

    def stop(self, child: Child, sig: int = signal.SIGTERM) -> int | None:
        if child.alive():
            signal_group(child.pid, sig)          # False: it exited in between, wait() reaps it
            try:
                child.proc.wait(timeout=self.grace_s)
            except subprocess.TimeoutExpired:
                signal_group(child.pid, signal.SIGKILL)
                child.proc.wait()
        if child._log is not None:
            child._log.close()
            child._log = None
        return child.proc.returncode

    def stop_all(self) -> dict[str, int | None]:
        codes = {}
        for c in reversed(self.children):
            codes[c.name] = self.stop(c)
        return codes

    def wait_for_file(self, path: Path, timeout_s: float) -> None:
        t_end = time.monotonic() + timeout_s
        while not path.exists():
            self.check_alive()
            if time.monotonic() > t_end:
                raise RigError(f"timed out after {timeout_s} s waiting for {path}")
            time.sleep(0.01)
