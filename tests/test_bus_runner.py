"""host/hil/bus.py: a command run "on a CAN bus" gets the interface, its own exit status back, its output
live, and leaves nothing behind (timeout, Ctrl-C). On machines without kernel CAN this boots UML."""
from __future__ import annotations

import io
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from host.hil import bus
import json

REPO = Path(__file__).resolve().parent.parent


def _plan():
    """The bus this machine gives (BusUnavailable, a failure, where there is none: never a skip)."""
    return bus.probe("vcan0")


@pytest.fixture
def uml_tmp(tmp_path, monkeypatch):
    """This test's own folder for the runner's temporary files, so that the leftover check sees
    only what this test started (tests may run in parallel)."""
    d = tmp_path / "runner"
    d.mkdir()
    monkeypatch.setenv("FLEXJOINT_UML_TMP", str(d))
    return d


def _leftovers(d: Path) -> list[str]:
    found = [p.name for p in d.iterdir()]
    r = subprocess.run(["pgrep", "-f", str(d)], capture_output=True, text=True)
    return found + r.stdout.split()


def test_without_any_bus_the_error_says_what_to_install(monkeypatch):
    monkeypatch.setattr(bus, "iface_exists", lambda iface: False)
    monkeypatch.setattr(bus, "_kernel_has_can", lambda: False)
    monkeypatch.setattr(bus, "UML_KERNEL", Path("/nonexistent/linux.uml"))
    with pytest.raises(bus.BusUnavailable) as e:
        bus.probe("vcan7")
    assert "modprobe vcan" in str(e.value) and "apt-get install user-mode-linux" in str(e.value)
    assert bus.main(["--iface", "vcan7", "--", "true"]) == 2


def test_the_xstate_filter_is_a_valid_seccomp_program():
    buf, prog = bus._seccomp_fail_xstate_probe()
    assert prog.len == len(buf.raw) // 8 == 10
    # both ends of the program return: errno EIO for the probe, allow for the rest
    assert buf.raw[-16:-8][4:] == (0x00050005).to_bytes(4, "little")
    assert buf.raw[-8:][4:] == (0x7FFF0000).to_bytes(4, "little")


def test_sse_only_env_keeps_callers_tunables_and_choices():
    env = bus._uml_sse_only_env({"GLIBC_TUNABLES": "glibc.malloc.check=3", "NUMBA_CPU_NAME": "host"})
    assert env["GLIBC_TUNABLES"].startswith("glibc.malloc.check=3:glibc.cpu.hwcaps=-AVX512F")
    assert env["NUMBA_CPU_NAME"] == "host"


@pytest.mark.hil
@pytest.mark.uml
def test_command_sees_the_bus_and_its_exit_status_and_output_come_back(tmp_path, uml_tmp):
    _plan()
    out = io.BytesIO()
    script = ('test -e /sys/class/net/$FLEXJOINT_IFACE || exit 99; '
              'echo "cwd=$(pwd) var=$FJ_TEST_VAR bus=$FLEXJOINT_BUS"; '
              'python -c "import can, socket; '
              's = socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW); print(\'af_can ok\')"; '
              'exit 3')
    env = dict(os.environ, FJ_TEST_VAR="hello world")
    r = bus.run_on_bus(["sh", "-c", script], cwd=tmp_path, env=env, out=out, timeout_s=120)
    text = out.getvalue().decode()
    assert r.returncode == 3, text
    assert f"cwd={tmp_path} var=hello world bus={r.method}" in text
    assert "af_can ok" in text
    assert "@@FLEXJOINT" not in text and "Kernel" not in text     # boot noise is not the output
    assert _leftovers(uml_tmp) == []


def test_an_existing_control_bus_without_the_io_link_is_not_taken_and_the_error_names_the_link(monkeypatch):
    monkeypatch.setattr(bus, "iface_exists", lambda iface: iface == "vcan0")
    monkeypatch.setattr(bus, "_kernel_has_can", lambda: False)
    monkeypatch.setattr(bus, "UML_KERNEL", Path("/nonexistent/linux.uml"))
    assert bus.probe("vcan0").method == "existing"
    with pytest.raises(bus.BusUnavailable, match="vcan1 does not exist"):
        bus.run_on_bus(["true"], iface="vcan0", io_iface="vcan1", method="existing")
    with pytest.raises(bus.BusUnavailable, match="ip link add dev vcan1"):
        bus.probe("vcan0", io_iface="vcan1")


@pytest.mark.hil
@pytest.mark.uml
def test_the_command_sees_the_io_link_beside_the_control_bus(tmp_path, uml_tmp):
    _plan()
    out = io.BytesIO()
    script = 'test -e /sys/class/net/$FLEXJOINT_IFACE && test -e /sys/class/net/$FLEXJOINT_IO_IFACE && echo "io=$FLEXJOINT_IO_IFACE"'
    r = bus.run_on_bus(["sh", "-c", script], cwd=tmp_path, out=out, timeout_s=120, io_iface="vcan3")
    assert r.returncode == 0, out.getvalue().decode()
    assert "io=vcan3" in out.getvalue().decode()


@pytest.mark.hil
@pytest.mark.uml
def test_inside_the_runner_the_bus_already_exists():
    _plan()
    out = io.BytesIO()
    r = bus.run_on_bus([sys.executable, "-m", "host.hil.bus", "--probe"], cwd=REPO, out=out, timeout_s=120)
    assert r.returncode == 0
    assert out.getvalue().decode().startswith("existing:")


@pytest.mark.hil
@pytest.mark.uml
def test_timeout_stops_the_command_and_leaves_nothing_behind(uml_tmp):
    _plan()
    out = io.BytesIO()
    t0 = time.monotonic()
    r = bus.run_on_bus(["sh", "-c", "echo started; sleep 300"], out=out, timeout_s=8)
    assert r.timed_out and r.returncode == bus.EXIT_TIMEOUT
    assert time.monotonic() - t0 < 30
    assert _leftovers(uml_tmp) == []


@pytest.mark.hil
@pytest.mark.uml
def test_output_is_streamed_while_the_command_runs_and_ctrl_c_cleans_up(uml_tmp):
    _plan()
    p = subprocess.Popen([sys.executable, "-m", "host.hil.bus", "--", "sh", "-c",
                          "echo early; sleep 60; echo late"], cwd=REPO, stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, text=True)
    try:
        t0 = time.monotonic()
        first = p.stdout.readline()        # arrives while the command still sleeps
        assert first.strip() == "early"
        assert time.monotonic() - t0 < 40
        assert p.poll() is None
        p.send_signal(signal.SIGINT)
        assert p.wait(30) == bus.EXIT_INTERRUPTED
    finally:
        if p.poll() is None:
            p.kill()
    assert "late" not in p.stdout.read()
    assert _leftovers(uml_tmp) == []


@pytest.mark.hil
@pytest.mark.uml
def test_pingpong_rates_are_measured_c_to_c_and_python_to_c(tmp_path):
    _plan()
    subprocess.run(["make", "-s", "-C", str(REPO / "firmware" / "port" / "linux")], check=True)
    target = tmp_path / "pp.json"
    assert bus.main(["--quiet", "--duration-s", "1", "--pingpong", str(target)]) == 0
    res = json.loads(target.read_text())
    assert res["c_to_c"]["round_trips"] > 500 and res["c_to_c"]["stale"] == 0
    assert res["python_can_to_c"]["round_trips"] > 200
    assert res["python_raw_to_c"]["round_trips"] > 200 and res["python_raw_to_c"]["stale"] == 0
    # each rate is what was counted over the time measured (which is faster is the benchmark's
    # question, `make bench`: a shared machine reorders them, a test must not time them)
    for k in ("c_to_c", "python_can_to_c", "python_raw_to_c"):
        # (the C program prints its rate to 0.1 round trip/s and its time to 1 us)
        assert res[f"{k}_round_trips_per_s"] == pytest.approx(res[k]["round_trips"] / res[k]["elapsed_s"], rel=1e-4)


def test_a_command_killed_for_the_hosts_map_count_is_told_so():
    """UML's console line when the host refuses its mmap names the cause and what to do; a
    console without it gives no diagnosis (the exit status is then all there is)."""
    line = b"do_syscall_stub : ret = -12, offset = 0, data = 0000000000000000\n"
    assert bus._saw_map_count(b"boot noise\n" + line)
    why = bus._diagnose(True)
    assert "vm.max_map_count" in why and "sysctl -w vm.max_map_count" in why and "prepare" in why
    assert bus._diagnose(bus._saw_map_count(b"Linux version 6.1 ... booting\n")) == ""
