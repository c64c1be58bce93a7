"""`flexjoint drive` and `flexjoint sim`, as a user meets them: each command's answer on a bus of
simulated drives (the C node layer), one line and exit status 2 for bad input, recordings every
frame of which is in the file, MCAP that decodes equal to cantools, Ctrl-C leaving a readable file,
and the simulated robot reached from another process on python-can's udp_multicast."""
from __future__ import annotations

import itertools
import json
import os
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

import can
import cantools
import pytest
from mcap.reader import make_reader

from host.__main__ import main
from host.canbus import canlog, wire
from host.canbus.transport import MemoryBus
from host.canbus.wire import DriverState, NmtCommand
from host.control.params import PARAM_TABLE, load_joint_params
from host.control.fw import to_micro
from host.drive import DriveNetwork
from host.drive import params as P
from host.drive.cli import open_bus
from host.drive.mcap_log import topic_of
from host.drive.simdrives import SimDrives
from host.hil.io_link import MemoryIoLink
from host.hil.session import RigSession, nodes_for, quantized_setpoints
from host.hil.virtual import VirtualDriver
from host.loop.closed_loop import setpoints_for
from host.loop.runs import feedforward_for, load_setup
from host.paths import DBC, REPO

_channels = itertools.count()
PARAMS = load_joint_params()


@pytest.fixture
def sim():
    ch = f"flexjoint-cli-{next(_channels)}"
    s = SimDrives(can.Bus(interface="virtual", channel=ch, receive_own_messages=False), (1, 2), params=PARAMS)
    time.sleep(0.25)
    yield ch, s
    s.close()


def _run(capsys, *argv) -> tuple[int, str, str]:
    rc = main(list(argv))
    out, err = capsys.readouterr()
    return rc, out, err


def test_scan_lists_every_drive_with_state_crc_and_uptime(sim, capsys):
    ch, _ = sim
    rc, out, _ = _run(capsys, "drive", "scan", "--interface", "virtual", "--channel", ch)
    assert rc == 0
    lines = [ln for ln in out.splitlines() if ln.startswith("node")]
    assert [ln.split()[1] for ln in lines] == ["1", "2"]
    assert all("PRE_OPERATIONAL" in ln and "crc 0x" in ln and " up " in ln for ln in lines)
    assert "2 drive(s) in" in out


def test_params_dump_then_load_gives_the_same_crc(sim, capsys, tmp_path):
    ch, _ = sim
    bus = ("--interface", "virtual", "--channel", ch)
    f = tmp_path / "n1.toml"
    rc, out, _ = _run(capsys, "drive", "params", "1", "dump", str(f), *bus)
    assert rc == 0 and f"{len(PARAM_TABLE)} parameters of node 1" in out
    crc = out.split("CRC-32 ")[1].split()[0]
    assert _run(capsys, "drive", "params", "1", "set", "kp_nm_per_rad", "300", *bus)[0] == 0
    rc, out, _ = _run(capsys, "drive", "params", "1", "load", str(f), *bus)
    assert rc == 0 and f"block CRC-32 {crc}" in out
    rc, out, _ = _run(capsys, "drive", "params", "1", "get", "kp_nm_per_rad", "ts_s", *bus)
    kp = P.ParamValue(P.spec("kp_nm_per_rad"), to_micro(PARAMS[0].kp_nm_per_rad, "kp_nm_per_rad")).text()
    assert out.splitlines() == [f"kp_nm_per_rad = {kp} Nm/rad", "ts_s = 0.001 s"]      # the loaded value


@pytest.mark.parametrize("argv,message", [
    (("drive", "params", "1", "set", "kp_nm_per_rad", "5000"),
     "error: kp_nm_per_rad: '5000' is outside the allowed range [0.0, 2047.0] Nm/rad"),
    (("drive", "params", "1", "set", "kp_nm_per_rad", "abc"), "error: kp_nm_per_rad: 'abc' is not a number"),
    (("drive", "params", "1", "set", "kp_nm_per_radian", "3"), "error: unknown parameter 'kp_nm_per_radian'"),
    (("drive", "status", "9", "--timeout", "0.3"), "error: node 9: no HEARTBEAT within 0.3 s"),
])
def test_bad_input_is_one_line_and_exit_2(sim, capsys, argv, message):
    ch, _ = sim
    rc, _, err = _run(capsys, *argv, "--interface", "virtual", "--channel", ch)
    assert rc == 2 and err.startswith(message) and len(err.strip().splitlines()) == 1, err


def test_a_bus_that_does_not_exist_is_one_line_and_exit_2(capsys):
    rc, _, err = _run(capsys, "drive", "scan", "--interface", "socketcan", "--channel", "can9")
    assert rc == 2 and err.startswith("error: cannot open socketcan channel 'can9'") and "flexjoint sim" in err
    rc, _, err = _run(capsys, "drive", "scan", "--interface", "nosuch")
    assert rc == 2 and err.startswith("error: interface 'nosuch'")


def test_a_faulted_drive_shows_its_state_and_last_emcy_by_name(sim, capsys):
    ch, _ = sim
    bus = ("--interface", "virtual", "--channel", ch)
    assert _run(capsys, "drive", "nmt", "2", "start", *bus)[0] == 0
    time.sleep(1.3)                       # no master: the SYNC watchdog (1 s) faults it
    rc, out, _ = _run(capsys, "drive", "status", "2", *bus)
    assert rc == 3 and "FAULT" in out and "310 JFW_E_WATCHDOG_SYNC" in out
    # the EMCY went out when the fault latched, before this tool listened: said so, with the code by name
    assert "last EMCY: none since this tool listened" in out and "HEARTBEAT: 310 JFW_E_WATCHDOG_SYNC" in out
    rc, out, _ = _run(capsys, "drive", "nmt", "2", "clear-fault", *bus)
    assert rc == 0 and "PRE_OPERATIONAL" in out


def test_monitor_shows_every_drive_with_its_state_and_rates(sim, capsys):
    ch, _ = sim
    rc, out, _ = _run(capsys, "drive", "monitor", "--seconds", "1.0", "--interface", "virtual", "--channel", ch)
    assert rc == 0
    rows = [ln for ln in out.splitlines() if ln.strip().startswith("node")]
    assert [r.split()[1] for r in rows] == ["1", "2"]
    assert all("PRE_OPERATIONAL" in r and "HEARTBEAT" in r and "/s" in r for r in rows)
    assert "missed 0" in out


def _hil_log(tmp_path: Path) -> Path:
    """A candump log of 300 periods of the paper's arm on the robot's bus, in memory."""
    setup = load_setup()
    ff = feedforward_for(setup)
    link = MemoryIoLink()
    bus = MemoryBus(record=True)
    nodes = nodes_for(len(setup.joints))
    for n in nodes:
        bus.attach(VirtualDriver(n, grouped=True, board=link.board(n)))
    s = RigSession(setup, bus.endpoint, nodes, progress=lambda m: None, grouped=True, io_link=link)
    s.configure()
    s.nmt(NmtCommand.START, DriverState.OPERATIONAL)
    s.run("II.FF+PD+VS", ff, quantized_setpoints(setpoints_for("II.FF+PD+VS", ff)).first(300), "lockstep")
    log = tmp_path / "hil.log"
    canlog.write_log(log, [(1.0 + i * 1e-4, cid, d, fd) for i, (cid, d, fd) in enumerate(bus.frames)])
    return log


def test_a_candump_log_converts_to_mcap_every_frame_decoding_equal_to_cantools(tmp_path, capsys):
    log = _hil_log(tmp_path)
    frames = canlog.read_log(log)
    assert len(frames) > 1000
    out = tmp_path / "hil.mcap"
    rc, text, _ = _run(capsys, "drive", "convert", str(log), str(out))
    assert rc == 0 and f"{len(frames)} frames" in text
    db = cantools.database.load_file(str(DBC))
    with open(out, "rb") as f:
        reader = make_reader(f)
        got = [(schema, channel, message) for schema, channel, message in reader.iter_messages(log_time_order=False)]
    assert len(got) == len(frames)
    topics = set()
    for (t, cid, data, _fd), (schema, channel, message) in zip(frames, got):
        body = json.loads(message.data)
        assert body["can_id"] == cid and message.log_time == round(t * 1e9)
        assert channel.topic == topic_of(cid)[0]
        expected = db.get_message_by_name(topic_of(cid)[1]).decode(data, decode_choices=False)
        assert {k: body[k] for k in expected} == pytest.approx(expected)
        topics.add(channel.topic)
        sch = json.loads(schema.data)
        assert set(expected) <= set(sch["properties"])
    assert {"/flexjoint/CYCLE/group1", "/flexjoint/TORQUE_SLIM/node1", "/flexjoint/TORQUE_SLIM/node2"} <= topics
    unit = json.loads(next(s for s, c, _ in got if c.topic == "/flexjoint/TORQUE_SLIM/node1").data)
    assert unit["properties"]["tau_cmd_nm"]["description"].startswith("Nm")


def test_record_on_a_python_can_bus_writes_every_frame(sim, capsys, tmp_path):
    ch, _ = sim
    watcher = can.Bus(interface="virtual", channel=ch, receive_own_messages=False)
    seen = []
    notifier = can.Notifier(watcher, [lambda m: seen.append(m)])
    try:
        out = tmp_path / "rec.mcap"
        rc, text, _ = _run(capsys, "drive", "record", str(out), "--seconds", "0.6", "--interface", "virtual",
                           "--channel", ch)
    finally:
        notifier.stop()
        watcher.shutdown()
    assert rc == 0
    with open(out, "rb") as f:
        rec = [(json.loads(m.data)["can_id"], m.publish_time) for _, _, m in make_reader(f).iter_messages()]
    watched = [(m.arbitration_id, round(m.timestamp * 1e9)) for m in seen]
    # the recorder opened a moment after the watcher and closed a moment before it: what it has is
    # an unbroken run of what the watcher saw, frame for frame, none lost
    assert len(rec) >= 8
    i = watched.index(rec[0])
    assert watched[i:i + len(rec)] == rec


def _udp_channel() -> str:
    return f"239.74.{random.randrange(1, 250)}.{random.randrange(1, 250)}:{random.randrange(45000, 60000)}"


def _flexjoint(*argv: str, **kw) -> subprocess.Popen:
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    return subprocess.Popen([sys.executable, "-m", "host", *argv], cwd=REPO, env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, **kw)


def _wait_for_drives(net: DriveNetwork, n: int, timeout_s: float) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline and len(net.nodes_seen()) < n:
        time.sleep(0.1)


def test_ctrl_c_during_record_leaves_a_closed_readable_file(tmp_path):
    ch = _udp_channel()
    drives = SimDrives(open_bus("udp_multicast", ch), (3,), params=PARAMS[:1])
    try:
        out = tmp_path / "rec.log"
        p = _flexjoint("drive", "record", str(out), "--interface", "udp_multicast", "--channel", ch)
        time.sleep(3.0)
        p.send_signal(signal.SIGINT)
        stdout, stderr = p.communicate(timeout=20)
    finally:
        drives.close()
    assert p.returncode == 0, stderr
    frames = canlog.read_log(out)
    hb = [f for f in frames if f[1] == wire.can_id(wire.Heartbeat, 3)]
    assert len(hb) >= 3 and f"{len(frames)} frames to" in stdout


def test_the_simulated_robot_is_reached_from_another_process_and_holds_its_pose(tmp_path):
    ch = _udp_channel()
    p = _flexjoint("sim", "--interface", "udp_multicast", "--channel", ch, "--seconds", "12", "--quiet")
    try:
        with DriveNetwork(open_bus("udp_multicast", ch), own_bus=True, listen=None) as net:
            _wait_for_drives(net, 2, 20.0)
            found = net.scan()
            assert [i.node for i in found] == [1, 2], p.stderr.read() if p.poll() is not None else found
            for n in (1, 2):
                net.drive(n).nmt(NmtCommand.START)
            telem = net.stream(types=(wire.TorqueSlim,), nodes=[1])
            time.sleep(2.0)
            b = telem.get(timeout_s=0.5)
            for n in (1, 2):
                assert net.drive(n).heartbeat().state == DriverState.OPERATIONAL
            # the master's CYCLE every millisecond: the drive answers each (TORQUE_SLIM), ~1 kHz
            assert len(b.samples) > 500 and b.missed == 0
            for n in (1, 2):
                net.drive(n).nmt(NmtCommand.STOP)
        stdout, stderr = p.communicate(timeout=30)
    finally:
        if p.poll() is None:
            p.kill()
    assert p.returncode == 0, stderr
    assert "stopped after" in stdout and "with the drives running" in stdout


def test_a_node_id_that_cannot_be_is_a_usage_error_naming_the_range(capsys):
    with pytest.raises(SystemExit) as e:
        main(["drive", "status", "200"])
    err = capsys.readouterr().err
    assert e.value.code == 2 and "200 is not a node id (1..127)" in err and "Traceback" not in err


def test_a_udp_channel_with_a_bad_port_is_one_line(capsys):
    rc, _, err = _run(capsys, "drive", "scan", "--interface", "udp_multicast", "--channel", "239.1.1.1:abc")
    assert rc == 2 and "the port must be 1..65535" in err and len(err.strip().splitlines()) == 1, err


def test_ctrl_c_stops_the_simulated_robot_at_the_end_of_a_period_and_it_exits_0():
    ch = _udp_channel()
    p = _flexjoint("sim", "--interface", "udp_multicast", "--channel", ch, "--seconds", "120", "--quiet")
    try:
        with DriveNetwork(open_bus("udp_multicast", ch), own_bus=True, listen=None) as net:
            _wait_for_drives(net, 2, 60.0)
            assert len(net.nodes_seen()) == 2
        p.send_signal(signal.SIGINT)
        stdout, stderr = p.communicate(timeout=30)
    finally:
        if p.poll() is None:
            p.kill()
    assert p.returncode == 0, stderr
    assert "Ctrl-C: stopping the robot at the end of its period" in stdout, stdout   # not a KeyboardInterrupt
    assert "at once" not in stdout.replace("(again: at once)", "") and "stopped after" in stdout.splitlines()[-1]
