"""Run a command on a (virtual) CAN bus: an existing interface, one made on this kernel, or one inside
User Mode Linux where this kernel has no CAN.

    python -m host.hil.bus [--iface vcan0] [--timeout-s 600] [--method auto|existing|kernel|uml] -- CMD ...
    python -m host.hil.bus --probe          # say which path would be taken, change nothing

The command sees `FLEXJOINT_IFACE` (the interface name), `FLEXJOINT_IO_IFACE` (with --io-iface, and always inside UML: the second bus, vcan1 by default) and `FLEXJOINT_BUS` (existing, kernel or
uml) in its environment; its exit status is the runner's exit status (124 on timeout, 130 on Ctrl-C).

Why UML needs more than booting (measured on this project's machines, see ../shared/notes/vcan.md):
the Debian UML 6.1 kernel saves and restores its processes' FPU state with a ptrace XSTATE buffer
of the size of `struct _xstate` (832 bytes: x87, SSE, AVX). On a host with AVX-512 or AMX the host
kernel refuses such a short buffer (EFAULT), so the first user process dies ("ptrace set fp regs
failed, errno = 14"). We make UML's XSTATE probe fail with a seccomp filter, so that UML falls back
to PTRACE_GETFPREGS/SETFPREGS (x87 and SSE only). That fallback does not keep the upper halves of
the vector registers across UML's page-fault handling, so code inside UML must not use AVX: glibc's
string functions are told so by GLIBC_TUNABLES, numpy by NPY_DISABLE_CPU_FEATURES, numba by
NUMBA_CPU_NAME=generic, OpenBLAS by OPENBLAS_CORETYPE (see `_uml_sse_only_env`). Anything else
that picks AVX code by CPUID at run time would compute wrong results inside UML on such hosts.
"""
from __future__ import annotations

import argparse
import ctypes
import dataclasses
import os
import secrets
import shlex
import shutil
import signal
import socket
import struct
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import BinaryIO, Mapping, Sequence


from host.hil.signals import signal_group
from host.paths import REPO, UML_INIT

UML_KERNEL = Path("/usr/bin/linux.uml")
UML_MODULES = Path("/usr/lib/uml/modules")
UML_CAN_MODULES = (
    "net/can/can.ko",
    "net/can/can-raw.ko",
    "drivers/net/can/dev/can-dev.ko",
    "drivers/net/can/vcan.ko",
)
INIT_SCRIPT = UML_INIT
EXIT_TIMEOUT = 124
EXIT_INTERRUPTED = 130
BEGIN_MARK = b"@@FLEXJOINT-BEGIN "
END_MARK = b"@@FLEXJOINT-END "


class BusUnavailable(RuntimeError):
    """No CAN bus can be had on this machine; the message says what to do."""


class UmlFailed(RuntimeError):
    """UML did not reach or did not finish the command; the message carries the boot log's tail."""


@dataclasses.dataclass(frozen=True)
class BusPlan:
    method: str          # "existing" | "kernel" | "uml"
    iface: str
    detail: str


@dataclasses.dataclass(frozen=True)
class BusRun:
    returncode: int
    method: str
    iface: str
    boot_s: float        # UML: spawn until the command starts; 0 otherwise
    elapsed_s: float     # whole run, boot and power-off included
    timed_out: bool = False
    diagnosis: str = ""  # what killed the command, where it is known (UML's console; the prepare)
    prepared: bool = True  # False: the prepare failed and the command did not run


def iface_exists(iface: str) -> bool:
    return Path("/sys/class/net", iface).exists()


def _kernel_has_can() -> bool:
    try:
        s = socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW)
    except (OSError, AttributeError):
        return False
    s.close()
    return True


def _uml_modules_dir() -> Path | None:
    if not UML_KERNEL.exists() or not UML_MODULES.is_dir():
        return None
    for ver in sorted(UML_MODULES.iterdir(), reverse=True):
        if all((ver / "kernel" / m).exists() for m in UML_CAN_MODULES):
            return ver
    return None


def _try_create_kernel_iface(iface: str) -> str | None:
    """Make `iface` on this kernel; None on success, else why not."""
    if os.geteuid() != 0:
        return "not root"
    subprocess.run(["modprobe", "vcan"], capture_output=True)
    r = subprocess.run(["ip", "link", "add", "dev", iface, "type", "vcan"], capture_output=True, text=True)
    if r.returncode != 0:
        return (r.stderr or r.stdout).strip() or f"ip link add exited {r.returncode}"
    r = subprocess.run(["ip", "link", "set", "up", iface], capture_output=True, text=True)
    if r.returncode != 0:
        subprocess.run(["ip", "link", "del", iface], capture_output=True)
        return (r.stderr or r.stdout).strip()
    return None


def probe(iface: str = "vcan0", io_iface: str | None = None) -> BusPlan:
    """Which path `run_on_bus(method="auto")` takes, without changing anything. `io_iface`: a
    second bus the command needs too (the drives' plant I/O link)."""
    wanted = [iface] + ([io_iface] if io_iface else [])
    if all(iface_exists(i) for i in wanted):
        return BusPlan("existing", iface, f"/sys/class/net/{' and '.join(wanted)} exist")
    if _kernel_has_can() and os.geteuid() == 0:
        return BusPlan("kernel", iface, "this kernel has AF_CAN; vcan would be created as root")
    mods = _uml_modules_dir()
    if mods is not None:
        return BusPlan("uml", iface, f"{UML_KERNEL} with CAN modules in {mods}")
    raise BusUnavailable(_what_to_do(*[i for i in wanted if not iface_exists(i)]))


def _what_to_do(*ifaces: str) -> str:
    names = " and ".join(ifaces)
    make = " && ".join(f"sudo ip link add dev {i} type vcan && sudo ip link set up {i}" for i in ifaces)
    return (
        f"no CAN bus: {names} {'does' if len(ifaces) == 1 else 'do'} not exist, this kernel cannot make "
        f"one here, and User Mode Linux with CAN modules is not installed. Either run  sudo modprobe vcan "
        f"&& {make}  or install Debian's UML:  "
        f"sudo apt-get install user-mode-linux  (it ships {UML_KERNEL} and the vcan modules)."
    )


# ---------------------------------------------------------------------------------------------
# running the command


def run_on_bus(
    argv: Sequence[str],
    *,
    iface: str = "vcan0",
    method: str = "auto",
    timeout_s: float | None = None,
    cwd: str | os.PathLike[str] | None = None,
    env: Mapping[str, str] | None = None,
    out: BinaryIO | None = None,
    mem: str = "1G",
    prepare: Sequence[str] | None = None,
    io_iface: str | None = None,
    host_net: "HostNet | None" = None,
) -> BusRun:
    """Run `argv` where `iface` (and `io_iface`, a second bus: the drives' plant I/O link, when
    given) is a CAN interface and return its exit status.

    `prepare`: a command run on this host first, in the environment `argv` will have on the bus
    (for UML: its CPU feature settings, so numba's cache key matches), e.g. to compile what `argv`
    would otherwise compile inside UML, with a timeout of its own (timeout_s); when it fails, its
    exit status is the run's, `prepared` is False and `argv` does not run. `host_net`: inside UML,
    an Ethernet link to this host (a tap device, made and removed here), so that a server on the
    bus's side is reached from this host (a browser on the dashboard); elsewhere the command runs
    on this host and needs none. The output of both goes
    to `out` (default: this process's stdout) as it is produced. Raises BusUnavailable when no
    bus can be had, UmlFailed when UML breaks before the command ends. A KeyboardInterrupt (Ctrl-C) or any other exception stops everything that was started
    and removes the temporary files before it propagates.
    """
    if not argv:
        raise ValueError("no command given")
    cwd = os.fspath(cwd or os.getcwd())
    env = dict(os.environ if env is None else env)
    out = out if out is not None else sys.stdout.buffer
    wanted = [iface] + ([io_iface] if io_iface else [])
    if io_iface:
        env["FLEXJOINT_IO_IFACE"] = io_iface
    if method == "auto":
        method = probe(iface, io_iface).method
    if method == "existing":
        missing = [i for i in wanted if not iface_exists(i)]
        if missing:
            raise BusUnavailable(f"{' and '.join(missing)} does not exist (method=existing). " + _what_to_do(missing[0]))
        return _prepared(prepare, iface, "existing", timeout_s, cwd, env, out) or \
            _run_local(argv, iface, "existing", timeout_s, cwd, env, out)
    if method == "kernel":
        made = []
        try:
            for i in wanted:
                if not iface_exists(i):
                    why = _try_create_kernel_iface(i)
                    if why is not None:
                        raise BusUnavailable(f"cannot create {i} on this kernel ({why}). " + _what_to_do(i))
                    made.append(i)
            return _prepared(prepare, iface, "kernel", timeout_s, cwd, env, out) or \
                _run_local(argv, iface, "kernel", timeout_s, cwd, env, out)
        finally:
            for i in made:
                subprocess.run(["ip", "link", "del", i], capture_output=True)
    if method == "uml":
        if _uml_modules_dir() is None:
            raise BusUnavailable(_what_to_do(iface))
        if io_iface and io_iface == iface:
            raise BusUnavailable(f"the plant I/O link must be a bus of its own, not the control bus {iface}")
        return _run_uml(argv, iface, timeout_s, cwd, env, out, mem, prepare, host_net)
    raise ValueError(f"unknown method {method!r} (auto, existing, kernel, uml)")


def kill_group(proc: subprocess.Popen, grace_s: float = 2.0) -> None:
    """Stop the process group that `proc` leads (started with start_new_session)."""
    if proc.poll() is not None:
        # The leader is gone; its group may not be (UML's helper processes).
        signal_group(proc.pid, signal.SIGKILL)
        return
    for sig, wait_s in ((signal.SIGTERM, grace_s), (signal.SIGKILL, 10.0)):
        if not signal_group(proc.pid, sig):
            return
        try:
            proc.wait(wait_s)
            break
        except subprocess.TimeoutExpired:
            continue           # still alive after the grace: the next, harder signal
    signal_group(proc.pid, signal.SIGKILL)      # what the leader left behind in its group


def _pump(src: BinaryIO, dst: BinaryIO) -> None:
    for chunk in iter(lambda: src.read1(65536), b""):
        dst.write(chunk)
        dst.flush()


def _prepared(prepare, iface, method, timeout_s, cwd, env, out) -> BusRun | None:
    """Run `prepare` (if any) on this host; its BusRun where it failed, None where it passed."""
    if not prepare:
        return None
    r = _run_local(prepare, iface, method, timeout_s, cwd, env, out)
    if r.returncode == 0:
        return None
    return dataclasses.replace(r, prepared=False,
                               diagnosis=f"the preparation on the host failed: {shlex.join(prepare)}")


def _run_local(argv, iface, method, timeout_s, cwd, env, out) -> BusRun:
    env = dict(env, FLEXJOINT_IFACE=iface, FLEXJOINT_BUS=method)
    t0 = time.monotonic()
    proc = subprocess.Popen(list(argv), cwd=cwd, env=env, stdin=subprocess.DEVNULL,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, start_new_session=True)
    pump = threading.Thread(target=_pump, args=(proc.stdout, out), daemon=True)
    pump.start()
    timed_out = False
    try:
        try:
            rc = proc.wait(timeout_s)
        except subprocess.TimeoutExpired:
            timed_out = True
            kill_group(proc)
            rc = EXIT_TIMEOUT
    finally:
        kill_group(proc)
        pump.join(5.0)
    return BusRun(rc, method, iface, 0.0, time.monotonic() - t0, timed_out)


# -- UML --------------------------------------------------------------------------------------

def _host_needs_xstate_workaround() -> bool:
    """True where the host's XSAVE area is larger than UML's 832-byte struct _xstate."""
    try:
        flags = next(l for l in Path("/proc/cpuinfo").read_text().splitlines() if l.startswith("flags"))
    except (OSError, StopIteration):
        return True
    words = set(flags.split(":", 1)[1].split())
    return bool(words & {"avx512f", "amx_tile"})


def _seccomp_fail_xstate_probe() -> tuple[ctypes.Array, ctypes.Structure]:
    """A seccomp filter: ptrace(PTRACE_GETREGSET, pid, NT_X86_XSTATE, ...) fails with EIO, all else allowed.

    Built before fork so the child only calls prctl (no allocation after fork)."""
    ld, jeq, ret = 0x20, 0x15, 0x06   # BPF_LD|BPF_W|BPF_ABS, BPF_JMP|BPF_JEQ|BPF_K, BPF_RET|BPF_K
    audit_arch_x86_64, nr_ptrace = 0xC000003E, 101
    ptrace_getregset, nt_x86_xstate = 0x4204, 0x202
    # seccomp_data: nr at 0, arch at 4, args[i] at 16 + 8 i (low 32 bits first, little endian)
    prog = [
        (ld, 0, 0, 4), (jeq, 0, 7, audit_arch_x86_64),
        (ld, 0, 0, 0), (jeq, 0, 5, nr_ptrace),
        (ld, 0, 0, 16), (jeq, 0, 3, ptrace_getregset),
        (ld, 0, 0, 32), (jeq, 0, 1, nt_x86_xstate),
        (ret, 0, 0, 0x00050000 | 5),      # SECCOMP_RET_ERRNO | EIO
        (ret, 0, 0, 0x7FFF0000),          # SECCOMP_RET_ALLOW
    ]
    raw = b"".join(struct.pack("=HBBI", *ins) for ins in prog)
    buf = ctypes.create_string_buffer(raw, len(raw))

    class SockFprog(ctypes.Structure):
        _fields_ = [("len", ctypes.c_ushort), ("filter", ctypes.c_void_p)]

    return buf, SockFprog(len(prog), ctypes.addressof(buf))


def _uml_sse_only_env(env: dict[str, str]) -> dict[str, str]:
    """Keep code inside UML off AVX (see the module docstring for why)."""
    off = ("-AVX512F,-AVX512BW,-AVX512VL,-AVX512DQ,-AVX512CD,-AVX2,-AVX,-FMA,-FMA4,-F16C,"
           "-AVX_Fast_Unaligned_Load,-XSAVEC")
    tun = env.get("GLIBC_TUNABLES", "")
    hw = f"glibc.cpu.hwcaps={off}"
    env = dict(env)
    env["GLIBC_TUNABLES"] = f"{tun}:{hw}" if tun else hw
    env.setdefault("NPY_DISABLE_CPU_FEATURES", "X86_V3 X86_V4 AVX512_ICL AVX512_SPR")
    env.setdefault("NUMBA_CPU_NAME", "generic")
    env.setdefault("OPENBLAS_CORETYPE", "Nehalem")
    return env


def _marker_prefix_len(buf: bytes, marker: bytes) -> int:
    """Length of the longest suffix of buf that is a proper prefix of marker."""
    for n in range(min(len(buf), len(marker) - 1), 0, -1):
        if buf.endswith(marker[:n]):
            return n
    return 0


def _write_env(path: Path, env: Mapping[str, str]) -> None:
    lines = []
    for k, v in env.items():
        if k.isidentifier() and "\0" not in v:
            lines.append(f"export {k}={shlex.quote(v)}\n")
    path.write_text("".join(lines))


# What UML's console says when the host refused it memory: its process's mmap (syscall 9) failed,
# in practice because the host's vm.max_map_count was reached; the guest then kills the command.
_MAP_COUNT_SIGNS = (b"vm.max_map_count", b"do_syscall_stub")


def _saw_map_count(console: bytes) -> bool:
    return any(sign in console for sign in _MAP_COUNT_SIGNS)


def _diagnose(saw_map_count: bool) -> str:
    """The cause of a killed command, where UML's console named one; "" otherwise."""
    if not saw_map_count:
        return ""
    try:
        limit = Path("/proc/sys/vm/max_map_count").read_text().strip()
    except OSError:
        limit = "unknown"
    return (f"UML ran out of host memory mappings (vm.max_map_count, {limit} on this host: its mmap "
            "failed and the guest killed the command). Whatever the command compiles or allocates at "
            "large should happen before the bus starts (run_on_bus(prepare=...)); or raise the limit: "
            "sysctl -w vm.max_map_count=262144")


@dataclasses.dataclass(frozen=True)
class HostNet:
    """A point-to-point IPv4 link between this host and a UML guest: the host's end on a tap device,
    the guest's eth0 (FLEXJOINT_GUEST_ADDR inside). Made for one run, removed after it."""
    host_addr: str = "10.77.0.1"
    guest_addr: str = "10.77.0.2"
    prefix: int = 30
    routes: tuple[str, ...] = ()      # networks routed over the link on both ends (e.g. a multicast range)


def _make_tap(name: str, net: HostNet) -> None:
    for cmd in (["ip", "tuntap", "add", "dev", name, "mode", "tap"],
                ["ip", "addr", "add", f"{net.host_addr}/{net.prefix}", "dev", name],
                ["ip", "link", "set", name, "up"],
                # replace, not add: a run killed before its cleanup leaves its tap's route behind
                *(["ip", "route", "replace", r, "dev", name] for r in net.routes)):
        r = subprocess.run(cmd, capture_output=True, text=True)
        if r.returncode != 0:
            subprocess.run(["ip", "link", "del", name], capture_output=True)
            raise BusUnavailable(f"cannot make the tap device {name} for UML's link to this host "
                                 f"({' '.join(cmd)}: {r.stderr.strip()}): it needs root and /dev/net/tun")


def _run_uml(argv, iface, timeout_s, cwd, env, out, mem, prepare=None, host_net: HostNet | None = None) -> BusRun:
    # FLEXJOINT_UML_TMP: where the run's temporary files go (tests point it at their own folder).
    # It must be visible at the same path inside UML, which the hostfs root guarantees.
    root = os.environ.get("FLEXJOINT_UML_TMP") or None
    cenv = dict(env)
    # The caller's venv first on PATH and the repo on PYTHONPATH: `python -m ...` inside means
    # the same interpreter and the same work tree as outside.
    if sys.prefix != sys.base_prefix:
        vbin = os.path.join(sys.prefix, "bin")
        cenv["PATH"] = vbin + os.pathsep + cenv.get("PATH", "/usr/bin:/bin")
        cenv.setdefault("VIRTUAL_ENV", sys.prefix)
    repo = str(REPO)
    cenv["PYTHONPATH"] = repo + (os.pathsep + cenv["PYTHONPATH"] if cenv.get("PYTHONPATH") else "")
    cenv.update(FLEXJOINT_IFACE=iface, FLEXJOINT_BUS="uml", FLEXJOINT_CWD=cwd)
    cenv.setdefault("FLEXJOINT_IO_IFACE", "vcan1")      # init.sh makes it beside the control bus
    # One thread per BLAS/OpenMP pool: fewer context switches in the one-CPU guest.
    for k in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        cenv.setdefault(k, "1")
    workaround = _host_needs_xstate_workaround()
    if workaround:
        cenv = _uml_sse_only_env(cenv)
    # before any temporary file: a prepare that fails or is interrupted leaves nothing behind
    failed = _prepared(prepare, iface, "uml", timeout_s, cwd, cenv, out)
    if failed is not None:
        return failed
    run_dir = Path(tempfile.mkdtemp(prefix="flexjoint-uml-", dir=root))
    token = secrets.token_hex(8)
    umid = f"fj{token[:10]}"
    _write_env(run_dir / "env.sh", cenv)
    (run_dir / "cmd.sh").write_text("exec " + shlex.join(argv) + "\n")
    cmdline = [
        str(UML_KERNEL), f"mem={mem}", "root=/dev/root", "rootfstype=hostfs", "rootflags=/", "rw",
        "quiet", f"init={INIT_SCRIPT}", f"umid={umid}", f"uml_dir={run_dir / 'uml'}",
        "con0=null,fd:1", "con=null", "ssl=null",
        f"flexjoint_run={run_dir}", f"flexjoint_token={token}",
    ]
    tap = None
    if host_net is not None:
        tap = f"fjt{token[:8]}"
        cmdline += [f"eth0=tuntap,{tap}", f"flexjoint_net={host_net.guest_addr}/{host_net.prefix}"]
        if host_net.routes:
            cmdline.append(f"flexjoint_routes={','.join(host_net.routes)}")
    seccomp = _seccomp_fail_xstate_probe() if workaround else None
    libc = ctypes.CDLL(None, use_errno=True)

    def preexec() -> None:
        if seccomp is not None:
            if libc.prctl(38, 1, 0, 0, 0) != 0:          # PR_SET_NO_NEW_PRIVS
                os._exit(126)
            if libc.prctl(22, 2, ctypes.byref(seccomp[1]), 0, 0) != 0:   # PR_SET_SECCOMP, FILTER
                os._exit(126)

    t0 = time.monotonic()
    boot_log = bytearray()
    state = {"boot_s": None, "end_seen": False, "carry": b"", "map_count": False}
    begin = BEGIN_MARK + token.encode()
    end = END_MARK + token.encode()
    proc = None
    uml_tmp = None
    timed_out = False
    try:
        if tap is not None:
            _make_tap(tap, host_net)
        # UML's memory file (sparse, unlinked) goes to TMPDIR; tmpfs avoids disk writeback.
        shm = Path("/dev/shm")
        mem_root = root or (shm if shm.is_dir() else None)
        uml_tmp = Path(tempfile.mkdtemp(prefix="flexjoint-uml-mem-", dir=mem_root))
        proc = subprocess.Popen(
            cmdline, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
            start_new_session=True, preexec_fn=preexec, cwd=run_dir,
            env={"PATH": os.environ.get("PATH", "/usr/bin:/bin"), "TMPDIR": str(uml_tmp)},
        )

        def reader() -> None:
            # Console bytes: boot noise, then BEGIN line, the command's output, END line, noise.
            in_cmd = False
            pending = b""
            for chunk in iter(lambda: proc.stdout.read1(65536), b""):
                # the kernel's own messages come interleaved with the command's output
                seen = state["carry"] + chunk
                state["map_count"] = state["map_count"] or _saw_map_count(seen)
                state["carry"] = seen[-64:]
                if not in_cmd and not state["end_seen"]:
                    boot_log.extend(chunk)
                    i = boot_log.find(begin)
                    if i < 0:
                        continue
                    j = boot_log.find(b"\n", i)
                    if j < 0:
                        continue
                    state["boot_s"] = time.monotonic() - t0
                    in_cmd = True
                    chunk = bytes(boot_log[j + 1:])
                    del boot_log[i:]
                if in_cmd:
                    pending += chunk
                    k = pending.find(end)
                    if k >= 0:
                        out.write(pending[:k])
                        out.flush()
                        in_cmd = False
                        state["end_seen"] = True
                        pending = b""
                        continue
                    # Pass everything on at once except a tail that could be the start of the
                    # END marker split across reads.
                    hold = _marker_prefix_len(pending, end)
                    if len(pending) > hold:
                        out.write(pending[:len(pending) - hold])
                        out.flush()
                        pending = pending[len(pending) - hold:]
                else:
                    boot_log.extend(chunk)
            if pending:
                out.write(pending)
                out.flush()

        rd = threading.Thread(target=reader, daemon=True)
        rd.start()
        try:
            proc.wait(timeout_s)
        except subprocess.TimeoutExpired:
            timed_out = True
            kill_group(proc)
        rd.join(10.0)
        elapsed = time.monotonic() - t0
        if timed_out:
            return BusRun(EXIT_TIMEOUT, "uml", iface, state["boot_s"] or 0.0, elapsed, True)
        status_file = run_dir / "status"
        status = status_file.read_text().strip() if status_file.exists() else ""
        if not status.isdigit():
            tail = bytes(boot_log[-3000:]).decode(errors="replace")
            why = _diagnose(state["map_count"])
            raise UmlFailed(f"UML ended without the command's exit status (status={status!r}, "
                            f"UML exit {proc.returncode}){'; ' + why if why else ''}; console tail:\n{tail}")
        return BusRun(int(status), "uml", iface, state["boot_s"] or 0.0, elapsed,
                      diagnosis=_diagnose(state["map_count"]) if status != "0" else "")
    finally:
        if proc is not None:
            kill_group(proc)
        if tap is not None:
            subprocess.run(["ip", "link", "del", tap], capture_output=True)
        shutil.rmtree(run_dir, ignore_errors=True)
        if uml_tmp is not None:
            shutil.rmtree(uml_tmp, ignore_errors=True)


# ---------------------------------------------------------------------------------------------
# CLI

class _Terminated(Exception):
    pass


def main(args: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        prog="python -m host.hil.bus",
        description="Run a command where a CAN interface exists: an existing one, one created on this "
                    "kernel (root), or one inside User Mode Linux when this kernel has no CAN. "
                    "The command gets FLEXJOINT_IFACE and FLEXJOINT_BUS in its environment; the exit "
                    "status is the command's (124 timeout, 130 interrupted).",
    )
    ap.add_argument("--iface", default="vcan0", help="CAN interface name (default vcan0)")
    ap.add_argument("--io-iface", default=None, metavar="IFACE",
                    help="a second interface the command needs too: the drives' plant I/O link (inside "
                         "User Mode Linux there is always vcan1; on a kernel with CAN it is created as "
                         "the control bus is)")
    ap.add_argument("--method", default="auto", choices=["auto", "existing", "kernel", "uml"],
                    help="force a path (default: auto, in the order existing, kernel, uml)")
    ap.add_argument("--timeout-s", type=float, default=None, help="stop the command after this many s")
    ap.add_argument("--mem", default="1G", help="UML memory (default 1G)")
    ap.add_argument("--probe", action="store_true", help="print the path that would be taken and exit")
    ap.add_argument("--quiet", action="store_true", help="no summary line on stderr")
    ap.add_argument("--pingpong", metavar="JSON", nargs="?", const="-",
                    help="measure C-to-C and python-can-to-C round trips on the bus (booting UML if "
                         "needed; make -C firmware/port/linux first) and write them as JSON to the "
                         "file (default: stdout)")
    ap.add_argument("--duration-s", type=float, default=2.0, help="ping-pong duration per pair (2 s)")
    ap.add_argument("--classic", action="store_true", help="ping-pong with classic 8-byte frames (default FD)")
    ap.add_argument("cmd", nargs=argparse.REMAINDER, help="-- command and its arguments")
    ns = ap.parse_args(args)
    cmd = ns.cmd[1:] if ns.cmd[:1] == ["--"] else ns.cmd
    try:
        if ns.probe:
            plan = probe(ns.iface, ns.io_iface)
            print(f"{plan.method}: {plan.detail}")
            return 0
        if ns.pingpong is not None:
            target = "-" if ns.pingpong == "-" else str(Path(ns.pingpong).resolve())
            cmd = [sys.executable, "-m", "host.hil.ping", "--iface", ns.iface, "--duration-s",
                   str(ns.duration_s), *(["--classic"] if ns.classic else []), "--json", target]
        if not cmd:
            ap.error("no command given (python -m host.hil.bus -- CMD ...)")

        def on_term(signum, frame):
            raise _Terminated()

        signal.signal(signal.SIGTERM, on_term)
        # Also where the caller started us with SIGINT ignored (a background job of a script):
        # Ctrl-C / SIGINT must still stop UML and clean up.
        signal.signal(signal.SIGINT, signal.default_int_handler)
        signal.signal(signal.SIGHUP, on_term)
        r = run_on_bus(cmd, iface=ns.iface, method=ns.method, timeout_s=ns.timeout_s, mem=ns.mem,
                       io_iface=ns.io_iface)
    except BusUnavailable as e:
        print(f"host.hil.bus: {e}", file=sys.stderr)
        return 2
    except UmlFailed as e:
        print(f"host.hil.bus: {e}", file=sys.stderr)
        return 3
    except KeyboardInterrupt:
        print("host.hil.bus: interrupted; everything started was stopped", file=sys.stderr)
        return EXIT_INTERRUPTED
    except _Terminated:
        print("host.hil.bus: terminated; everything started was stopped", file=sys.stderr)
        return 143
    if not ns.quiet:
        extra = f", boot {r.boot_s:.2f} s" if r.method == "uml" else ""
        why = " (timed out)" if r.timed_out else ""
        print(f"host.hil.bus: {r.method} {r.iface}: exit {r.returncode}{why} in {r.elapsed_s:.2f} s{extra}",
              file=sys.stderr)
    return r.returncode


if __name__ == "__main__":
    sys.exit(main())
