"""joint_fw (firmware/port/linux) as a process on the bus: command line, parameter file, state
machine, parameter access, lockstep with the plant node, clean exit on SIGTERM.

The `test_inside_*` tests need a CAN interface; where there is none they are skipped, and
`test_inside_tests_pass_on_the_bus` runs them through host.hil.bus (UML on these machines)."""
from __future__ import annotations

import io
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from host.canbus.auth import Keyring
from host.hil import bus
from host.canbus import wire
from host.canbus.transport import RawCanBus
from host.canbus.wire import DriverState, NmtCommand, ParamOp
from host.control.fw import C_PARAM_FIELDS, limit_defaults, load_library
from host.control.params import SPEC, load_joint_params
from host.hil.demo import lockstep_demo
from host.hil.driver_link import DriverLink, NodeError, open_bus, recv, send
from host.hil.params_file import params_file_text
from host.hil.master import BusMaster
from host.hil.rig import run_inside
from host.control.params import block_crc32
from tests.exclusive import cpu_heavy

REPO = Path(__file__).resolve().parent.parent
FW = REPO / "firmware" / "build" / "linux" / "joint_fw"
IFACE = os.environ.get("FLEXJOINT_IFACE", "vcan0")


@pytest.fixture(scope="module")
def fw():
    subprocess.run(["make", "-s", "-C", str(REPO / "firmware" / "port" / "linux"), str(FW)], check=True)
    return FW


@pytest.fixture(scope="module")
def params_text():
    """The parameter file the rig writes: the joint's parameters, the limits and watchdog timeouts
    at the core's defaults (1000 periods for the SYNC a lockstep driver supervises in wall time)."""
    return params_file_text(load_joint_params()[0])


def test_help_names_the_required_options(fw):
    r = subprocess.run([str(fw), "--help"], capture_output=True, text=True)
    assert r.returncode == 0
    for opt in ("--iface", "--node", "--params", "--paced", "--keys", "--no-auth"):
        assert opt in r.stdout


def test_help_says_what_a_parameter_file_must_contain_and_that_it_is_optional(fw):
    ffi, lib = load_library()
    out = subprocess.run([str(fw), "--help"], capture_output=True, text=True).stdout
    lines = {ln.split()[1]: ln for ln in out.splitlines() if ln.strip()[:2].strip().isdigit()}
    assert list(lines) == C_PARAM_FIELDS                       # every parameter, in index order
    v = ffi.new("int64_t *")
    for i, name in enumerate(C_PARAM_FIELDS):
        assert ("required" in lines[name]) == (not lib.jfw_param_default(i, v)), lines[name]
    assert "[Nm/rad]" in lines["kp_nm_per_rad"] and "[periods]" in lines["wd_sync_timeout_periods"]
    assert "out of the box" in out and "[--params FILE]" in out


@pytest.mark.parametrize("args,needle", [
    ([], "required"),
    (["--iface", "vcan0"], "--iface and --node are required"),
    (["--iface", "vcan0", "--node", "0", "--no-auth", "--params", "x"], "--node must be an integer in 1..127"),
    (["--iface", "vcan0", "--node", "1", "--no-auth", "--params", "/nonexistent"], "cannot open /nonexistent"),
    (["--bogus"], "unknown or incomplete argument --bogus"),
    # issue 23: authentication is chosen, never a default
    (["--iface", "vcan0", "--node", "1"], "give one of --keys FILE (an authenticated bus) and --no-auth"),
    (["--iface", "vcan0", "--node", "1", "--keys", "k", "--no-auth"], "give one of --keys FILE"),
    (["--iface", "vcan0", "--node", "1", "--keys", "k"], "--keys needs --grouped"),
    (["--iface", "vcan0", "--node", "1", "--keys", "/nonexistent", "--grouped"], "key file /nonexistent"),
])
def test_bad_command_lines_exit_2_with_one_line(fw, args, needle):
    r = subprocess.run([str(fw), *args], capture_output=True, text=True)
    assert r.returncode == 2
    assert needle in r.stderr and len(r.stderr.strip().splitlines()) == 1


@pytest.mark.parametrize("edit,needle", [
    (lambda t: t.replace("tau_max_nm 400.000000", "tau_max_nm 40000.5"), "tau_max_nm = 40000.5 outside"),
    (lambda t: t.replace("w 0.400000", "w 0.4000001"), "w = 0.4000001: more than 6 decimals"),
    (lambda t: t.replace("eta 1.500000\n", ""), "parameter eta missing"),
    (lambda t: t + "psi 1\n", "psi given twice"),
    (lambda t: t + "nonsense 1\n", "unknown parameter nonsense"),
])
def test_bad_parameter_files_are_rejected_before_the_bus_naming_the_field(fw, params_text, tmp_path, edit, needle):
    pf = tmp_path / "p"
    pf.write_text(edit(params_text))
    r = subprocess.run([str(fw), "--iface", "nonexistent0", "--node", "1", "--no-auth", "--params", str(pf)],
                       capture_output=True, text=True)
    assert r.returncode == 2, r.stderr
    assert needle in r.stderr


# --- on the bus ------------------------------------------------------------------------------

# on the interface itself; where there is none, test_inside_tests_pass_on_the_bus runs these inside a bus
inside = pytest.mark.on_bus


@pytest.fixture
def driver(fw, params_text, tmp_path):
    pf = tmp_path / "node3.params"
    pf.write_text(params_text)
    p = subprocess.Popen([str(fw), "--iface", IFACE, "--node", "3", "--no-auth", "--params", str(pf)],
                         stdin=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    with open_bus(IFACE, [3]) as b:
        link = DriverLink(b)
        link.wait_state(3, DriverState.PRE_OPERATIONAL)
        yield p, b, link
    if p.poll() is None:
        p.send_signal(signal.SIGTERM)
        assert p.wait(5) == 0      # clean exit on SIGTERM
    assert p.returncode == 0


@inside
def test_inside_parameters_read_back_and_are_guarded_by_state_and_range(driver):
    p, b, link = driver
    assert link.param(3, ParamOp.READ, 19) == 400_000_000               # tau_max_nm
    assert link.param(3, ParamOp.WRITE, 19, 300_000_000) == 300_000_000
    assert link.param(3, ParamOp.READ, 19) == 300_000_000
    with pytest.raises(NodeError, match="OUT_OF_RANGE"):
        link.param(3, ParamOp.WRITE, 19, 10**15)
    with pytest.raises(NodeError, match="UNKNOWN_INDEX"):
        link.param(3, ParamOp.READ, 200)
    link.nmt(NmtCommand.START, 3)
    link.wait_state(3, DriverState.OPERATIONAL)
    with pytest.raises(NodeError, match="WRONG_STATE"):
        link.param(3, ParamOp.WRITE, 19, 100_000_000)
    link.nmt(NmtCommand.STOP, 3)
    link.wait_state(3, DriverState.PRE_OPERATIONAL)


@inside
def test_inside_lockstep_answers_each_sync_with_the_torque_of_that_cycle(driver):
    p, b, link = driver
    link.nmt(NmtCommand.START, 3)
    link.wait_state(3, DriverState.OPERATIONAL)
    plant = BusMaster(b, [3])                     # the master on python-can's bus, as a Transport
    sp = (round(0.01 * (1 << 24)), 0, round(2.5 * (1 << 16)), int(wire.Mode.FF_ONLY))
    for k in range(50):
        assert plant.lockstep_cycle_raw(k, [sp], counts=[0]) == [sp[2]]   # FF_ONLY: u = tau_ff, exactly
        tq = plant.last_torque[3]                 # (crc, counter, tau_cmd, tau_obs, torsion, k_lo, sat)
        assert tq[5] == k and tq[6] == 0


@inside
def test_inside_a_write_that_would_overflow_a_derived_format_is_refused_with_its_code(driver):
    p, b, link = driver
    before = link.param(3, ParamOp.READ, 4)
    with pytest.raises(NodeError, match="OUT_OF_RANGE"):
        link.param(3, ParamOp.WRITE, 4, 32767_000_000)   # l_per_s inside its field range, but L Ts > 1
    link.wait_emcy(3)
    assert link.emcy, "no EMCY naming the reason of the refused write"
    node, em = link.emcy[0]
    assert node == 3 and em.emcy_error_code == 103 and em.emcy_detail >> 16 == 4
    assert link.param(3, ParamOp.READ, 4) == before        # the block held is unchanged ...
    link.nmt(NmtCommand.START, 3)
    link.wait_state(3, DriverState.OPERATIONAL)            # ... and still loads
    link.nmt(NmtCommand.STOP, 3)
    link.wait_state(3, DriverState.PRE_OPERATIONAL)


@inside
def test_inside_start_with_a_parameter_file_the_core_rejects_sends_emcy_and_stays_pre_operational(fw, params_text, tmp_path):
    pf = tmp_path / "bad.params"
    pf.write_text(params_text.replace("l_per_s 100.000000", "l_per_s 32767.000000"))
    assert pf.read_text() != params_text
    p = subprocess.Popen([str(fw), "--iface", IFACE, "--node", "5", "--no-auth", "--params", str(pf)], stdin=subprocess.DEVNULL)
    try:
        with open_bus(IFACE, [5]) as b:
            link = DriverLink(b)
            link.wait_state(5, DriverState.PRE_OPERATIONAL)
            link.nmt(NmtCommand.START, 5)
            link.wait_emcy(5)
            assert link.emcy, "no EMCY after a START with parameters the core rejects"
            node, em = link.emcy[0]
            assert node == 5 and em.emcy_error_code in (101, 103) and em.emcy_state == DriverState.PRE_OPERATIONAL
            assert link.state[5] == DriverState.PRE_OPERATIONAL
    finally:
        p.send_signal(signal.SIGTERM)
        assert p.wait(5) == 0


@inside
def test_inside_reset_node_reloads_the_file_and_a_bad_file_keeps_the_block_with_emcy_105(fw, params_text, tmp_path):
    """RESET_NODE parses the file into a scratch block: a good file replaces the block written over
    the bus; a file broken since boot is refused as a whole (EMCY 105, detail = its line) and the
    driver stays PRE_OPERATIONAL with the block it had, which still starts."""
    pf = tmp_path / "node7.params"
    pf.write_text(params_text)
    p = subprocess.Popen([str(fw), "--iface", IFACE, "--node", "7", "--no-auth", "--params", str(pf)], stdin=subprocess.DEVNULL,
                         stderr=subprocess.PIPE, text=True)
    try:
        with open_bus(IFACE, [7]) as b:
            link = DriverLink(b)
            link.wait_state(7, DriverState.PRE_OPERATIONAL)
            assert link.param(7, ParamOp.WRITE, 19, 300_000_000) == 300_000_000
            link.nmt(NmtCommand.RESET_NODE, 7)
            link.wait_state(7, DriverState.BOOT)
            link.wait_state(7, DriverState.PRE_OPERATIONAL)
            assert link.param(7, ParamOp.READ, 19) == 400_000_000          # the file's value again
            assert link.param(7, ParamOp.WRITE, 19, 300_000_000) == 300_000_000
            # Kp's line comes before the bad one: a port that committed the lines it parsed before
            # the error would take the file's 1.3 Nm/rad over the 2.0 written here
            assert link.param(7, ParamOp.WRITE, 2, 2_000_000) == 2_000_000
            lines = params_text.splitlines()
            bad_line = next(i for i, ln in enumerate(lines, 1) if ln.startswith("tau_max_nm "))
            assert bad_line > next(i for i, ln in enumerate(lines, 1) if ln.startswith("kp_nm_per_rad "))
            pf.write_text(params_text.replace("tau_max_nm 400.000000", "tau_max_nm 40000.5"))
            link.nmt(NmtCommand.RESET_NODE, 7)
            link.wait_emcy(7)
            assert link.emcy, "no EMCY after a reset with a bad parameter file"
            node, em = link.emcy[0]
            assert (node, em.emcy_error_code, em.emcy_detail) == (7, 105, bad_line)
            assert em.emcy_state == DriverState.PRE_OPERATIONAL
            assert link.param(7, ParamOp.READ, 19) == 300_000_000          # the block held, not half a file
            assert link.param(7, ParamOp.READ, 2) == 2_000_000
            link.nmt(NmtCommand.START, 7)
            link.wait_state(7, DriverState.OPERATIONAL)
    finally:
        p.send_signal(signal.SIGTERM)
        assert p.wait(5) == 0
    assert "reset: " in p.stderr.read()


@inside
def test_inside_a_paced_driver_refuses_to_start_when_its_clock_is_not_the_configured_period(fw, params_text, tmp_path):
    # the PLL and the observer integrate over ts_s: a clock of another period would rescale them
    pf = tmp_path / "node.params"
    pf.write_text(params_text)
    p = subprocess.Popen([str(fw), "--iface", IFACE, "--node", "6", "--no-auth", "--params", str(pf), "--paced",
                          "--period-us", "2000"], stdin=subprocess.DEVNULL)
    try:
        with open_bus(IFACE, [6]) as b:
            link = DriverLink(b)
            link.wait_state(6, DriverState.PRE_OPERATIONAL)
            link.nmt(NmtCommand.START, 6)
            link.wait_emcy(6)
            assert link.emcy, "no EMCY after a paced START with a clock other than ts_s"
            node, em = link.emcy[0]
            assert node == 6 and em.emcy_error_code == 103 and em.emcy_detail == 0   # field 0: ts_s
            assert link.state[6] == DriverState.PRE_OPERATIONAL
    finally:
        p.send_signal(signal.SIGTERM)
        assert p.wait(5) == 0


@inside
def test_inside_out_of_range_setpoints_are_discarded_with_one_emcy_and_a_lasting_run_trips_the_watchdog(fw, params_text, tmp_path):
    """vel_ref 2 rad/s against vel_max 1 rad/s: never used (torque 0, no step on it), EMCY 204 once,
    and the 10th period without a valid SETPOINT latches 312 (torque off, heartbeat FAULT)."""
    pf = tmp_path / "p"
    pf.write_text(params_text + "vel_max_rad_s 1.000000\nwd_setpoint_timeout_periods 10\n")
    p = subprocess.Popen([str(fw), "--iface", IFACE, "--node", "6", "--no-auth", "--params", str(pf)], stdin=subprocess.DEVNULL)
    try:
        with open_bus(IFACE, [6]) as b:
            link = DriverLink(b)
            link.wait_state(6, DriverState.PRE_OPERATIONAL)
            link.nmt(NmtCommand.START, 6)
            link.wait_state(6, DriverState.OPERATIONAL)
            emcy, torques = [], []
            for k in range(12):
                send(b, wire.Encoder(0, k, k % 15), 6)
                send(b, wire.Setpoint(0.0, 2.0, 1.0, wire.Mode.FF_ONLY, k, k % 15), 6)
                send(b, wire.Sync(k, k % 15))
                deadline = time.monotonic() + 2.0
                while time.monotonic() < deadline:
                    got = recv(b, 0.2)
                    if got is None:
                        continue
                    link._note(got)
                    if isinstance(got[1], wire.Emcy):
                        emcy.append((k, got[1].emcy_error_code))
                    elif isinstance(got[1], wire.Torque) and got[1].cycle_index_lo == k:
                        torques.append(got[1].tau_cmd_nm)
                        break
            link.wait_state(6, DriverState.FAULT)
            link.nmt(NmtCommand.RESET_FAULT, 6)
            link.wait_state(6, DriverState.PRE_OPERATIONAL)      # latched until RESET_FAULT
    finally:
        p.send_signal(signal.SIGTERM)
        assert p.wait(5) == 0
    assert emcy == [(0, 204), (9, 312)], emcy
    assert torques == [0.0] * 12, torques


@inside
def test_inside_paced_mode_steps_on_its_own_clock_and_reports_deadline_misses(fw, params_text, tmp_path):
    pf = tmp_path / "p"
    # python-can inside UML streams far below 1 kHz: the watchdog gets 1 s (1000 periods) here
    pf.write_text(params_text + "wd_encoder_timeout_periods 1000\nwd_setpoint_timeout_periods 1000\n")
    p = subprocess.Popen([str(fw), "--iface", IFACE, "--node", "4", "--no-auth", "--params", str(pf), "--paced"],
                         stdin=subprocess.DEVNULL)
    try:
        with open_bus(IFACE, [4]) as b:
            link = DriverLink(b)
            link.wait_state(4, DriverState.PRE_OPERATIONAL)
            link.nmt(NmtCommand.START, 4)
            link.wait_state(4, DriverState.OPERATIONAL)
            t0 = time.monotonic()
            torques, telemetry = 0, []
            i = 0
            while time.monotonic() - t0 < 1.0:
                # the inputs are streamed (a paced driver starts on its first ENCODER + SETPOINT
                # after START and supervises them from then on)
                if i % 2 == 0:
                    ctr = (i // 2) % 15
                    send(b, wire.Encoder(0, 0, ctr), 4)
                    send(b, wire.Setpoint(0.0, 0.0, 1.0, wire.Mode.FF_ONLY, 0, ctr), 4)
                i += 1
                got = recv(b, 0.002)
                if got and isinstance(got[1], wire.Torque):
                    torques += 1
                    assert got[1].tau_cmd_nm == 1.0
                elif got and isinstance(got[1], wire.Telemetry):
                    telemetry.append(got[1])
            link.nmt(NmtCommand.STOP, 4)
    finally:
        p.send_signal(signal.SIGTERM)
        assert p.wait(5) == 0
    # no SYNC was sent: every TORQUE came from the driver's own 1 kHz clock
    print(f"paced: {torques} TORQUE frames in 1 s, deadline misses {telemetry[-1].deadline_misses if telemetry else None}")
    assert 300 < torques <= 1100, torques
    # a miss is a period that started late: never more than the ~1,000 periods of the second run
    assert telemetry and telemetry[-1].deadline_misses <= 1100, telemetry[-1]


def _raw_frames(b, name: str, node: int, timeout_s: float = 1.0) -> list[tuple[int, ...]]:
    """The raw signal values (wire.unpack_raw, CRC checked) of `name` frames from `node` within
    timeout_s: for the signals host/'s typed messages do not carry yet (hb_param_crc32)."""
    t = next(m for m in wire.MESSAGE_TYPES if m.DBC_NAME == name)
    cid = wire.can_id(t, node)
    out, deadline = [], time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        got = b.recv(0.05)
        if got is not None and got[0] == cid:
            out.append(wire.unpack_raw(name, got[1], cid))
    return out


def _read_block(link, node: int) -> list[int]:
    return [link.param(node, ParamOp.READ, i) for i in range(len(C_PARAM_FIELDS))]


def _spawn(fw, node: int, pf=None, *extra):
    args = [str(fw), "--iface", IFACE, "--node", str(node), "--no-auth"] + (["--params", str(pf)] if pf else []) + list(extra)
    return subprocess.Popen(args, stdin=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)


def _stop(p):
    p.send_signal(signal.SIGTERM)
    assert p.wait(5) == 0


@inside
def test_inside_store_then_reset_node_boots_the_stored_values_and_the_file_loads_back(fw, params_text, tmp_path):
    pf = tmp_path / "node8.params"
    pf.write_text(params_text)
    p = _spawn(fw, 8, pf)
    try:
        with open_bus(IFACE, [8]) as b:
            link = DriverLink(b)
            link.wait_state(8, DriverState.PRE_OPERATIONAL)
            assert link.param(8, ParamOp.WRITE, 19, 300_000_000) == 300_000_000
            assert link.param(8, ParamOp.WRITE, 27, 0) == 0                 # e2e_policy SAFETY_FIRST
            held = _read_block(link, 8)
            assert link.param(8, ParamOp.STORE, 0) == block_crc32(held)     # value: the block's CRC-32
            text = pf.read_text()
            assert "tau_max_nm 300.000000" in text and "e2e_policy 0.000000" in text
            assert not list(tmp_path.glob("*.tmp.*"))                        # renamed, nothing left over
            link.nmt(NmtCommand.RESET_NODE, 8)
            link.wait_state(8, DriverState.BOOT)
            link.wait_state(8, DriverState.PRE_OPERATIONAL)
            assert _read_block(link, 8) == held                              # the stored block, bit for bit
            (hb, *_) = _raw_frames(b, "HEARTBEAT", 8, 0.5)
            assert hb[wire.layout("HEARTBEAT").signals.index("hb_param_crc32")] == block_crc32(held)
            link.nmt(NmtCommand.START, 8)
            link.wait_state(8, DriverState.OPERATIONAL)
            with pytest.raises(NodeError, match="WRONG_STATE"):
                link.param(8, ParamOp.STORE, 0)
    finally:
        _stop(p)
    # the stored file is a parameter file like any: a new driver starts from it
    q = _spawn(fw, 8, pf)
    try:
        with open_bus(IFACE, [8]) as b:
            link = DriverLink(b)
            link.wait_state(8, DriverState.PRE_OPERATIONAL)
            assert _read_block(link, 8) == held
    finally:
        _stop(q)


@inside
def test_inside_store_through_a_symlink_replaces_the_target_keeps_its_mode_and_the_link(fw, params_text, tmp_path):
    """pf_store_file: a symlinked --params is followed (the target replaced, the link kept), the
    file keeps its mode, nothing is left over in the target's directory."""
    real_dir = tmp_path / "store"
    real_dir.mkdir()
    target = real_dir / "node9.params"
    target.write_text(params_text)
    target.chmod(0o640)
    link_path = tmp_path / "node9.link"
    link_path.symlink_to(target)
    p = _spawn(fw, 9, link_path)
    try:
        with open_bus(IFACE, [9]) as b:
            link = DriverLink(b)
            link.wait_state(9, DriverState.PRE_OPERATIONAL)
            assert link.param(9, ParamOp.WRITE, 19, 301_000_000) == 301_000_000
            link.param(9, ParamOp.STORE, 0)
    finally:
        _stop(p)
    assert link_path.is_symlink() and link_path.resolve() == target.resolve()
    assert "tau_max_nm 301.000000" in target.read_text()
    assert (target.stat().st_mode & 0o777) == 0o640
    assert not list(real_dir.glob("*.tmp.*")) and not list(tmp_path.glob("*.tmp.*"))


@inside
def test_inside_restore_defaults_is_the_factory_block_volatile_until_store(fw, params_text, tmp_path):
    pf = tmp_path / "node9.params"
    pf.write_text(params_text)
    p = _spawn(fw, 9, pf)
    try:
        with open_bus(IFACE, [9]) as b:
            link = DriverLink(b)
            link.wait_state(9, DriverState.PRE_OPERATIONAL)
            file_block = _read_block(link, 9)
            link.param(9, ParamOp.RESTORE_DEFAULTS, 0)
            factory = _read_block(link, 9)
            assert factory[:21] == [0] * 21                                   # control parameters 0
            assert factory[24] == round(limit_defaults()["wd_sync_timeout_periods"] * 1e6) == 1000 * 10**6
            link.nmt(NmtCommand.START, 9)
            link.wait_emcy(9)
            assert link.emcy and link.emcy[0][1].emcy_error_code == 101     # START refused until written
            assert link.state[9] == DriverState.PRE_OPERATIONAL
            with pytest.raises(NodeError, match="STORAGE_ERROR"):            # the factory block would not boot
                link.param(9, ParamOp.STORE, 0)
            assert pf.read_text() == params_text                             # the file is untouched
            link.nmt(NmtCommand.RESET_NODE, 9)                               # volatile: the file again
            link.wait_state(9, DriverState.BOOT)
            link.wait_state(9, DriverState.PRE_OPERATIONAL)
            assert _read_block(link, 9) == file_block
    finally:
        _stop(p)


@inside
def test_inside_without_params_the_driver_boots_the_factory_block_and_is_configured_over_can(fw, params_text, tmp_path):
    want = {m.group(1): m.group(2) for m in re.finditer(r"^(\w+) (-?\d+\.\d{6})$", params_text, re.M)}
    micro = {k: int(v.replace(".", "")) for k, v in want.items()}
    p = _spawn(fw, 10)
    try:
        with open_bus(IFACE, [10]) as b:
            link = DriverLink(b)
            link.wait_state(10, DriverState.PRE_OPERATIONAL)
            assert _read_block(link, 10)[:21] == [0] * 21
            for i, name in enumerate(C_PARAM_FIELDS):
                if name in micro:
                    assert link.param(10, ParamOp.WRITE, i, micro[name]) == micro[name]
            assert link.param(10, ParamOp.READ, 24) == SPEC["wd_sync_timeout_periods"].default_micro
            with pytest.raises(NodeError, match="STORAGE_ERROR"):            # no --params: no storage
                link.param(10, ParamOp.STORE, 0)
            link.wait_emcy(10)
            assert [(n, e.emcy_error_code) for n, e in link.emcy] == [(10, 106)]
            link.nmt(NmtCommand.START, 10)
            link.wait_state(10, DriverState.OPERATIONAL)
            plant = BusMaster(b, [10])
            sp = (0, 0, round(1.5 * (1 << 16)), int(wire.Mode.FF_ONLY))
            for k in range(20):
                assert plant.lockstep_cycle_raw(k, [sp], counts=[0]) == [sp[2]]
    finally:
        _stop(p)


@inside
def test_inside_a_file_without_the_watchdog_fields_holds_the_factory_values_of_the_mode(fw, params_text, tmp_path):
    """The parser starts from jfw_node_params_defaults: ENCODER/SETPOINT watchdog 10 periods
    lockstep, JFW_NODE_PACED_WD_PERIODS (50) paced; RESTORE_DEFAULTS gives the same."""
    pf = tmp_path / "p"
    pf.write_text(params_text)
    assert "wd_encoder" not in params_text
    for node, extra, want in ((11, (), 10), (12, ("--paced",), 50)):
        p = _spawn(fw, node, pf, *extra)
        try:
            with open_bus(IFACE, [node]) as b:
                link = DriverLink(b)
                link.wait_state(node, DriverState.PRE_OPERATIONAL)
                assert [link.param(node, ParamOp.READ, i) for i in (25, 26)] == [want * 10**6] * 2
                link.param(node, ParamOp.RESTORE_DEFAULTS, 0)
                assert [link.param(node, ParamOp.READ, i) for i in (25, 26)] == [want * 10**6] * 2
        finally:
            _stop(p)


@inside
def test_inside_a_param_request_of_the_wrong_length_is_answered_bad_request(driver):
    p, b, link = driver
    cid = wire.can_id(wire.ParamRequest, 3)
    lay = wire.layout("PARAM_REQUEST")
    vals = {"param_op": int(ParamOp.READ), "param_index": 19, "param_seq": 99}
    data = wire.pack_raw("PARAM_REQUEST", [vals.get(s, 0) for s in lay.signals])
    b.send(cid, data[:8], True)                                         # 8 of 12 bytes
    deadline, resp = time.monotonic() + 3.0, None
    while resp is None and time.monotonic() < deadline:
        got = recv(b, 0.2)
        if got and isinstance(got[1], wire.ParamResponse):
            resp = got[1]
    assert resp is not None, "no PARAM_RESPONSE to a short request"
    assert (resp.param_status, resp.param_op, resp.param_index, resp.param_seq, resp.param_value_micro) == \
        (wire.ParamStatus.BAD_REQUEST, ParamOp.READ, 19, 99, 0)


@inside
def test_inside_two_drivers_and_the_plant_run_in_lockstep():
    res = lockstep_demo(IFACE, [1, 2], 300)
    assert res["cycles"] == 300 and res["joint_fw_exit"] == [0, 0]
    assert 7 <= res["frames_per_cycle"] < 8       # 7 per cycle plus heartbeats and telemetry


@inside
@pytest.mark.parametrize("grouped", [False, True], ids=["layout1", "layout2"])
def test_inside_the_drives_read_their_encoders_over_the_plant_io_link_bit_for_bit(fw, tmp_path, grouped):
    """joint_fw --io-iface: each drive reads its count of each cycle on its board, over the plant
    I/O link (vcan1 inside the bus), and writes its torque there; the control bus carries no count,
    and the run is the in-process loop's bit for bit."""
    m = run_inside(["II.FF+PD+VS"], IFACE, tmp_path, cycles=400, progress=lambda s: None, grouped=grouped,
                   io_iface="vcan1")
    assert m["hil_vs_in_process"]["II.FF+PD+VS"]["bit_identical"] and "plant I/O link vcan1" in m["encoder"]
    ids = {int(line.split()[2].split("#")[0], 16) for line in (tmp_path / "can.log").read_text().splitlines()}
    assert not ids & {wire.can_id(wire.Encoder, n) for n in (1, 2)}          # no count on the control bus
    assert wire.can_id(wire.Cycle, 1) in ids if grouped else wire.can_id(wire.Sync) in ids
    assert "0 steps without a count" in (tmp_path / "joint_fw_node1.log").read_text()


@inside
def test_inside_one_system_call_sends_and_receives_a_batch_of_frames_as_single_sends_would():
    """RawCanBus.send_many / recv_many (sendmmsg, recvmmsg: the HIL's hot path inside UML) carry
    classic and FD frames byte for byte, in order; recv_many returns what is queued, up to its
    limit, and [] when nothing comes within the timeout."""
    frames = [(0x100 + i, bytes(range(i, i + 8))) for i in range(5)]
    fd_frames = [(0x480 + i, bytes([i]) * 48) for i in range(3)]
    with RawCanBus(IFACE, None) as rx, RawCanBus(IFACE, []) as tx:
        assert tx.send_many(frames) == 5 and tx.send_many(fd_frames, fd=True) == 3
        got = rx.recv_many(4, 1.0) + rx.recv_many(16, 1.0)
        assert got == frames + fd_frames
        t0 = time.monotonic()
        assert rx.recv_many(4, 0.1) == [] and time.monotonic() - t0 >= 0.1
        assert rx.recv_many(4, 0.0) == []


@inside
def test_inside_paced_drives_read_the_newest_count_on_their_boards(fw, tmp_path):
    """Paced, the drives step on their own clocks: each period's board read takes the newest count
    the plant put on the I/O link, if one came since the last read. The run goes through without a
    fault (no encoder watchdog) and the control bus carries no count.

    A paced run inside UML is late now and then (the plant shares the guest's one CPU with the
    drives and the suite's other worker): a fault in a run over its real-time budget is the lateness's
    (the arm runs away: 331), not the boards', and the run is made again, up to 3 times; a fault in
    a run within its budget fails at once, and so do 3 faulted runs."""
    tries = []
    for attempt in range(3):
        folder = tmp_path / f"try{attempt}"
        m = run_inside(["II.FF+PD+VS"], IFACE, folder, mode="paced", cycles=600, compare=False,
                       progress=lambda s: None, io_iface="vcan1")
        faults = m.get("driver_faults", {}).get("II.FF+PD+VS", [])
        if "failed" not in m and faults == []:
            break
        tries.append((m.get("failed"), faults, m["realtime"]["line"]))
        assert not m["realtime"]["within_budget"], tries          # within budget: the boards' fault
    else:
        raise AssertionError(f"3 paced runs faulted, each over its real-time budget: {tries}")
    ids = {int(line.split()[2].split("#")[0], 16) for line in (folder / "can.log").read_text().splitlines()}
    assert not ids & {wire.can_id(wire.Encoder, n) for n in (1, 2)}
    for node in (1, 2):
        # its exit line: the link's frames all well-formed, every torque sent (the periods without a
        # new count, from START until the plant streams and wherever the clocks drift, are bridged;
        # a run of 50 of them would have tripped the watchdog, which the check above excludes)
        line = next(x for x in (folder / f"joint_fw_node{node}.log").read_text().splitlines() if "I/O link" in x)
        assert " 0 bad frames, 0 torques not sent" in line, line


@pytest.mark.hil
@pytest.mark.uml
@pytest.mark.via_bus
def test_inside_tests_pass_on_the_bus(fw):
    out = io.BytesIO()
    # a paced run in real time inside: not beside the fault suite (3 paced runs over their budget
    # were seen in make test beside other work)
    with cpu_heavy():
        r = bus.run_on_bus([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "-m", "on_bus",
                            str(Path(__file__).resolve())], cwd=REPO, out=out, timeout_s=600)
    text = out.getvalue().decode(errors="replace")
    assert r.returncode == 0, text
    # the tests marked on_bus here (what the conftest deselected outside), each of them run and passed
    def instances(f) -> int:        # a parametrized test runs once per parameter set
        return max(1, sum(len(m.args[1]) for m in f.pytestmark if m.name == "parametrize"))
    n_on_bus = sum(instances(f) for f in globals().values()
                   if callable(f) and any(m.name == "on_bus" for m in getattr(f, "pytestmark", [])))
    assert n_on_bus >= 10 and f"{n_on_bus} passed" in text, text


@pytest.mark.parametrize("text,mode,needle", [
    ("drive_key = 000102030405060708090a0b0c0d0e0f\ncycle_key = 101112131415161718191a1b1c1d1e1f\n", 0o644,
     "readable by others (mode 644): chmod 600 it"),
    ("drive_key = 0001\ncycle_key = 101112131415161718191a1b1c1d1e1f\n", 0o600, "line 1: drive_key must be 32 hex digits"),
    ("drive_key = 000102030405060708090a0b0c0d0e0f\n", 0o600, "cycle_key missing"),
    ("drive_key = 000102030405060708090a0b0c0d0e0f\ndrive_key = 000102030405060708090a0b0c0d0e0f\n", 0o600,
     "line 2: drive_key given twice"),
    ("secret = 1\n", 0o600, "line 1: expected 'drive_key = HEX' or 'cycle_key = HEX'"),
])
def test_a_bad_key_file_stops_the_driver_with_one_line_before_it_touches_the_bus(fw, tmp_path, text, mode, needle):
    kf = tmp_path / "node1.keys"
    kf.write_text(text)
    kf.chmod(mode)
    r = subprocess.run([str(fw), "--iface", "nonexistent0", "--node", "1", "--grouped", "--keys", str(kf)],
                       capture_output=True, text=True)
    assert r.returncode == 2 and needle in r.stderr and len(r.stderr.strip().splitlines()) == 1, r.stderr


def test_the_hosts_keyring_writes_a_key_file_the_driver_takes(fw, tmp_path):
    kf = Keyring.generate([1]).write_drive_file(1, tmp_path / "node1.keys")
    assert kf.stat().st_mode & 0o777 == 0o600
    sessions = []
    for _ in range(3):
        r = subprocess.run([str(fw), "--iface", "nonexistent0", "--node", "1", "--grouped", "--keys", str(kf)],
                           capture_output=True, text=True)
        assert r.returncode == 1 and "cannot open nonexistent0" in r.stderr      # past the keys, at the bus
        sessions.append(int((tmp_path / "node1.keys.session").read_text()))
    # the next session base beside the key file: up by 65,536 at every start (a host takes only a
    # session above the one it follows)
    assert sessions[1] - sessions[0] == sessions[2] - sessions[1] == 65536
