"""The node layer in layout 2 (jfw_node_config_t.grouped; firmware/dbc/README.md "Layout 2"): a
driver steps on its group's SYNC_ENC with its slot's count and its slot of the group's SETPOINTS,
takes nothing from another slot or group, and the watchdog streams keep their meaning (a clear
valid bit is that node's stream missing). Through cffi, as a port drives it."""
from __future__ import annotations

import math

import pytest

from host.canbus import wire
from host.canbus.wire import DriverState

from tests.node_harness import Node, only

WD_INPUT = 10


def emcy_codes(sent) -> list[int]:
    return [e["emcy_error_code"] for e in only(sent, "EMCY")]


@pytest.fixture(params=[3, 6], ids=["node 3 (group 1, slot 3)", "node 6 (group 2, slot 2)"])
def node(request) -> Node:
    return Node(request.param, grouped=True).started()


def test_each_sync_enc_is_answered_with_the_torque_jfw_step_computes_on_the_nodes_slot(node):
    ffi, lib = node.ffi, node.lib
    ref = ffi.new("jfw_joint_t *")
    lib.jfw_init(ref)
    assert lib.jfw_configure(ref, node.block(), ffi.NULL) == 0
    inp, out = ffi.new("jfw_inputs_t *"), ffi.new("jfw_outputs_t *")
    _, slot = wire.group_slot(node.id)
    other = [s for s in range(1, 5) if s != slot]
    for k in range(200):
        count = round(400 * math.sin(k / 40))
        pos, vel18, tau, mode = round(2**24 * 0.2 * math.sin(k / 30)), (k * 311) % 4000 - 2000, (k * 12345) % 900000 - 450000, k % 3
        # the other slots carry other values: a node that read the wrong slot would differ
        sent = node.cycle_grouped(k, count, pos, vel18, tau, mode,
                                  sp_others={s: (-pos, -vel18, -tau, 1) for s in other},
                                  enc_others={s: 1000 + s for s in other})
        (tq,) = only(sent, "TORQUE")
        inp.enc_count, inp.pos_ref_q24, inp.vel_ref_q22, inp.tau_ff_q16, inp.mode = count, pos, vel18 * 16, tau, mode
        assert lib.jfw_step(ref, inp, out) == 0
        assert tq["tau_cmd_nm"] == out.tau_cmd_q16 and tq["cycle_index_lo"] == k
    assert node.n.deadline_misses == 0 and node.n.rx_rejects == 0


def test_a_clear_enc_valid_bit_is_the_encoder_stream_missing_and_trips_311(node):
    node.cycle_grouped(0)
    codes = []
    for k in range(1, WD_INPUT + 1):
        node.setpoints(0, 0, 0, 0, k)
        codes += [(k, c) for c in emcy_codes(node.sync_enc(k, valid=False, others={1 if node.id % 4 != 1 else 2: 5}))]
    assert codes == [(WD_INPUT, 311)] and node.state == DriverState.FAULT


@pytest.mark.parametrize("how", ["slot bit clear", "no SETPOINTS frame"])
def test_a_missing_setpoint_slot_is_the_setpoint_stream_missing_and_trips_312(node, how):
    node.cycle_grouped(0)
    codes = []
    for k in range(1, WD_INPUT + 1):
        if how == "slot bit clear":
            node.setpoints(0, 0, 0, 0, k, valid=False)
        codes += [(k, c) for c in emcy_codes(node.sync_enc(k))]
    assert codes == [(WD_INPUT, 312)] and node.error_code == 312


def test_a_stale_setpoints_frame_is_a_bridged_period_on_the_last_inputs(node):
    node.cycle_grouped(0, tau_q16=5 << 16)
    node.setpoints(0, 0, 7 << 16, 0, 0)          # cycle 0 again: not cycle 1's
    (tq,) = only(node.sync_enc(1), "TORQUE")
    assert tq["tau_cmd_nm"] == 5 << 16 and node.n.deadline_misses == 1


def test_a_sync_enc_out_of_sequence_is_not_stepped_on_and_sends_emcy_205(node):
    node.cycle_grouped(0)
    node.setpoints(0, 0, 0, 0, 5)
    sent = node.sync_enc(5)
    assert only(sent, "TORQUE") == [] and emcy_codes(sent) == [205]


def test_another_groups_frames_and_layout_1s_streams_are_rejects_not_inputs(node):
    node.cycle_grouped(0)
    g, _ = wire.group_slot(node.id)
    before = node.n.rx_rejects
    other = 2 if g == 1 else 1
    node.rx("SYNC_ENC", other, e2e_counter=0, cycle_index=1, enc_valid=15)
    node.rx("SETPOINTS", other, e2e_counter=0, cycle_index_lo=1, sp_valid=15)
    assert node.encoder(0, 1) == [] and node.setpoint(0, 0, 0, 0, 1) == [] and node.sync(1) == []
    assert node.n.rx_rejects == before + 5 and node.n.deadline_misses == 0


def test_a_corrupted_sync_enc_is_not_stepped_on(node):
    node.cycle_grouped(0)
    node.setpoints(0, 0, 0, 0, 1)
    assert only(node.sync_enc(1, corrupt=True), "TORQUE") == []
    assert node.n.e2e_errors == 1


def test_the_rx_ids_are_the_layouts_frames_of_the_nodes_group():
    lib, ffi = Node().lib, Node().ffi
    ids = ffi.new("uint32_t[8]")
    def rx_ids(node_id, grouped):
        cfg = ffi.new("jfw_node_config_t *", {"node_id": node_id, "grouped": grouped})
        return sorted(ids[i] for i in range(lib.jfw_node_rx_ids(cfg, ids, 8)))
    assert rx_ids(6, 1) == sorted([0, wire.can_id(wire.SyncEnc, 2), wire.can_id(wire.Setpoints, 2),
                                   wire.can_id(wire.ParamRequest, 6)])
    assert rx_ids(6, 0) == sorted([0, wire.can_id(wire.Sync), wire.can_id(wire.Encoder, 6),
                                   wire.can_id(wire.Setpoint, 6), wire.can_id(wire.ParamRequest, 6)])
    assert lib.jfw_node_rx_ids(ffi.NULL, ids, 8) == 0


def test_layout_2_is_lockstep_only():
    n = Node()
    cfg = n.ffi.new("jfw_node_config_t *", {"node_id": 1, "paced": 1, "period_us": 1000, "grouped": 1})
    assert n.lib.jfw_node_init(n.n, cfg) != 0
    cfg = n.ffi.new("jfw_node_config_t *", {"node_id": 1, "grouped": 2})
    assert n.lib.jfw_node_init(n.n, cfg) != 0
