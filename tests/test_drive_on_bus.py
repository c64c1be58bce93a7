"""The drive tool against real joint_fw processes on a CAN bus (inside User Mode Linux where the
kernel has no CAN), UR5's six drives on the robot's bus, each command in its own process as a user
runs it (host/drive/bus_bench.py, the short case of `make bench`'s drive part):

- `drive scan` finds the six drives, each with its state, parameter CRC and uptime;
- `drive params 1 dump` then `load` gives the same block CRC;
- `drive record` during a lockstep HIL run has every frame the rig's own C logger has, frame for
  frame (kernel timestamp, id, data);
- `flexjoint sim` on the bus (a joint_fw per joint, their boards on the I/O link) is found by
  `drive scan` from another process, its drives started and stopped by `drive nmt`, stepping at
  the master's cycle while they run (`drive monitor`);
- the native gateway (the C can_udp_gateway that `python -m host.drive.bridge` runs between socketcan
  and udp_multicast) carries the drives' status frames to the group byte for byte, a tool's NMT and
  PARAM_REQUEST to the bus, never the master's CYCLE either way, and counts a packet that is not
  a frame.
The monitor's cost on the run's rate is a benchmark figure (out/bench/drive.json), not asserted."""
from __future__ import annotations

import io
import json
import os
import sys

import pytest

from host.hil import bus
from host.hil.rig import prepare_kernels_argv
from host.paths import REPO
from tests.exclusive import cpu_heavy, once_per_run

IFACE = os.environ.get("FLEXJOINT_IFACE", "vcan0")
IO_IFACE = os.environ.get("FLEXJOINT_IO_IFACE", "vcan1")


@pytest.fixture(scope="module")
def bench(tmp_path_factory):
    bus.probe(IFACE, IO_IFACE)          # BusUnavailable where there is no bus: a failure, never a skip
    out = tmp_path_factory.mktemp("drive") / "drive.json"
    def compute() -> dict:
        buf = io.BytesIO()
        with cpu_heavy():
            # the kernels of UR5's rig and of the paper arm's sim compiled on the host first, in the
            # bus's environment: a fresh clone's cold numba cache compiled them inside UML for ~3 min,
            # beside another UML run, and the sim's stop ran out of its time
            r = bus.run_on_bus([sys.executable, "-m", "host.drive.bus_bench", str(out), "--cycles", "400",
                                "--only", "idle", "record", "sim", "gateway"], iface=IFACE, io_iface=IO_IFACE, cwd=REPO,
                               out=buf, timeout_s=600, prepare=prepare_kernels_argv())
        assert r.returncode == 0 and out.exists(), buf.getvalue().decode(errors="replace")[-3000:]
        return json.loads(out.read_text())

    return once_per_run("drive_on_bus.json", compute, json.dumps, json.loads)   # once, whichever worker asks


@pytest.mark.hil
@pytest.mark.uml
def test_scan_finds_the_six_drives_of_the_robot(bench):
    idle = bench["idle"]
    assert idle["drives_found"] == 6
    assert all("PRE_OPERATIONAL" in ln and "crc 0x" in ln and " up " in ln for ln in idle["scan_lines"])


@pytest.mark.hil
@pytest.mark.uml
def test_a_dump_loads_back_to_the_same_crc(bench):
    idle = bench["idle"]
    assert idle["parameters"] == 31 and idle["crc_equal"], idle


@pytest.mark.hil
@pytest.mark.uml
def test_record_has_every_frame_the_rigs_logger_has(bench):
    rec = bench["record"]
    assert rec["equal"] and rec["recorded_frames_in_window"] == rec["rig_logger_frames"] > 400 * 7, rec


@pytest.mark.hil
@pytest.mark.uml
def test_the_simulated_robots_joint_fw_drives_are_driven_by_the_tool(bench):
    sim = bench["sim"]
    assert [ln.split()[1] for ln in sim["scan"]] == ["1", "2"] and "joint_fw" in sim["sim_first_line"], sim
    assert all("OPERATIONAL" in s for s in sim["started"]) and all("PRE_OPERATIONAL" in s for s in sim["stopped"])
    assert len(sim["cycles_per_s"]) == 2 and min(sim["cycles_per_s"]) > 50, sim["monitor"]
    # "stopped after T s: P periods, L late, M with the drives running"
    late, moving = (int(sim["sim_last_line"].split(", ")[i].split()[0]) for i in (1, 2))
    # lockstep: a step is late only when a drive did not answer within 0.2 s (a stall of the
    # UML guest), never as a matter of course
    assert moving > 500 and late <= moving // 100, sim["sim_last_line"]


@pytest.mark.hil
@pytest.mark.uml
def test_the_native_gateway_carries_status_up_and_requests_down_byte_for_byte(bench):
    gw = bench["gateway"]
    assert gw["first_line"].startswith("bridge: socketcan:") and "(native," in gw["first_line"], gw
    assert gw["returncode"] == 0, gw["stderr"]
    assert gw["got_up"] == gw["sent_up"]              # id, data, FD, BRS: the 64-byte one too; no CYCLE
    assert gw["got_down"] == gw["sent_down"]          # NMT and PARAM_REQUEST; not the tool's CYCLE
    # up 4; down 2; the CYCLE and the gateway's own 4 looped packets stopped by the filters; one bad
    assert gw["last_line"] == ("bridge: forwarded {'up': 4, 'down': 2}, lost {'up': 0, 'down': 0}; "
                               "not forwarded down: 5 by the filters, 1 not a frame"), gw
