"""host.drive.bridge, the gateway a tool on another machine reaches a robot's bus through (the
dashboard on the host, the drives inside UML): the drives' status frames go to the tool's side, a
tool's NMT and PARAM_REQUEST to the robot's, and the cyclic stream stays where it is."""
from __future__ import annotations

import random
import time

import can

from host.canbus import wire
from host.drive.bridge import Bridge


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
