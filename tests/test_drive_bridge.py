"""host.drive.bridge, the gateway a tool on another machine reaches a robot's bus through (the
dashboard on the host, the drives inside UML): the drives' status frames go to the tool's side, a
tool's NMT and PARAM_REQUEST to the robot's, and the cyclic stream stays where it is. The native
gateway (C, between socketcan and udp_multicast) gets the same filters, from the DBC; what it
carries is tested on a real bus in tests/test_drive_on_bus.py."""
from __future__ import annotations

import random
import time

import can
import pytest

from host.canbus import wire
from host.drive.api import STATUS_TYPES, receive_filters
from host.drive.bridge import NATIVE, REQUEST_TYPES, Bridge, native_argv, native_possible
from host.drive.bridge import main as bridge_main


def _pair(name: str) -> tuple[can.BusABC, can.BusABC]:
    ch = f"{name}-{random.random()}"
    return (can.Bus(interface="virtual", channel=ch, receive_own_messages=False),
            can.Bus(interface="virtual", channel=ch, receive_own_messages=False))


def _send(bus: can.BusABC, msg, node=None) -> None:
    f = wire.encode(msg, node)
    bus.send(can.Message(arbitration_id=f.can_id, data=f.data, is_fd=f.is_fd, is_extended_id=False))


def _drain(bus: can.BusABC, wait_s: float = 0.5) -> list[int]:
    got, deadline = [], time.monotonic() + wait_s
    while time.monotonic() < deadline:
        m = bus.recv(timeout=0.05)
        if m is not None:
            got.append(m.arbitration_id)
    return got


def test_status_goes_up_requests_go_down_and_the_cycle_stays_on_the_robots_bus():
    robot_side, robot = _pair("robot")
    tool_side, tool = _pair("tool")
    b = Bridge(robot_side, tool_side)
    try:
        _send(robot, wire.Heartbeat(wire.DriverState.OPERATIONAL, 0, 0x1234, 7, 0, hb_uptime_s=3), 2)
        _send(robot, wire.Trace(enc_count=5, tau_cmd_nm=0.5, cycle_index_lo=7), 2)
        _send(robot, wire.Cycle(cycle_index=7, sp_valid=1, enc_valid=0), 1)     # the master's: not up
        up = _drain(tool)
        assert up == [wire.can_id(wire.Heartbeat, 2), wire.can_id(wire.Trace, 2)]
        _send(tool, wire.Nmt(wire.NmtCommand.START, 2))
        _send(tool, wire.ParamRequest(wire.ParamOp.READ, 2, 0, 9), 2)
        down = _drain(robot)
        assert down == [wire.can_id(wire.Nmt), wire.can_id(wire.ParamRequest, 2)]
        assert b.forwarded == {"up": 2, "down": 2} and b.lost == {"up": 0, "down": 0}
    finally:
        b.close()
        robot.shutdown()
        tool.shutdown()


def test_the_native_gateway_gets_the_dbcs_filters_the_python_one_sets():
    argv = native_argv("vcan0", "239.77.0.1:47000")
    assert argv[:7] == [str(NATIVE), "--iface", "vcan0", "--group", "239.77.0.1:47000", "--period-ms", "20"]
    pairs = list(zip(argv[7::2], argv[8::2]))
    ups = [v for k, v in pairs if k == "--up"]
    downs = [v for k, v in pairs if k == "--down"]
    assert ups == [f"{f['can_id']:#x}/{f['can_mask']:#x}" for f in receive_filters(STATUS_TYPES)]
    assert downs == [f"{f['can_id']:#x}/{f['can_mask']:#x}" for f in receive_filters(REQUEST_TYPES)]
    # every status id passes an up filter, the master's cyclic ids none
    def passes(cid: int, fs: list[str]) -> bool:
        return any((cid ^ int(v.split("/")[0], 16)) & int(v.split("/")[1], 16) == 0 for v in fs)
    assert all(passes(wire.can_id(t, n), ups) for t in STATUS_TYPES for n in (1, 6))
    assert not any(passes(wire.can_id(t, g), ups + downs) for t in (wire.Cycle,) for g in (1, 2))
    assert native_argv("vcan0", "239.77.0.1:47000", loop=True)[-1] == "--loop"


@pytest.mark.parametrize("robot,tool,why", [
    ("socketcan:vcan0", "udp_multicast:239.77.0.1:47000", None),
    ("virtual:x", "udp_multicast:239.77.0.1:47000", "joins socketcan"),
    ("socketcan:vcan0", "socketcan:vcan1", "joins socketcan"),
    ("socketcan:vcan0", "udp_multicast:ff15:7079:7468:6f6e:6465:6d6f:6d63:6173:43113", "IPv4 group"),
    ("socketcan:vcan0", "udp_multicast:239.77.0.1", "ADDR:PORT"),
])
def test_the_native_gateway_serves_socketcan_to_an_ipv4_group_only(robot, tool, why):
    got = native_possible(robot, tool)
    assert (got is None) if why is None else (why in got), got


def test_native_asked_where_it_cannot_serve_is_an_error_not_a_fallback():
    with pytest.raises(SystemExit, match="--engine native: the native gateway joins socketcan"):
        bridge_main(["--robot-side", "virtual:a", "--tool-side", "virtual:b", "--engine", "native"])
