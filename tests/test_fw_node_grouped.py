"""The node layer in layout 2 (jfw_node_config_t.grouped; firmware/dbc/README.md "Layout 2"): a
driver steps on its group's CYCLE with its slot's count and references, answers TORQUE_SLIM, takes
nothing from another slot or group, the watchdog streams keep their meaning (a clear valid bit is
that node's stream missing), and the step telemetry goes in TELEMETRY_STEP. Through cffi, as a port
drives it."""
from __future__ import annotations

import math

import pytest

from host.canbus import dbc, wire
from host.canbus.wire import DriverState

from tests.node_harness import TS_US, Node, frame_data, only

WD_INPUT = 10
SLOTS = wire.group_size()


def emcy_codes(sent) -> list[int]:
    return [e["emcy_error_code"] for e in only(sent, "EMCY")]


def other_slot(node: Node) -> int:
    _, slot = wire.group_slot(node.id)
    return 1 if slot != 1 else 2


def reference_core(node: Node):
    """The C core configured with the node's block, stepped by the test beside the node: (joint,
    inputs, outputs)."""
    ffi, lib = node.ffi, node.lib
    ref = ffi.new("jfw_joint_t *")
    lib.jfw_init(ref)
    assert lib.jfw_configure(ref, node.block(), ffi.NULL) == 0
    return ref, ffi.new("jfw_inputs_t *"), ffi.new("jfw_outputs_t *")


@pytest.fixture(params=[3, 5], ids=["node 3 (group 1, slot 3)", "node 5 (group 2, slot 2)"])
def node(request) -> Node:
    return Node(request.param, grouped=True).started()


def test_each_cycle_is_answered_with_the_slim_torque_jfw_step_computes_on_the_nodes_slot(node):
    lib = node.lib
    ref, inp, out = reference_core(node)
    _, slot = wire.group_slot(node.id)
    other = [s for s in range(1, SLOTS + 1) if s != slot]
    for k in range(200):
        count = round(400 * math.sin(k / 40))
        pos, vel18, tau, mode = round(2**24 * 0.2 * math.sin(k / 30)), (k * 311) % 4000 - 2000, (k * 12345) % 900000 - 450000, k % 3
        # the other slots carry other values: a node that read the wrong slot would differ
        sent = node.cycle_frame(k, count, pos, vel18, tau, mode,
                                sp_others={s: (-pos, -vel18, -tau, 1) for s in other},
                                enc_others={s: 1000 + s for s in other})
        (tq,) = only(sent, "TORQUE_SLIM")
        assert only(sent, "TORQUE") == []
        inp.enc_count, inp.pos_ref_q24, inp.vel_ref_q22, inp.tau_ff_q16, inp.mode = count, pos, vel18 * 16, tau, mode
        assert lib.jfw_step(ref, inp, out) == 0
        # no saturated flag in the 5-byte frame: |tau_cmd| = tau_max says it (firmware/dbc/README.md)
        assert tq["tau_cmd_nm"] == out.tau_cmd_q16 and tq["cycle_index_lo"] == k % 2
        assert tq["fault"] == 0 and "saturated" not in tq
    assert node.n.deadline_misses == 0 and node.n.rx_rejects == 0


def test_telemetry_step_carries_the_last_steps_observer_and_torsion_at_its_rate(node):
    lib = node.lib
    ref, inp, out = reference_core(node)
    q_obs = 16 - dbc.frac_bits("TELEMETRY_STEP", "tau_obs_nm")
    q_tor = 28 - dbc.frac_bits("TELEMETRY_STEP", "torsion_est_deg")
    seen = []
    for k in range(450):
        node.t = k * 1000
        count, tau = round(300 * math.sin(k / 25)), round(2**16 * 20 * math.sin(k / 17))
        sent = node.cycle_frame(k, count, 0, 0, tau, 1) + node.process(node.t)
        inp.enc_count, inp.pos_ref_q24, inp.vel_ref_q22, inp.tau_ff_q16, inp.mode = count, 0, 0, tau, 1
        assert lib.jfw_step(ref, inp, out) == 0
        assert only(sent, "TELEMETRY") == []
        for t in only(sent, "TELEMETRY_STEP"):
            seen.append(k)
            assert t["cycle_index_lo"] == k
            # rounded to nearest as the node does (TORQUE's rshift_round)
            assert t["tau_obs_nm"] == (out.tau_obs_q16 + (1 << (q_obs - 1))) >> q_obs
            assert t["torsion_est_deg"] == (out.torsion_q28 + (1 << (q_tor - 1))) >> q_tor
            assert t["omega_est_rad_s"] == out.omega_q22
    # 10 Hz of the node's clock: every 100 ms
    assert len(seen) == 4 and all(b - a == 100 for a, b in zip(seen, seen[1:]))
    assert any(t != 0 for t in [out.tau_obs_q16, out.torsion_q28])


def test_a_clear_enc_valid_bit_is_the_encoder_stream_missing_and_trips_311(node):
    node.cycle_frame(0)
    codes = []
    for k in range(1, WD_INPUT + 1):
        codes += [(k, c) for c in emcy_codes(node.cycle_frame(k, enc_valid=False, enc_others={other_slot(node): 5}))]
    assert codes == [(WD_INPUT, 311)] and node.state == DriverState.FAULT
    (tq,) = only(node.cycle_frame(WD_INPUT + 1), "TORQUE_SLIM")
    assert tq["fault"] == 1 and tq["tau_cmd_nm"] == 0


def test_a_clear_sp_valid_bit_is_the_setpoint_stream_missing_and_trips_312(node):
    node.cycle_frame(0)
    codes = []
    for k in range(1, WD_INPUT + 1):
        codes += [(k, c) for c in emcy_codes(node.cycle_frame(k, sp_valid=False))]
    assert codes == [(WD_INPUT, 312)] and node.error_code == 312


def test_a_missing_slot_is_a_bridged_period_on_the_last_inputs(node):
    node.cycle_frame(0, tau_q16=5 << 16)
    (tq,) = only(node.cycle_frame(1, tau_q16=7 << 16, sp_valid=False), "TORQUE_SLIM")
    assert tq["tau_cmd_nm"] == 5 << 16 and node.n.deadline_misses == 1


def test_a_cycle_out_of_sequence_is_not_stepped_on_and_sends_emcy_205(node):
    node.cycle_frame(0)
    sent = node.cycle_frame(5)
    assert only(sent, "TORQUE_SLIM") == [] and emcy_codes(sent) == [205]


def test_another_groups_frame_and_layout_1s_streams_are_rejects_not_inputs(node):
    node.cycle_frame(0)
    g, _ = wire.group_slot(node.id)
    before = node.n.rx_rejects
    other = 2 if g == 1 else 1
    node.rx("CYCLE", other, e2e_counter=0, cycle_index=1, enc_valid=7, sp_valid=7)
    assert node.encoder(0, 1) == [] and node.setpoint(0, 0, 0, 0, 1) == [] and node.sync(1) == []
    assert node.n.rx_rejects == before + 4 and node.n.deadline_misses == 0


def test_a_corrupted_cycle_is_not_stepped_on(node):
    node.cycle_frame(0)
    assert only(node.cycle_frame(1, corrupt=True), "TORQUE_SLIM") == []
    assert node.n.e2e_errors == 1


def test_an_out_of_range_slot_is_a_content_reject_with_one_emcy(node):
    node.cycle_frame(0)
    sent = node.cycle_frame(1, mode=max(wire.Mode) + 1) + node.cycle_frame(2, mode=max(wire.Mode) + 1)
    assert len(only(sent, "EMCY")) == 1 and node.n.rx_rejects == 2 and node.n.deadline_misses == 2


def test_the_rx_ids_are_the_layouts_frames_of_the_nodes_group():
    lib, ffi = Node().lib, Node().ffi
    ids = ffi.new("uint32_t[8]")
    def rx_ids(node_id, grouped):
        cfg = ffi.new("jfw_node_config_t *", {"node_id": node_id, "grouped": grouped})
        return sorted(ids[i] for i in range(lib.jfw_node_rx_ids(cfg, ids, 8)))
    assert rx_ids(5, 1) == sorted([0, wire.can_id(wire.Cycle, 2), wire.can_id(wire.ParamRequest, 5)])
    assert rx_ids(5, 0) == sorted([0, wire.can_id(wire.Sync), wire.can_id(wire.Encoder, 5),
                                   wire.can_id(wire.Setpoint, 5), wire.can_id(wire.ParamRequest, 5)])
    assert lib.jfw_node_rx_ids(ffi.NULL, ids, 8) == 0


def test_layout_2_takes_0_or_1_only():
    n = Node()
    cfg = n.ffi.new("jfw_node_config_t *", {"node_id": 1, "grouped": 2})
    assert n.lib.jfw_node_init(n.n, cfg) != 0


def test_paced_layout_2_takes_the_newest_slot_and_steps_on_its_own_clock():
    """Paced, the CYCLE is data, not the step's trigger: its slot becomes the newest inputs, and
    the step runs once per period of the node's clock on them (a period without a new CYCLE
    bridged on the newest), answered with TORQUE_SLIM."""
    n = Node(paced=True, grouped=True)
    ts = TS_US
    n.boot(n.block(wd_encoder_timeout_periods=50, wd_setpoint_timeout_periods=50))
    n.nmt(wire.NmtCommand.START)
    assert n.state == DriverState.OPERATIONAL
    assert only(n.cycle_frame(0, count=10, tau_q16=3 << 16), "TORQUE_SLIM") == []   # no step on the CYCLE
    taus = [only(n.period(ts), "TORQUE_SLIM")[0]["tau_cmd_nm"]]
    n.cycle_frame(1, count=12, tau_q16=5 << 16)
    taus += [only(n.period(2 * ts), "TORQUE_SLIM")[0]["tau_cmd_nm"]]
    taus += [only(n.period(3 * ts), "TORQUE_SLIM")[0]["tau_cmd_nm"]]     # no new CYCLE: the newest
    assert taus == [3 << 16, 5 << 16, 5 << 16]
    assert getattr(n.n, "in").enc_count == 12


def _cycle_with_reserved_bits(node: Node, k: int, count: int) -> list:
    """The group's CYCLE of period k with every reserved bit set (bits 22-23, between the valid
    masks and the cycle index, and the tail after the last slot), its CRC over them: only a check
    of the reserved bits could refuse it."""
    g, slot = wire.group_slot(node.id)
    cid, data = frame_data("CYCLE", g, e2e_counter=node.next_counter("sync"), cycle_index=k,
                           enc_valid=1 << (slot - 1), sp_valid=1 << (slot - 1), **{f"enc_count_{slot}": count})
    d = bytearray(data)
    d[2] |= 0xC0                                         # bits 22, 23
    used = max(s.start + s.length for s in dbc.message("CYCLE").signals)
    for bit in range(used, 8 * len(d)):
        d[bit // 8] |= 1 << (bit % 8)
    d[0] = wire.e2e_crc(cid, bytes(d))
    f = node.ffi.new("jfw_frame_t *", {"can_id": cid, "len": len(d), "fd": 1})
    node.ffi.memmove(f.data, bytes(d), len(d))
    node.lib.jfw_node_rx(node.n, f, node.t)
    return node.outbox()


def test_the_reserved_bits_of_cycle_are_ignored_as_the_contract_says(node):
    # decided (issue 23): CYCLE's reserved bits are for a later version of the master and are not
    # checked, unlike the E2E header's reserved nibble; a sender sends 0 (firmware/dbc/README.md)
    twin = Node(node.id, grouped=True).started()
    for k in range(20):
        a = node.cycle_frame(k, 100 + k)
        b = _cycle_with_reserved_bits(twin, k, 100 + k)
        assert only(a, "TORQUE_SLIM") == only(b, "TORQUE_SLIM") != []
    assert twin.n.rx_rejects == 0 and twin.state == DriverState.OPERATIONAL
