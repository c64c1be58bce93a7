"""A drive's board (firmware/include/jfw_node.h jfw_board_t): with one, the node reads the encoder
of each cycle from its own board and puts the torque through it, as an MCU reads its
timer-encoder and drives its PWM; the control bus then carries no encoder. Every property of the
encoder stream carries over: the range check, the bridged period, the watchdog."""
from __future__ import annotations

import math

import pytest

from host.canbus import wire
from host.canbus.wire import DriverState, NmtCommand
from tests.node_harness import TS_US, Node

START = NmtCommand.START


class Board:
    """A board whose encoder holds a count per cycle (missing: none for that cycle)."""

    def __init__(self, counts: dict[int, int] | None = None) -> None:
        self.counts = dict(counts or {})
        self.reads: list[int] = []
        self.torques: list[tuple[int, int]] = []

    def encoder_read(self, k: int) -> int | None:
        self.reads.append(k)
        return self.counts.get(k)

    def torque_write(self, k: int, tau_q16: int) -> None:
        self.torques.append((k, tau_q16))


def only(sent, name):
    return [s.sig for s in sent if s.name == name]


def emcy_codes(sent) -> list[int]:
    return [s.sig["emcy_error_code"] for s in sent if s.name == "EMCY"]


def motion(k: int) -> tuple[int, int, int, int, int]:
    """(count, pos_q24, vel_q18, tau_q16, mode) of a smooth motion no limit trips on."""
    return (round(400 * math.sin(k / 40)), round(2**24 * 0.2 * math.sin(k / 30)), (k * 311) % 4000 - 2000,
            (k * 12345) % 900000 - 450000, k % 3)


def test_a_node_with_a_board_does_not_receive_encoder_frames():
    with_board, without = Node(board=Board()), Node()
    assert _rx_ids(without) - _rx_ids(with_board) == {wire.can_id(wire.Encoder, with_board.id)}
    assert _rx_ids(with_board) < _rx_ids(without)
    n = with_board.started()
    before = n.n.rx_rejects
    n.encoder(123, 0)
    assert n.n.rx_rejects == before + 1 and n.n.in_rx.enc_count == 0


def _rx_ids(n: Node) -> set[int]:
    ids = n.ffi.new("uint32_t[8]")
    count = n.lib.jfw_node_rx_ids(n.ffi.addressof(n.n, "cfg"), ids, 8)
    return set(int(i) for i in ids[0:count])


@pytest.mark.parametrize("grouped", [False, True], ids=["layout1", "layout2"])
def test_each_step_takes_the_boards_count_and_is_the_bus_fed_nodes_step(grouped):
    """The same cycles into a node fed over the bus and into one with a board holding the same
    counts: the torques are equal frame for frame, and the board gets each of them."""
    board = Board({k: motion(k)[0] for k in range(200)})
    a, b = Node(grouped=grouped).started(), Node(grouped=grouped, board=board).started()
    board.torques.clear()                             # the transitions' torque 0 of boot and START
    for k in range(200):
        count, pos, vel, tau, mode = motion(k)
        if grouped:
            ta = only(a.cycle_frame(k, count, pos, vel, tau, mode), "TORQUE_SLIM")
            # the CYCLE's encoder slot of the board's node holds junk: it must not be read
            tb = only(b.cycle_frame(k, -count * 7, pos, vel, tau, mode), "TORQUE_SLIM")
        else:
            ta = only(a.cycle(k, count, pos, vel, tau, mode), "TORQUE")
            tb = only(b.setpoint(pos, vel, tau, mode, k) + b.sync(k), "TORQUE")
        assert ta == tb, k
        assert board.torques[-1] == (k, ta[0]["tau_cmd_nm"])
    assert board.reads == list(range(200)) and len(board.torques) == 200


def test_a_cycle_without_a_count_is_bridged_and_the_encoder_watchdog_trips_at_its_timeout():
    board = Board({0: 100})
    n = Node(board=board).started()
    n.setpoint(0, 0, 5 << 16, 0, 0)
    assert only(n.sync(0), "TORQUE")[0]["tau_cmd_nm"] == 5 << 16
    wd = int(n.n.params.wd_encoder_timeout_periods) // 1_000_000
    codes = []
    for k in range(1, wd + 1):
        n.setpoint(0, 0, 5 << 16, 0, k)
        codes += emcy_codes(n.sync(k))
    assert codes == [311] and n.state == DriverState.FAULT
    assert n.n.deadline_misses == wd                # every cycle without a count was bridged
    assert board.torques[-1] == (wd, 0)             # safe torque off, through the board too


def test_a_count_beyond_the_angle_format_from_the_board_is_emcy_203_with_detail_0():
    board = Board({0: 10, 1: 2**31 - 1})
    n = Node(board=board).started()
    n.setpoint(0, 0, 0, 0, 0)
    n.sync(0)
    n.setpoint(0, 0, 0, 0, 1)
    sent = n.sync(1)
    assert [(s.sig["emcy_error_code"], s.sig["emcy_detail"]) for s in sent if s.name == "EMCY"] == [(203, 0)]
    assert n.state == DriverState.OPERATIONAL          # discarded and bridged, not a fault


def test_before_the_first_step_the_board_gets_torque_zero():
    board = Board()
    n = Node(board=board).started()
    board.torques.clear()
    n.setpoint(0, 0, 7 << 16, 0, 0)
    n.sync(0)                                         # no count yet: no step on nothing
    assert board.torques == [(0, 0)]


def _running(board: Board) -> Node:
    """A node stepping at 7 Nm on its board's counts (cycles 0-4)."""
    n = Node(board=board).started()
    for k in range(5):
        n.setpoint(0, 0, 7 << 16, 0, k)
        n.sync(k)
    assert board.torques[-1] == (4, 7 << 16)
    return n


def test_stop_puts_torque_zero_on_the_board_at_once():
    board = Board({k: 0 for k in range(10)})
    n = _running(board)
    n.nmt(NmtCommand.STOP)
    assert n.state == DriverState.PRE_OPERATIONAL and board.torques[-1] == (4, 0)


def test_a_sync_watchdog_fault_puts_torque_zero_on_the_board_without_a_step():
    """310 is found in jfw_node_process, with no SYNC to step on: the power stage must still stop."""
    board = Board({k: 0 for k in range(10)})
    n = _running(board)
    timeout_us = int(n.n.sync_timeout_us)
    sent = n.process(n.t + timeout_us + 1)
    assert emcy_codes(sent) == [310] and n.state == DriverState.FAULT
    assert board.torques[-1] == (4, 0)


def test_a_paced_period_without_a_new_count_is_bridged_and_trips_the_watchdog_in_time():
    board = Board({0: 50})
    n = Node(paced=True, board=board)
    n.boot(n.block(wd_encoder_timeout_periods=5, wd_setpoint_timeout_periods=50))
    n.nmt(START)
    n.setpoint(0, 0, 3 << 16, 0, 0)
    codes = []
    for t in range(1, 12):
        codes += emcy_codes(n.period(t * TS_US))
    assert codes == [311] and n.state == DriverState.FAULT
    assert board.torques[-1][1] == 0


def test_a_paced_node_reads_its_board_once_per_period():
    board = Board({k: 50 + k for k in range(10)})
    n = Node(paced=True, board=board)
    n.boot(n.block(wd_encoder_timeout_periods=50, wd_setpoint_timeout_periods=50))
    n.nmt(START)
    board.torques.clear()                             # the transitions' torque 0 of boot and START
    n.setpoint(0, 0, 3 << 16, 0, 0)
    tq = [only(n.period(t * TS_US), "TORQUE") for t in range(1, 6)]
    assert [t[0]["tau_cmd_nm"] for t in tq] == [3 << 16] * 5
    assert board.reads == [0, 1, 2, 3, 4] and [k for k, _ in board.torques] == [0, 1, 2, 3, 4]
    assert getattr(n.n, "in").enc_count == 54       # period 4's count was the last step's input


def test_init_refuses_a_board_without_both_of_its_functions():
    n = Node()
    ffi, lib = n.ffi, n.lib
    read = ffi.callback("bool(void *, uint32_t, int32_t *)", lambda ctx, k, c: False)
    half = ffi.new("jfw_board_t *", {"encoder_read": read})
    cfg = ffi.new("jfw_node_config_t *", {"node_id": 3, "board": half})
    assert lib.jfw_node_init(ffi.new("jfw_node_t *"), cfg) == lib.JFW_E_INPUT_RANGE
