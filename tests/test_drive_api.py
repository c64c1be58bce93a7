"""The drive API (host/drive), as a specification, against the drives' own C node layer on
python-can's `virtual` bus (host/drive/simdrives.py: no kernel, no process):

- a scan finds every drive from its heartbeats, with its state, fault, parameter CRC and uptime;
- every parameter is reached by name in its unit; a value outside its range or of the wrong type is
  refused before anything is sent, naming the range; what the drive refuses comes back as an
  exception naming the node and the reason;
- a dump loads back to the same CRC, checked against HEARTBEAT; STORE survives RESET_NODE;
  RESTORE_DEFAULTS gives the factory block;
- NMT moves the drive, a fault is named (state and last EMCY) and cleared;
- a wait never hangs: a node without a drive, a drive that stops answering mid-command, each ends
  in its timeout with what was awaited;
- the telemetry stream loses no frame, and a slow consumer is told how many it missed;
- two tools on one bus at once each get their own answers.
"""
from __future__ import annotations

import itertools
import re
import threading
import time

import can
import pytest

from host.canbus import wire
from host.canbus.auth import AuthenticatedBus, HostAuth, Keyring
from host.canbus.wire import DriverState, NmtCommand
from host.control.params import PARAM_TABLE, block_crc32, load_joint_params
from host.drive import (DriveError, DriveFaulted, JointSetpoint, DriveNetwork, DriveRefused, DriveTimeout, NoDrive,
                        ParameterError)
from host.control.fw import to_micro
from host.drive import params as P
from host.drive.cli import open_bus
from host.drive.errors import BusOpenError
from host.paths import REPO
from host.drive.simdrives import SimDrives

_channels = itertools.count()
PARAMS = load_joint_params()


@pytest.fixture
def channel():
    return f"flexjoint-test-{next(_channels)}"


def _bus(channel: str) -> can.BusABC:
    return can.Bus(interface="virtual", channel=channel, receive_own_messages=False)


@pytest.fixture
def robot(channel):
    """Two drives booted with the project's parameters, and a network on the same bus."""
    sim = SimDrives(_bus(channel), (1, 2), params=PARAMS, grouped=True)
    net = DriveNetwork(_bus(channel), own_bus=True)
    yield sim, net
    net.close()
    sim.close()


@pytest.fixture
def factory_drive(channel):
    """One drive out of the box (the factory block: START refused until the control parameters are written)."""
    sim = SimDrives(_bus(channel), (5,), params=None, grouped=True)
    net = DriveNetwork(_bus(channel), own_bus=True)
    yield sim, net
    net.close()
    sim.close()


def test_a_scan_finds_every_drive_with_its_state_crc_and_uptime_in_under_a_second(robot):
    sim, net = robot
    time.sleep(0.3)
    t0 = time.monotonic()
    found = net.scan()
    assert time.monotonic() - t0 < 1.0
    assert [i.node for i in found] == [1, 2]
    for i in found:
        assert i.state == DriverState.PRE_OPERATIONAL and i.error_code == 0 and i.error_name == "OK"
        held = [sim.drivers[i.node].param(p.index) for p in PARAM_TABLE]
        assert i.param_crc32 == block_crc32(held)
        assert 0 <= i.uptime_s < 60


def test_a_parameter_is_read_and_written_by_name_in_its_unit(robot):
    _, net = robot
    d = net.drive(1)
    assert d.read("kp_nm_per_rad").value == pytest.approx(PARAMS[0].kp_nm_per_rad, abs=1e-6)
    v = d.write("kp_nm_per_rad", 321.5)
    assert v.micro == 321_500_000 and d.read("kp_nm_per_rad").text() == "321.5"
    assert d.write("actuation_delay_periods", 2).value == 2


@pytest.mark.parametrize("name,value,match", [
    ("kp_nm_per_rad", 5000, r"kp_nm_per_rad: 5000 is outside the allowed range \[0.0, 2047.0\] Nm/rad"),
    ("kp_nm_per_rad", -1, r"outside the allowed range"),
    ("kp_nm_per_rad", "fast", r"'fast' is not a number"),
    ("kp_nm_per_rad", True, r"not a number \(bool\)"),
    ("kp_nm_per_rad", float("nan"), r"not finite"),
    ("actuation_delay_periods", 1.5, r"not an integer"),
    ("no_such_gain", 1, r"unknown parameter 'no_such_gain'"),
])
def test_a_bad_value_is_refused_before_anything_is_sent(robot, name, value, match):
    _, net = robot
    d = net.drive(1)
    sent_before = net.frames_seen
    with pytest.raises(ParameterError, match=match):
        d.write(name, value)
    time.sleep(0.05)
    assert net.frames_seen - sent_before < 5          # heartbeats only: no request, no response


def test_what_the_drive_refuses_names_the_node_and_the_reason(robot):
    _, net = robot
    d = net.drive(2)
    d.nmt(NmtCommand.START)
    with pytest.raises(DriveRefused, match=r"node 2: WRITE kp_nm_per_rad: WRONG_STATE: the drive is OPERATIONAL"):
        d.write("kp_nm_per_rad", 100)
    d.nmt(NmtCommand.STOP)
    # inside the table's range but a derived format overflows: the drive's EMCY gives the reason
    with pytest.raises(DriveRefused, match=r"node 2: WRITE l_per_s: OUT_OF_RANGE: 10[0-9] "):
        d.write("l_per_s", 30000)


def test_a_dump_loads_back_to_the_same_crc_checked_against_heartbeat(robot, tmp_path):
    _, net = robot
    d = net.drive(1)
    crc0 = d.check_crc()
    f = tmp_path / "node1.toml"
    f.write_text(P.dump_text(d.dump(), "test"))
    d.write("kp_nm_per_rad", 111)
    assert d.check_crc() != crc0
    d.load(f)
    assert d.check_crc() == crc0 == d.heartbeat().param_crc32
    assert P.load_file(f) == {p.name: d.read(p.name).micro for p in PARAM_TABLE}


def test_a_toml_with_an_unknown_key_or_a_bad_value_is_refused_naming_file_and_key(robot, tmp_path):
    _, net = robot
    d = net.drive(1)
    f = tmp_path / "bad.toml"
    f.write_text("kp_nm_per_rad = 300\nkp_gain = 2\n")
    with pytest.raises(ParameterError, match=r"bad.toml: unknown parameter 'kp_gain'"):
        d.load(f)
    f.write_text('kp_nm_per_rad = "high"\n')
    with pytest.raises(ParameterError, match=r"bad.toml: kp_nm_per_rad: 'high' is not a number"):
        d.load(f)
    assert d.read("kp_nm_per_rad").value == pytest.approx(PARAMS[0].kp_nm_per_rad, abs=1e-6)   # nothing written


def test_store_survives_a_reset_and_restore_defaults_gives_the_factory_block(robot):
    _, net = robot
    d = net.drive(1)
    d.write("kp_nm_per_rad", 222)
    stored = d.store()
    d.write("kp_nm_per_rad", 333)
    d.nmt(NmtCommand.RESET_NODE)
    assert d.read("kp_nm_per_rad").value == 222 and d.check_crc() == stored
    factory = d.restore_defaults()
    assert d.read("kp_nm_per_rad").value == 0 and d.heartbeat().param_crc32 == factory
    with pytest.raises(DriveRefused, match=r"node 1: START refused: EMCY 101"):
        d.nmt(NmtCommand.START, timeout_s=0.5)


def test_a_factory_drive_is_configured_by_name_and_started(factory_drive):
    _, net = factory_drive
    d = net.drive(5)
    for f in P.PARAM_TABLE:
        if f.toml_key:
            d.write(f.name, P.ParamValue(f, _micro_of(f.name)).text())
    assert d.nmt(NmtCommand.START).state == DriverState.OPERATIONAL


def _micro_of(name: str) -> int:
    return to_micro(getattr(PARAMS[0], name), name)


def test_a_fault_is_named_with_its_last_emcy_and_cleared(robot):
    _, net = robot
    d = net.drive(1)
    d.nmt(NmtCommand.START)
    # no CYCLE comes: the SYNC watchdog (1000 periods, wall time) faults the drive with 310
    info = d.wait_state(DriverState.FAULT, timeout_s=3.0)
    assert info.error_code == 310 and "WATCHDOG" in info.error_name
    with pytest.raises(DriveFaulted, match=r"node 1: in FAULT, error 310 JFW_E_WATCHDOG\w*; last EMCY 310"):
        d.raise_if_faulted()
    assert d.clear_fault().state == DriverState.PRE_OPERATIONAL


def test_a_node_with_no_drive_is_no_drive_within_the_timeout(robot):
    _, net = robot
    t0 = time.monotonic()
    with pytest.raises(NoDrive, match=r"node 9: no HEARTBEAT within 0.3 s"):
        net.drive(9, timeout_s=0.3)
    assert time.monotonic() - t0 < 1.0


def test_a_drive_that_stops_answering_mid_command_times_out_naming_the_request(robot):
    sim, net = robot
    d = net.drive(2)
    sim.silence(2)
    with pytest.raises(DriveTimeout, match=r"node 2: no PARAM_RESPONSE to READ kp_nm_per_rad within 0.3 s"):
        d.read("kp_nm_per_rad", timeout_s=0.3)
    with pytest.raises(DriveTimeout):
        d.read("ts_s")                              # the default timeout: 1 s, not a hang


def test_the_telemetry_stream_loses_no_frame_and_a_slow_consumer_is_told_what_it_missed(robot):
    sim, net = robot
    fast = net.stream(types=(wire.Heartbeat,), nodes=[1])
    slow = net.stream(types=(wire.Heartbeat,), nodes=[1], maxlen=2)
    time.sleep(0.65)
    got = fast.get(timeout_s=0.1)
    assert got.missed == 0 and len(got.samples) >= 5 and all(s.node == 1 for s in got.samples)
    b = slow.get(timeout_s=0.1)
    assert len(b.samples) == 2 and b.missed == slow.received - 2 >= 3
    assert slow.get(timeout_s=0.0).missed == 0      # told once, not again


def test_a_network_listens_to_the_drives_status_only_unless_asked(robot, channel):
    _, net = robot
    with pytest.raises(DriveError, match=r"does not listen to TORQUE_SLIM"):
        net.stream(types=(wire.TorqueSlim,))
    every = DriveNetwork(_bus(channel), own_bus=True, listen=None)
    try:
        assert every.stream(types=(wire.TorqueSlim,)) is not None
    finally:
        every.close()


def test_two_tools_on_one_bus_each_get_their_own_answers(robot, channel):
    _, net = robot
    other = DriveNetwork(_bus(channel), own_bus=True)
    try:
        names = [p.name for p in PARAM_TABLE]
        out: dict[str, list] = {"a": [], "b": []}
        errors: list[BaseException] = []

        def reader(n: DriveNetwork, key: str, order: list[str]) -> None:
            try:
                d = n.drive(1)
                out[key] = [(name, d.read(name).micro) for name in order]
            except BaseException as e:  # noqa: BLE001 - handed to the test thread
                errors.append(e)

        ts = [threading.Thread(target=reader, args=(net, "a", names)),
              threading.Thread(target=reader, args=(other, "b", names[::-1]))]
        for t in ts:
            t.start()
        for t in ts:
            t.join(20)
        assert not errors, errors
        assert dict(out["a"]) == dict(out["b"]) and len(out["a"]) == len(names)
        assert dict(out["a"])["kp_nm_per_rad"] == _micro_of("kp_nm_per_rad")
    finally:
        other.close()


def test_an_interface_that_does_not_exist_is_one_line_naming_it():
    with pytest.raises(BusOpenError, match=r"interface 'nosuchbus'"):
        open_bus("nosuchbus", "x")
    with pytest.raises(BusOpenError, match=r"cannot open socketcan channel 'can9'"):
        open_bus("socketcan", "can9")


def test_the_readmes_example_runs_as_written(channel):
    """README "Talk to a drive": its API example, on the virtual bus in place of vcan0."""
    text = (REPO / "README.md").read_text()
    code = re.search(r"```python\n(import can\nfrom host\.drive import DriveNetwork.*?)```", text, re.S).group(1)
    bus_expr = 'can.Bus(interface="socketcan", channel="vcan0", fd=True)'
    assert bus_expr in code
    sim = SimDrives(_bus(channel), (1,), params=PARAMS[:1])
    try:
        scope: dict = {}
        exec(code.replace(bus_expr, f'can.Bus(interface="virtual", channel="{channel}", receive_own_messages=False)'),
             scope)
        assert scope["batch"].missed == 0 and scope["d"].node == 1
    finally:
        sim.close()


class _Board:
    def __init__(self) -> None:
        self.written: list[tuple[int, int]] = []

    def encoder_read(self, k: int) -> int:
        return 0

    def torque_write(self, k: int, tau_q16: int) -> None:
        self.written.append((k, tau_q16))


@pytest.mark.parametrize("grouped", [True, False], ids=["layout2", "layout1"])
def test_a_commanders_cycle_steps_the_drives_with_its_references(channel, grouped):
    boards = {1: _Board(), 2: _Board()}
    sim = SimDrives(_bus(channel), (1, 2), params=PARAMS, grouped=grouped, boards=boards.get)
    net = DriveNetwork(_bus(channel), own_bus=True, listen=None)
    try:
        for n in (1, 2):
            net.drive(n).nmt(NmtCommand.START)
        cmd = net.commander((1, 2), grouped=grouped)
        for k in range(20):
            cmd.send(k, {1: JointSetpoint(tau_ff_nm=1.5, mode=wire.Mode.FF_ONLY),
                         2: JointSetpoint(tau_ff_nm=-0.25, mode=wire.Mode.FF_ONLY)})
            time.sleep(0.002)
        time.sleep(0.1)
        # FF_ONLY passes the feed-forward through: every step's power stage got exactly it (Q16)
        assert [k for k, _ in boards[1].written[-20:]] == list(range(20))
        assert {t for k, t in boards[1].written[-20:]} == {round(1.5 * 65536)}
        assert {t for k, t in boards[2].written[-20:]} == {round(-0.25 * 65536)}
        with pytest.raises(ParameterError, match=r"node 1: tau_ff_nm 900 is outside the wire's range"):
            cmd.send(20, {1: JointSetpoint(tau_ff_nm=900), 2: JointSetpoint()})
        with pytest.raises(ParameterError, match=r"no setpoint for node\(s\) \[2\]"):
            cmd.send(20, {1: JointSetpoint()})
    finally:
        net.close()
        sim.close()


def test_a_load_whose_values_depend_on_each_other_loads_in_any_order(robot):
    """The drive checks each write against the held block (theta_min < theta_max): a file moving
    both limits past each other is written again until it is in, not left half-written."""
    _, net = robot
    d = net.drive(1)
    # the held limits are [-6.3, 6.3] rad; [7, 8] needs theta_max first, the file has theta_min first
    d.load({"theta_min_rad": 7_000_000, "theta_max_rad": 8_000_000})
    assert d.read("theta_min_rad").value == 7.0 and d.read("theta_max_rad").value == 8.0


def test_a_block_that_cannot_load_is_refused_naming_what_was_left(robot):
    _, net = robot
    d = net.drive(1)
    # theta_max 8 goes in (above the held theta_min), theta_min 9 never can: named, with its EMCY
    with pytest.raises(DriveRefused, match=r"node 1: the block does not load as a whole: 1 of 2 written, "
                                           r"refused: node 1: WRITE theta_min_rad: OUT_OF_RANGE: 103 "):
        d.load({"theta_min_rad": 9_000_000, "theta_max_rad": 8_000_000})


def test_a_refusal_names_its_own_emcy_never_an_older_one(robot):
    _, net = robot
    d = net.drive(2)
    with pytest.raises(DriveRefused, match=r"OUT_OF_RANGE: 10[0-9] "):
        d.write("l_per_s", 30000)                     # a derived check: its EMCY
    # theta_min above theta_max: refused by the drive's block check, with its own EMCY or none, but
    # not the l_per_s one above
    with pytest.raises(DriveRefused) as e:
        d.write("theta_min_rad", 7.0)
    assert "l_per_s" not in str(e.value) and "0x" not in str(e.value).split("theta_min_rad")[0]


@pytest.mark.parametrize("value,match", [("1.0000005", "more than 6 decimals"), ("1e999999", "outside the allowed"),
                                         ("3" * 5000, r"'3333.*\.\.\. is outside")])
def test_a_value_the_drive_cannot_hold_exactly_is_refused(value, match):
    with pytest.raises(ParameterError, match=match):
        P.to_micro(P.spec("kp_nm_per_rad"), value)


# --- an authenticated robot (issue 23): the tool with the robot's keyring, and without ---------------

def test_with_the_robots_keyring_the_tool_reads_writes_and_starts_an_authenticated_drive(channel):
    keys = Keyring.generate([1, 2])
    sim = SimDrives(_bus(channel), (1, 2), params=PARAMS, grouped=True, keys=keys)
    net = DriveNetwork(AuthenticatedBus(_bus(channel), HostAuth(keys)), own_bus=True)
    try:
        d = net.drive(1)                                       # at once: the send waits for a HEARTBEAT
        assert d.write("kp_nm_per_rad", 321.5).micro == 321_500_000
        assert d.read("kp_nm_per_rad").text() == "321.5"
        assert d.nmt(NmtCommand.START).state == DriverState.OPERATIONAL
        assert d.nmt(NmtCommand.STOP).state == DriverState.PRE_OPERATIONAL
        assert [s.drivers[n].node.auth_fails for s in (sim,) for n in (1, 2)] == [0, 0]
    finally:
        net.close()
        sim.close()


def test_without_the_keyring_the_tool_is_not_answered_and_the_drive_counts_it(channel):
    keys = Keyring.generate([1])
    sim = SimDrives(_bus(channel), (1,), params=PARAMS, grouped=True, keys=keys)
    stranger = DriveNetwork(_bus(channel), own_bus=True)
    other = DriveNetwork(AuthenticatedBus(_bus(channel), HostAuth(Keyring.generate([1]))), own_bus=True)
    try:
        with pytest.raises(DriveTimeout, match="no PARAM_RESPONSE"):
            stranger.drive(1).write("kp_nm_per_rad", 1.0)
        with sim.lock:
            node = sim.drivers[1].node
            assert node.state == DriverState.PRE_OPERATIONAL and node.auth_fails == 1     # counted, dropped
            assert node.params.kp_nm_per_rad == to_micro(PARAMS[0].kp_nm_per_rad, "kp_nm_per_rad")
        # a keyring of another robot: the drive's HEARTBEAT does not verify, it is never seen (the
        # message says why), and nothing is sent
        with pytest.raises(NoDrive, match="HEARTBEATs failed authentication"):
            other.drive(1).nmt(NmtCommand.START)
        with sim.lock:
            assert sim.drivers[1].node.auth_fails == 1 and sim.drivers[1].node.state == DriverState.PRE_OPERATIONAL
    finally:
        stranger.close()
        other.close()
        sim.close()
