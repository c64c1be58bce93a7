"""TRACE on request (parameter trace_period_periods, issue 20): a drive streams the count it read,
the torque it commanded and the step's torsion estimate and observer torque, step by step, on the control bus, so that an experiment records a joint
from what a robot's bus carries instead of from the plant's harness. Off by default; taken at START;
never in FAULT; the same frames whether the encoder is on the board or on the bus."""
from __future__ import annotations

import pytest

from host.canbus import wire
from host.canbus.wire import DriverState, NmtCommand, ParamOp
from host.control.params import PARAM_TABLE
from tests.node_harness import Node, only
from tests.test_fw_node_board import Board, motion

TRACE_INDEX = next(i for i, p in enumerate(PARAM_TABLE) if p.name == "trace_period_periods")


def _run(node: Node, grouped: bool, board: Board | None, cycles: range):
    """The cycles into `node`; per step (k, its TRACE signals or None, its torque command)."""
    out = []
    for k in cycles:
        count, pos, vel, tau, mode = motion(k)
        if grouped:
            sent = node.cycle_frame(k, count, pos, vel, tau, mode)
            torque = only(sent, "TORQUE_SLIM")
        elif board is not None:
            sent = node.setpoint(pos, vel, tau, mode, k) + node.sync(k)
            torque = only(sent, "TORQUE")
        else:
            sent = node.cycle(k, count, pos, vel, tau, mode)
            torque = only(sent, "TORQUE")
        traces = only(sent, "TRACE")
        assert len(traces) <= 1 and len(torque) == 1, (k, sent)
        out.append((k, traces[0] if traces else None, torque[0]["tau_cmd_nm"]))
    return out


def test_a_drive_sends_no_trace_unless_asked():
    assert PARAM_TABLE[TRACE_INDEX].default_micro == 0
    n = Node().started()
    assert all(t is None for _, t, _ in _run(n, False, None, range(50)))


@pytest.mark.parametrize("grouped,with_board", [(False, False), (False, True), (True, True)],
                         ids=["layout1_encoder_on_bus", "layout1_board", "layout2_board"])
def test_every_step_is_traced_with_the_count_it_read_and_the_torque_it_commanded(grouped, with_board):
    board = Board({k: motion(k)[0] for k in range(300)}) if with_board else None
    n = Node(grouped=grouped, board=board)
    n.started(n.block(trace_period_periods=1))
    steps = _run(n, grouped, board, range(300))
    for k, trace, tau_cmd in steps:
        assert trace is not None, k
        assert trace["cycle_index_lo"] == k & 0xFFFF
        assert trace["enc_count"] == motion(k)[0]
        assert trace["tau_cmd_nm"] == tau_cmd          # the same Q16 the power stage got
    if board is not None:
        assert [t for _, t in board.torques[-300:]] == [s[2] for s in steps]


def test_the_trace_carries_the_steps_torsion_observer_torque_and_reference():
    """The link angle theta - Delta~ of one step and its error need all of that step: TRACE's
    torsion and observer torque are TORQUE's of the same step (layout 1, where TORQUE carries
    them), bit for bit, and its reference is the SETPOINT's the step ran on."""
    n = Node()
    n.started(n.block(trace_period_periods=1))
    moved = 0
    for k in range(300):
        count, pos, vel, tau, mode = motion(k)
        sent = n.cycle(k, count, pos, vel, tau, mode)
        trace, torque = only(sent, "TRACE")[0], only(sent, "TORQUE")[0]
        assert trace["torsion_est_deg"] == torque["torsion_est_deg"], k
        assert trace["tau_obs_nm"] == torque["tau_obs_nm"], k
        assert trace["pos_ref_rad"] == round(pos * 2**24) / 2**24, k    # the step's reference, Q24
        moved += trace["torsion_est_deg"] != 0.0
    assert moved > 100                                 # the estimate moved: not zeros compared


def test_a_trace_period_of_n_sends_every_nth_step():
    n = Node()
    n.started(n.block(trace_period_periods=4))
    traced = [k for k, t, _ in _run(n, False, None, range(40)) if t is not None]
    assert traced == list(range(0, 40, 4))


def test_the_trace_is_asked_for_over_the_bus_and_holds_from_the_next_start():
    n = Node()
    n.boot()
    resp = only(n.param(ParamOp.WRITE, TRACE_INDEX, 2_000_000), "PARAM_RESPONSE")
    assert resp[0]["param_status"] == 0 and resp[0]["param_value_micro"] == 2_000_000
    n.nmt(NmtCommand.START)
    assert [k for k, t, _ in _run(n, False, None, range(10)) if t is not None] == [0, 2, 4, 6, 8]


def test_a_trace_period_out_of_range_is_refused_and_the_held_value_stays():
    n = Node()
    n.boot()
    for bad in (-1_000_000, 10_001_000_000):
        resp = only(n.param(ParamOp.WRITE, TRACE_INDEX, bad), "PARAM_RESPONSE")
        assert resp[0]["param_status"] == int(wire.ParamStatus.OUT_OF_RANGE)
    assert int(n.n.params.trace_period_periods) == 0


def test_a_faulted_drive_sends_no_trace():
    n = Node()
    n.started(n.block(trace_period_periods=1))
    assert _run(n, False, None, range(3))[-1][1] is not None
    n.setpoint(0, 0, 0, 0, 3)
    wd = int(n.n.params.wd_encoder_timeout_periods) // 1_000_000
    for k in range(3, 3 + wd + 5):                     # no ENCODER: the watchdog faults the drive
        sent = n.setpoint(0, 0, 0, 0, k) + n.sync(k)
        if n.state == DriverState.FAULT:
            assert not only(sent, "TRACE"), k
    assert n.state == DriverState.FAULT
