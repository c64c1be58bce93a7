"""The node layer (firmware/include/jfw_node.h) through cffi, as a port drives it: every NMT
transition, the parameter server, every EMCY path, the scheduling against the passed-in time,
the lockstep step against jfw_step, the one fault latch, the SYNC watchdog in time and the paced
period. Each test names the property, then checks it."""
from __future__ import annotations

import math

import pytest

from host.canbus import wire
from host.canbus.wire import DriverState, NmtCommand, ParamOp, ParamStatus

from tests.node_harness import NODE, P, TS_US, Node, names, only
from host.control import fw
from host.control.params import block_crc32
from host.drive.cli import saturating

HB_US = 100_000
START, STOP, PRE_OP = NmtCommand.START, NmtCommand.STOP, NmtCommand.ENTER_PRE_OPERATIONAL
RESET_NODE, RESET_FAULT = NmtCommand.RESET_NODE, NmtCommand.RESET_FAULT
IDX_L, IDX_TAU_MAX, IDX_POLICY = 4, 19, 27
SAFETY_FIRST, AVAILABILITY = 0, 1
WD_SYNC, WD_INPUT = 1000, 10                  # the default watchdog timeouts, periods (lockstep)
WD_PACED = 50                                  # a paced node's ENCODER/SETPOINT (JFW_NODE_PACED_WD_PERIODS)


@pytest.fixture
def node() -> Node:
    return Node()


def emcy(sent) -> list[tuple[int, int, int]]:
    return [(e["emcy_error_code"], e["emcy_state"], e["emcy_detail"]) for e in only(sent, "EMCY")]


def hb_states(sent) -> list[int]:
    return [h["hb_state"] for h in only(sent, "HEARTBEAT")]


# --- the state table is the DBC's ------------------------------------------------------------

def test_the_node_states_are_the_dbc_hb_state_table(node):
    lib = node.lib
    assert [lib.JFW_NODE_BOOT, lib.JFW_NODE_PRE_OPERATIONAL, lib.JFW_NODE_OPERATIONAL, lib.JFW_NODE_FAULT] == \
        [DriverState.BOOT, DriverState.PRE_OPERATIONAL, DriverState.OPERATIONAL, DriverState.FAULT]


def test_init_rejects_a_node_id_outside_1_to_127_and_a_paced_period_of_zero():
    n = Node()
    for cfg in ({"node_id": 0}, {"node_id": 128}, {"node_id": 1, "paced": 1, "period_us": 0}):
        c = n.ffi.new("jfw_node_config_t *", cfg)
        assert n.lib.jfw_node_init(n.n, c) == 204


# --- NMT ---------------------------------------------------------------------------------------

def test_init_sends_nothing_and_boot_reports_boot_then_pre_operational_with_telemetry(node):
    assert node.state == DriverState.BOOT and node.n.tx_count == 0
    sent = node.boot()
    assert names(sent) == ["HEARTBEAT", "HEARTBEAT", "TELEMETRY"]
    assert hb_states(sent) == [DriverState.BOOT, DriverState.PRE_OPERATIONAL]
    assert all(s.node == NODE for s in sent) and node.state == DriverState.PRE_OPERATIONAL


def test_start_with_a_good_block_goes_operational_and_configures_the_core(node):
    node.boot()
    sent = node.nmt(START)
    assert names(sent) == ["HEARTBEAT", "TELEMETRY"] and hb_states(sent) == [DriverState.OPERATIONAL]
    assert node.n.joint.status == 1 and node.n.joint.wd_armed_mask == 0b110   # READY; ENCODER, SETPOINT


def test_start_with_a_block_the_core_rejects_sends_emcy_with_code_and_field_and_stays(node):
    b = node.block()
    b.l_per_s = 32767_000_000                      # inside its range, but L Ts > 1
    node.boot(b)
    sent = node.nmt(START)
    assert emcy(sent) == [(103, DriverState.PRE_OPERATIONAL, IDX_L)]
    assert only(sent, "HEARTBEAT")[0]["hb_error_code"] == 103
    assert node.state == DriverState.PRE_OPERATIONAL and node.error_code == 103


def test_a_paced_start_with_a_period_other_than_ts_is_refused_naming_field_0():
    n = Node(paced=True, period_us=2 * TS_US)
    n.boot()
    assert emcy(n.nmt(START)) == [(103, DriverState.PRE_OPERATIONAL, 0)]
    assert n.state == DriverState.PRE_OPERATIONAL


@pytest.mark.parametrize("cmd", [STOP, PRE_OP])
def test_stop_and_enter_pre_operational_leave_operational_and_end_the_torque(node, cmd):
    node.started()
    assert "TORQUE" in names(node.cycle(0))
    sent = node.nmt(cmd)
    assert hb_states(sent) == [DriverState.PRE_OPERATIONAL]
    assert "TORQUE" not in names(node.cycle(1))


def test_nmt_for_another_node_is_ignored_and_broadcast_is_taken(node):
    node.boot()
    assert node.nmt(START, node=NODE + 1) == [] and node.state == DriverState.PRE_OPERATIONAL
    node.nmt(START, node=0)
    assert node.state == DriverState.OPERATIONAL


def test_start_outside_pre_operational_and_reset_fault_outside_fault_change_nothing(node):
    node.started()
    assert node.nmt(START) == [] and node.nmt(RESET_FAULT) == []
    assert node.state == DriverState.OPERATIONAL


def test_a_malformed_nmt_frame_and_an_unknown_command_are_counted_as_rejects(node):
    node.boot()
    node.rx("NMT", None, length=1, nmt_command=1, nmt_node=NODE)
    node.rx("NMT", None, length=2, nmt_command=1, nmt_node=NODE)     # NMT's 2 bytes before issue 23: not its 16
    node.rx("NMT", None, length=12, nmt_command=1, nmt_node=NODE)
    node.nmt(7)
    assert node.n.rx_rejects == 4 and node.state == DriverState.PRE_OPERATIONAL


def test_a_host_whose_sync_index_runs_one_ahead_gets_emcy_205_at_once_and_fault_320_at_the_fourth_sync(node):
    # documented (issue 23, firmware/dbc/README.md): a SYNC out of sequence is not stepped on and
    # its E2E verdict is not committed, so the receiver's counter reference stays while the host's
    # counter runs on; at the fourth such SYNC the counter is beyond max_delta of the reference:
    # 320, after the 205 that named the cause. No TORQUE answers those SYNCs.
    node.started()
    for k in range(3):
        node.cycle(k)
    seen = []
    for k in range(4, 8):                          # 3 expected: the host sends 4, 5, ...
        sent = node.cycle(k)
        seen.append((emcy(sent), len(only(sent, "TORQUE"))))
    assert [e for e, _ in seen] == [[(205, DriverState.OPERATIONAL, 4)], [], [], [(320, DriverState.FAULT, 128)]]
    assert [t for _, t in seen] == [0, 0, 0, 0] and node.error_code == 320


def test_the_bad_input_counters_are_the_runs_reset_by_start(node):
    node.boot()
    node.rx("NMT", None, length=1, nmt_command=1, nmt_node=NODE)     # rejected in PRE_OPERATIONAL
    node.n.e2e_errors = 7
    assert node.n.rx_rejects == 1
    (tm,) = only(node.nmt(START), "TELEMETRY")                      # the run's first TELEMETRY
    assert (tm["rx_reject_count"], tm["e2e_error_count"]) == (0, 0)
    node.rx("NMT", None, length=1, nmt_command=1, nmt_node=NODE)
    (tm,) = only(node.nmt(STOP), "TELEMETRY")
    assert tm["rx_reject_count"] == 1                               # counted in the run, kept after it


def test_a_bad_input_counter_stops_at_65535_and_the_tool_reads_it_as_a_floor(node):
    node.boot()
    node.n.rx_rejects = 65534
    for _ in range(3):
        node.rx("NMT", None, length=1, nmt_command=1, nmt_node=NODE)
    assert node.n.rx_rejects == 65535                                # saturated, never wrapped to 0
    assert (saturating(65535), saturating(65534), saturating(0)) == (">=65535", "65534", "0")


def test_reset_fault_returns_to_pre_operational_clearing_the_core_latch(node):
    node.started(node.block(e2e_policy=SAFETY_FIRST))
    node.cycle(0)
    node.encoder(0, 1, corrupt=True)
    node.encoder(0, 1, corrupt=True)               # two CRC errors in a row: 321
    assert node.state == DriverState.FAULT
    sent = node.nmt(RESET_FAULT)
    assert hb_states(sent) == [DriverState.PRE_OPERATIONAL] and only(sent, "HEARTBEAT")[0]["hb_error_code"] == 0
    assert node.n.joint.status != 3 and node.error_code == 0
    node.nmt(START)
    assert node.state == DriverState.OPERATIONAL


def test_reset_node_only_asks_the_port_and_a_good_scratch_block_is_committed(node):
    node.boot()
    node.param(ParamOp.WRITE, IDX_TAU_MAX, 300_000_000)
    assert node.nmt(RESET_NODE) == [] and node.lib.jfw_node_reset_requested(node.n)
    assert node.state == DriverState.PRE_OPERATIONAL
    sent = node.boot(node.block())                 # the port parsed its file into a scratch block
    assert hb_states(sent) == [DriverState.BOOT, DriverState.PRE_OPERATIONAL] and emcy(sent) == []
    assert not node.lib.jfw_node_reset_requested(node.n)
    assert node.n.params.tau_max_nm == round(P.tau_max_nm * 1e6)


def test_reset_node_with_a_bad_file_keeps_the_block_and_sends_emcy_105(node):
    node.boot()
    node.param(ParamOp.WRITE, IDX_TAU_MAX, 300_000_000)
    node.nmt(START)
    node.nmt(RESET_NODE)
    sent = node.boot(None, err=node.lib.JFW_E_PARAM_FILE, detail=12)   # e.g. line 12 did not parse
    assert node.lib.JFW_E_PARAM_FILE == 105
    assert emcy(sent) == [(105, DriverState.PRE_OPERATIONAL, 12)]
    assert node.state == DriverState.PRE_OPERATIONAL and node.n.params.tau_max_nm == 300_000_000
    assert only(sent, "HEARTBEAT")[-1]["hb_error_code"] == 105
    node.nmt(START)                                # the kept block still runs
    assert node.state == DriverState.OPERATIONAL and node.error_code == 0


def test_boot_without_a_block_is_refused(node):
    assert node.lib.jfw_node_boot(node.n, node.ffi.NULL, 0, 0, 0) == 201
    assert node.state == DriverState.BOOT and node.n.tx_count == 0


# --- the parameter server ----------------------------------------------------------------------

def response(sent) -> dict:
    (r,) = only(sent, "PARAM_RESPONSE")
    return r


def test_a_read_returns_the_value_held_with_op_index_and_sequence(node):
    node.boot()
    r = response(node.param(ParamOp.READ, IDX_TAU_MAX, seq=42))
    assert (r["param_status"], r["param_op"], r["param_index"], r["param_seq"], r["param_value_micro"]) == \
        (ParamStatus.OK, ParamOp.READ, IDX_TAU_MAX, 42, round(P.tau_max_nm * 1e6))


def test_a_write_in_pre_operational_is_held_and_echoed(node):
    node.boot()
    assert response(node.param(ParamOp.WRITE, IDX_TAU_MAX, 300_000_000))["param_value_micro"] == 300_000_000
    assert response(node.param(ParamOp.READ, IDX_TAU_MAX))["param_value_micro"] == 300_000_000


def test_an_unknown_index_is_answered_unknown_index_and_counted(node):
    node.boot()
    assert response(node.param(ParamOp.READ, 200))["param_status"] == ParamStatus.UNKNOWN_INDEX
    assert node.n.rx_rejects == 1


def test_a_value_outside_the_field_range_is_refused_without_emcy(node):
    node.boot()
    sent = node.param(ParamOp.WRITE, IDX_TAU_MAX, 10**15)
    assert response(sent)["param_status"] == ParamStatus.OUT_OF_RANGE and emcy(sent) == []
    assert node.n.params.tau_max_nm == round(P.tau_max_nm * 1e6)


def test_a_write_that_breaks_a_derived_constant_is_refused_with_emcy_naming_index_and_field(node):
    node.boot()
    sent = node.param(ParamOp.WRITE, IDX_L, 32767_000_000)
    assert response(sent)["param_status"] == ParamStatus.OUT_OF_RANGE
    assert emcy(sent) == [(103, DriverState.PRE_OPERATIONAL, IDX_L << 16 | IDX_L)]
    assert node.n.params.l_per_s == round(P.l_per_s * 1e6)


def test_an_observer_gain_beyond_one_per_period_is_refused_with_emcy_103_like_every_refused_derived_write(node):
    # L Ts > 1 (Ts = 1 ms): inside l_per_s's own range, but the observer's discrete update would
    # overshoot; refused as the other writes that break a derived format are: OUT_OF_RANGE, EMCY
    # with the code and detail index << 16 | field, the block held unchanged
    node.boot()
    held = node.params_crc()
    for value in (1_001_000_000, 32_767_000_000):
        sent = node.param(ParamOp.WRITE, IDX_L, value)
        assert response(sent)["param_status"] == ParamStatus.OUT_OF_RANGE
        assert emcy(sent) == [(103, DriverState.PRE_OPERATIONAL, IDX_L << 16 | IDX_L)]
        assert node.params_crc() == held
    assert response(node.param(ParamOp.WRITE, IDX_L, 999_000_000))["param_status"] == ParamStatus.OK


def test_a_write_outside_pre_operational_is_wrong_state(node):
    node.started()
    assert response(node.param(ParamOp.WRITE, IDX_TAU_MAX, 300_000_000))["param_status"] == ParamStatus.WRONG_STATE
    assert response(node.param(ParamOp.READ, IDX_TAU_MAX))["param_status"] == ParamStatus.OK   # reads are fine


def test_a_request_of_the_wrong_length_is_answered_bad_request_echoing_what_it_has(node):
    node.boot()
    r = response(node.param(ParamOp.READ, IDX_TAU_MAX, seq=9, length=8))
    assert (r["param_status"], r["param_op"], r["param_index"], r["param_seq"], r["param_value_micro"]) == \
        (ParamStatus.BAD_REQUEST, ParamOp.READ, IDX_TAU_MAX, 9, 0)
    r = response(node.param(ParamOp.WRITE, IDX_TAU_MAX, 5, seq=9, length=2))    # no seq byte
    assert (r["param_status"], r["param_op"], r["param_index"], r["param_seq"]) == \
        (ParamStatus.BAD_REQUEST, ParamOp.WRITE, IDX_TAU_MAX, 0)
    r = response(node.param(ParamOp.READ, IDX_TAU_MAX, length=0))
    assert (r["param_status"], r["param_op"], r["param_index"]) == (ParamStatus.BAD_REQUEST, 0, 0)
    assert node.n.rx_rejects == 3 and node.n.params.tau_max_nm == round(P.tau_max_nm * 1e6)


@pytest.mark.parametrize("op", [0, 5, 15])
def test_a_request_with_an_unknown_op_is_bad_request_with_op_0(node, op):
    node.boot()
    r = response(node.param(ParamOp.READ, IDX_TAU_MAX, 7, seq=33, unchecked={"param_op": op}))
    assert (r["param_status"], r["param_op"], r["param_index"], r["param_seq"], r["param_value_micro"]) == \
        (ParamStatus.BAD_REQUEST, 0, IDX_TAU_MAX, 33, 0)
    assert node.n.rx_rejects == 1


# --- the lockstep step ---------------------------------------------------------------------------

def test_each_sync_is_answered_with_the_torque_jfw_step_computes_on_the_same_inputs(node):
    ffi, lib = node.ffi, node.lib
    node.started()
    ref_joint = ffi.new("jfw_joint_t *")
    lib.jfw_init(ref_joint)
    assert lib.jfw_configure(ref_joint, node.block(), ffi.NULL) == 0
    inp, out = ffi.new("jfw_inputs_t *"), ffi.new("jfw_outputs_t *")
    for k in range(200):
        count = round(400 * math.sin(k / 40))                      # a smooth motion: no limit trips
        pos, vel18, tau = round(2**24 * 0.2 * math.sin(k / 30)), (k * 311) % 4000 - 2000, (k * 12345) % 900000 - 450000
        mode = k % 3
        sent = node.cycle(k, count, pos, vel18, tau, mode)
        (tq,) = only(sent, "TORQUE")
        inp.enc_count, inp.pos_ref_q24, inp.vel_ref_q22, inp.tau_ff_q16, inp.mode = count, pos, vel18 * 16, tau, mode
        assert lib.jfw_step(ref_joint, inp, out) == 0
        assert tq["tau_cmd_nm"] == out.tau_cmd_q16 and tq["cycle_index_lo"] == k
        assert tq["saturated"] == out.saturated
        assert abs(tq["tau_obs_nm"] * 8 - out.tau_obs_q16) <= 4           # Q16 -> Q13, rounded
        assert abs(tq["torsion_est_deg"] * 256 - out.torsion_q28) <= 128  # Q28 -> Q20, rounded


def test_a_sync_without_fresh_inputs_is_a_bridged_period_on_the_last_ones(node):
    node.started()
    node.cycle(0, tau_q16=5 << 16)
    (tq,) = only(node.sync(1), "TORQUE")
    assert tq["tau_cmd_nm"] == 5 << 16 and node.n.deadline_misses == 1


def test_before_any_input_after_start_a_sync_gets_torque_zero_without_a_step(node):
    node.started()
    (tq,) = only(node.sync(0), "TORQUE")
    assert tq["tau_cmd_nm"] == 0 and node.n.joint.status == 1     # READY: jfw_step never ran


# --- content checks and E2E ----------------------------------------------------------------------

def test_an_out_of_range_setpoint_is_discarded_with_one_emcy_per_run(node):
    node.started(node.block(vel_max_rad_s=1.0))
    node.cycle(0)
    two_rad_s = 2 << 18                                             # inside the DBC, beyond vel_max
    first = node.setpoint(0, two_rad_s, 0, 0, 1)                   # all for cycle 1, the next
    second = node.setpoint(0, two_rad_s, 0, 0, 1)
    sp_id = wire.can_id(wire.Setpoint, NODE)
    assert emcy(first) == [(204, DriverState.OPERATIONAL, sp_id)] and emcy(second) == []
    assert node.n.rx_rejects == 2 and node.state == DriverState.OPERATIONAL
    assert getattr(node.n, "in").vel_ref_q22 == 0                  # never used
    node.setpoint(0, 0, 0, 0, 1)                                    # a good one ends the run
    assert emcy(node.setpoint(0, two_rad_s, 0, 0, 1)) == [(204, DriverState.OPERATIONAL, sp_id)]


def test_an_encoder_count_beyond_the_angle_format_is_emcy_203(node):
    node.started()
    count_max = node.n.joint.cfg.count_max
    assert emcy(node.encoder(count_max + 1, 0)) == [(203, DriverState.OPERATIONAL, wire.can_id(wire.Encoder, NODE))]


def test_an_e2e_fault_latches_once_in_the_core_and_the_node_reports_that_latch(node):
    node.started(node.block(e2e_policy=SAFETY_FIRST))
    node.cycle(0)
    enc_id = wire.can_id(wire.Encoder, NODE)
    sent = node.encoder(0, 1, corrupt=True) + node.encoder(0, 1, corrupt=True)
    assert emcy(sent) == [(321, DriverState.FAULT, enc_id)]
    assert hb_states(sent) == [DriverState.FAULT] and only(sent, "HEARTBEAT")[0]["hb_error_code"] == 321
    # one latch: the core's status and last_error are what the node reports
    assert node.n.joint.status == 3 and node.n.joint.last_error == 321
    assert node.state == DriverState.FAULT and node.error_code == 321
    # further bad frames and steps neither re-latch nor replace the code; torque is 0
    more = node.encoder(0, 2, corrupt=True) + node.encoder(0, 2, corrupt=True) + node.sync(2)
    assert emcy(more) == [] and only(more, "TORQUE")[0]["tau_cmd_nm"] == 0
    assert node.error_code == 321 and node.n.joint.last_error == 321


def test_in_pre_operational_only_the_crc_is_checked(node):
    node.boot()
    node.encoder(0, 0, corrupt=True)
    node.encoder(0, 0, corrupt=True)
    node.encoder(0, 0, corrupt=True)
    assert node.n.e2e_errors == 3 and node.state == DriverState.PRE_OPERATIONAL and emcy(node.outbox()) == []


def test_a_cyclic_frame_of_the_wrong_length_or_an_id_above_0x7ff_is_a_reject(node):
    node.started()
    node.rx("ENCODER", NODE, length=7, enc_count=0, cycle_index_lo=0)
    f = node.ffi.new("jfw_frame_t *", {"can_id": 0x80000000 | wire.can_id(wire.Encoder, NODE), "len": 8})
    node.lib.jfw_node_rx(node.n, f, 0)
    node.lib.jfw_node_rx_reject(node.n)
    assert node.n.rx_rejects == 3 and node.n.e2e_errors == 0


# --- watchdogs ------------------------------------------------------------------------------------

def test_the_sync_watchdog_trips_at_its_timeout_in_time_not_before(node):
    node.t = 5_000_000
    node.started()
    timeout = WD_SYNC * TS_US                                       # wd_sync_timeout_periods x ts_s
    assert node.lib.jfw_node_next_deadline_us(node.n) == node.t + min(HB_US, timeout)
    assert emcy(node.process(5_000_000 + timeout - 1)) == []
    sent = node.process(5_000_000 + timeout)
    assert emcy(sent) == [(310, DriverState.FAULT, 0)] and node.n.joint.last_error == 310


def test_a_valid_sync_restarts_the_sync_watchdog(node):
    node.started()
    node.t = 9_000
    node.cycle(0)
    assert emcy(node.process(9_000 + WD_SYNC * TS_US - 1)) == []
    assert emcy(node.process(9_000 + WD_SYNC * TS_US)) != []


def test_the_encoder_watchdog_counts_syncs_without_a_fresh_encoder(node):
    node.started()
    node.cycle(0)
    codes = []
    for k in range(1, WD_INPUT + 1):
        node.setpoint(0, 0, 0, 0, k)
        codes += [c for c, _, _ in emcy(node.sync(k))]
    assert codes == [311] and node.state == DriverState.FAULT


def test_the_setpoint_watchdog_counts_syncs_without_a_fresh_setpoint(node):
    node.started()
    node.cycle(0)
    codes = []
    for k in range(1, WD_INPUT + 1):
        node.encoder(0, k)
        codes += [(k, c) for c, _, _ in emcy(node.sync(k))]
    assert codes == [(WD_INPUT, 312)] and node.error_code == 312


def test_a_counter_jump_beyond_max_delta_is_an_e2e_counter_fault_at_once_under_safety_first(node):
    node.started(node.block(e2e_policy=SAFETY_FIRST))
    node.cycle(0)
    node.counters["enc"] += 4                                       # three frames lost in a row
    sent = node.encoder(0, 1)
    assert emcy(sent) == [(320, DriverState.FAULT, wire.can_id(wire.Encoder, NODE))]
    assert node.n.joint.last_error == 320 and node.error_code == 320


def test_a_single_lost_frame_is_bridged_and_counted(node):
    node.started()
    node.cycle(0)
    node.counters["enc"] += 1
    assert emcy(node.cycle(1)) == [] and node.n.e2e_errors == 1 and node.state == DriverState.OPERATIONAL


def test_a_step_limit_fault_is_latched_by_the_core_and_reported_once(node):
    node.started()
    node.cycle(0, count=0)
    theta_max_counts = int(6.3 / (2 * 3.141592653589793) * P.counts_per_rev) + 2
    sent = node.cycle(1, count=theta_max_counts)                    # a jump: velocity first
    assert [c for c, _, _ in emcy(sent)] in ([331], [330])
    assert only(sent, "TORQUE")[0]["tau_cmd_nm"] == 0 and node.error_code == node.n.joint.last_error


# --- scheduling against the passed-in time -----------------------------------------------------

def test_heartbeat_every_100_ms_of_the_passed_in_time_and_not_before(node):
    node.boot()
    assert node.process(HB_US - 1) == []
    assert names(node.process(HB_US)) == ["HEARTBEAT"]             # no TELEMETRY in PRE_OPERATIONAL
    assert node.process(2 * HB_US - 1) == [] and names(node.process(2 * HB_US)) == ["HEARTBEAT"]


def test_telemetry_every_100_ms_in_operational_with_the_counters(node):
    node.started()                                                  # at t = 0: HEARTBEAT + TELEMETRY sent
    node.t = HB_US - TS_US                                          # SYNC keeps coming: no SYNC watchdog
    node.cycle(0)
    node.sync(1)                                                    # one bridged period
    sent = node.process(HB_US)
    assert sorted(names(sent)) == ["HEARTBEAT", "TELEMETRY"]
    (tm,) = only(sent, "TELEMETRY")
    assert tm["deadline_misses"] == 1 and tm["cycle_index_lo"] == 1 and tm["step_time_max_us"] == 0


def test_every_state_change_sends_heartbeat_and_telemetry_at_once_and_restarts_their_period(node):
    node.boot(node.block(wd_sync_timeout_periods=10))
    assert node.lib.jfw_node_next_deadline_us(node.n) == HB_US
    node.t = 1234
    sent = node.nmt(START)
    assert names(sent) == ["HEARTBEAT", "TELEMETRY"]
    assert (node.n.next_hb_us, node.n.next_telem_us) == (1234 + HB_US, 1234 + HB_US)
    # the earliest deadline of OPERATIONAL in lockstep is the SYNC watchdog's
    assert node.lib.jfw_node_next_deadline_us(node.n) == 1234 + 10 * TS_US


def test_step_time_comes_from_the_clock_hook_every_64th_lockstep_step():
    n = Node()
    ticks = {"ns": 0, "calls": 0}

    @n.ffi.callback("int64_t(void)")
    def clock_ns():
        ticks["calls"] += 1
        ticks["ns"] += 7_500                                        # each reading 7.5 us later
        return ticks["ns"]

    n.n.cfg.clock_ns = clock_ns
    n.started()
    for k in range(130):
        n.cycle(k)
    assert ticks["calls"] == 2 * 3                                  # steps 0, 64 and 128, two readings each
    n.lib.jfw_node_send_telemetry(n.n, n.t)
    (tm,) = only(n.outbox(), "TELEMETRY")
    assert tm["step_time_max_us"] == 7                              # (7.5 us in ns) // 1000
    n.lib.jfw_node_send_telemetry(n.n, n.t)
    assert only(n.outbox(), "TELEMETRY")[0]["step_time_max_us"] == 0   # the maximum since the last TELEMETRY


def test_a_full_outbox_drops_and_counts_instead_of_overwriting(node):
    node.boot()
    tx_max = dict(node.ffi.typeof("jfw_node_t").fields)["tx"].type.length   # JFW_NODE_TX_MAX
    node.n.tx_count = tx_max                                        # the port did not empty it
    node.lib.jfw_node_process(node.n, HB_US)
    assert node.n.tx_dropped == 1 and node.n.tx_count == tx_max
    node.n.tx_count = 0


# --- paced ----------------------------------------------------------------------------------------

def paced_block(n: Node):
    """The project's block as a paced host must give it: the paced watchdog defaults."""
    return n.block(wd_encoder_timeout_periods=WD_PACED, wd_setpoint_timeout_periods=WD_PACED)


def paced() -> Node:
    n = Node(paced=True)
    n.boot(paced_block(n))
    n.nmt(START)
    assert n.state == DriverState.OPERATIONAL
    return n


def test_paced_steps_once_per_period_from_the_first_complete_inputs_on():
    n = paced()
    assert "TORQUE" not in names(n.period(TS_US))                   # no inputs yet: no step, no torque
    n.encoder(0, 0)
    assert "TORQUE" not in names(n.period(2 * TS_US))
    n.setpoint(0, 0, 3 << 16, 0, 0)
    tq = [only(n.period(t * TS_US), "TORQUE") for t in range(3, 8)]
    assert [t[0]["tau_cmd_nm"] for t in tq] == [3 << 16] * 5
    assert [t[0]["cycle_index_lo"] for t in tq] == [0, 1, 2, 3, 4]


def test_paced_ignores_sync_and_counts_late_periods():
    n = paced()
    assert "TORQUE" not in names(n.sync(0))
    n.period(TS_US, late_us=TS_US // 2 + 1)
    n.period(2 * TS_US, late_us=TS_US // 2)                        # half a period: jitter, not a miss
    n.period(3 * TS_US)
    assert n.n.deadline_misses == 1


def test_paced_watchdog_ticks_per_period_of_the_own_clock():
    n = paced()
    n.encoder(0, 0)
    n.setpoint(0, 0, 0, 0, 0)
    codes = []
    for t in range(1, WD_PACED + 2):
        n.setpoint(0, 0, 0, 0, t)                                   # the encoder stream stops
        codes += [(t, c) for c, _, _ in emcy(n.period(t * TS_US))]
    assert codes == [(WD_PACED + 1, 311)]                           # fed in period 1, 50 missed: 2..51
    assert only(n.period((WD_PACED + 2) * TS_US), "TORQUE")[0]["tau_cmd_nm"] == 0   # FAULT: torque 0


def test_paced_has_no_sync_watchdog():
    n = paced()
    assert emcy(n.process(10**9)) == [] and n.state == DriverState.OPERATIONAL


# --- issue 9: HEARTBEAT and EMCY protected, the held block visible -------------------------------

def held_values(node) -> list[int]:
    return [getattr(node.n.params, node.ffi.string(node.lib.jfw_param_name(i)).decode()) for i in range(node.lib.JFW_N_PARAMS)]


def frames_of(node_sent, name):
    return [s for s in node_sent if s.name == name]


def test_heartbeat_and_emcy_are_can_fd_with_the_e2e_header_and_their_own_rolling_counters(node):
    sent = node.boot()                              # HEARTBEAT BOOT, HEARTBEAT PRE_OPERATIONAL
    hbs = frames_of(sent, "HEARTBEAT")
    assert all(h.fd for h in hbs) and [h.sig["e2e_counter"] for h in hbs] == [0, 1]
    b = node.block()
    b.l_per_s = 32767_000_000
    node.boot(b)                                    # counters go on: 2, 3
    e1 = frames_of(node.nmt(START), "EMCY")         # START refused: EMCY
    e2 = frames_of(node.param(ParamOp.WRITE, IDX_L, 32767_000_000), "EMCY")
    assert all(e.fd for e in e1 + e2) and [e.sig["e2e_counter"] for e in e1 + e2] == [0, 1]
    # outbox() decodes with unpack_raw(..., can_id): a wrong CRC would have raised
    for _ in range(20):
        node.process(node.t + HB_US)
        node.t += HB_US
    assert node.n.ctr_hb == (2 + 2 + 1 + 20) % 15  # boot 2, boot 2, refused START 1, 20 periodic


def test_every_heartbeat_carries_the_crc32_of_the_held_block(node):
    sent = node.boot()
    (boot_hb, pre_hb) = only(sent, "HEARTBEAT")
    assert pre_hb["hb_param_crc32"] == block_crc32(held_values(node)) == node.params_crc()
    assert boot_hb["hb_param_crc32"] == node.params_crc()
    assert only(node.process(HB_US), "HEARTBEAT")[0]["hb_param_crc32"] == node.params_crc()


def test_the_boot_heartbeat_carries_the_crc_of_the_block_booted_not_of_the_one_before(node):
    node.boot()
    before = node.params_crc()
    b = node.block()
    b.tau_max_nm = 300_000_000                     # a stored block other than the one held
    sent = node.boot(b)
    assert node.params_crc() != before
    assert [h["hb_param_crc32"] for h in only(sent, "HEARTBEAT")] == [node.params_crc()] * 2
    # a file that did not load: the block held is kept, and BOOT says so with its CRC
    held = node.params_crc()
    sent = node.boot(None, err=node.lib.JFW_E_PARAM_FILE, detail=3)
    assert [h["hb_param_crc32"] for h in only(sent, "HEARTBEAT")] == [held] * 2


def test_a_write_that_changes_the_block_sends_a_heartbeat_at_once_with_the_new_crc(node):
    node.boot()
    node.t = 500
    sent = node.param(ParamOp.WRITE, IDX_TAU_MAX, 300_000_000)
    assert names(sent) == ["PARAM_RESPONSE", "HEARTBEAT"]
    assert only(sent, "HEARTBEAT")[0]["hb_param_crc32"] == block_crc32(held_values(node))
    assert node.n.next_hb_us == 500 + HB_US
    assert names(node.param(ParamOp.WRITE, IDX_TAU_MAX, 300_000_000)) == ["PARAM_RESPONSE"]   # no change
    assert names(node.param(ParamOp.READ, IDX_TAU_MAX)) == ["PARAM_RESPONSE"]
    assert names(node.param(ParamOp.WRITE, IDX_TAU_MAX, 10**15)) == ["PARAM_RESPONSE"]        # refused


# --- issue 9: the parameter lifecycle ------------------------------------------------------------

def test_store_in_pre_operational_asks_the_port_and_its_answer_is_the_response(node):
    node.boot()
    assert node.param(ParamOp.STORE, 0, seq=77) == []           # nothing until the port stored
    assert node.lib.jfw_node_store_requested(node.n)
    r = response(node.store_done())
    assert (r["param_op"], r["param_status"], r["param_seq"], r["param_value_micro"]) == \
        (ParamOp.STORE, ParamStatus.OK, 77, node.params_crc())
    assert not node.lib.jfw_node_store_requested(node.n)
    assert node.lib.jfw_node_store_done(node.n, 0, 0, 0) == 204  # nothing pending: nothing sent
    assert node.n.tx_count == 0


def test_a_store_the_port_could_not_do_is_storage_error_with_emcy_106(node):
    node.boot()
    node.param(ParamOp.STORE, 0, seq=5)
    assert node.lib.JFW_E_PARAM_STORE == 106
    sent = node.store_done(err=106, detail=28)                  # e.g. ENOSPC
    assert response(sent)["param_status"] == ParamStatus.STORAGE_ERROR and response(sent)["param_seq"] == 5
    assert emcy(sent) == [(106, DriverState.PRE_OPERATIONAL, 28)]
    assert node.state == DriverState.PRE_OPERATIONAL


class MemoryStorage:
    """A port's parameter storage (jfw_node_storage_t) in memory: what the node stores, and what
    a failing medium answers."""

    def __init__(self, ffi, store_err=(0, 0), load_err=(0, 0)):
        self.ffi, self.store_err, self.load_err = ffi, store_err, load_err
        self.stored = None
        self.calls: list[str] = []

    def store(self, block):
        self.calls.append("store")
        if self.store_err[0] == 0:
            self.stored = self.ffi.new("jfw_params_t *", block[0])
        return self.store_err

    def load(self, block):
        self.calls.append("load")
        if self.load_err[0] == 0 and self.stored is not None:
            block[0] = self.stored[0]
        return self.load_err


def test_init_refuses_a_storage_without_both_halves():
    """A storage whose store or load is missing would leave its requests pending for ever: refused."""
    probe = Node()
    ffi, lib = probe.ffi, probe.lib
    for half in ("store", "load"):
        storage = fw.node_storage(ffi, lib, lambda ctx, b, d: 0, lambda ctx, b, d: 0)
        setattr(storage.struct, half, ffi.NULL)
        cfg = ffi.new("jfw_node_config_t *", {"node_id": NODE, "storage": storage.struct})
        assert lib.jfw_node_init(ffi.new("jfw_node_t *"), cfg) == 204, half


def test_a_store_through_the_ports_storage_is_answered_within_the_request():
    """cfg.storage: the STORE writes the held block through the port's store and the response
    comes with the request's own call; nothing is left pending."""
    probe = Node()
    storage = MemoryStorage(probe.ffi)
    node = Node(storage=storage)
    node.boot()
    node.param(ParamOp.WRITE, IDX_TAU_MAX, 300_000_000)
    r = response(node.param(ParamOp.STORE, 0, seq=41))
    assert (r["param_op"], r["param_status"], r["param_seq"], r["param_value_micro"]) == \
        (ParamOp.STORE, ParamStatus.OK, 41, node.params_crc())
    assert storage.calls == ["store"] and storage.stored.tau_max_nm == 300_000_000
    assert not node.lib.jfw_node_store_requested(node.n)


def test_a_store_the_ports_storage_refused_is_storage_error_with_its_detail():
    node = Node(storage=MemoryStorage(Node().ffi, store_err=(106, 28)))
    node.boot()
    sent = node.param(ParamOp.STORE, 0, seq=6)
    assert response(sent)["param_status"] == ParamStatus.STORAGE_ERROR and response(sent)["param_seq"] == 6
    assert emcy(sent) == [(106, DriverState.PRE_OPERATIONAL, 28)]


def test_reset_node_through_the_ports_storage_boots_the_stored_block_within_the_command():
    storage = MemoryStorage(Node().ffi)
    node = Node(storage=storage)
    node.boot()
    node.param(ParamOp.WRITE, IDX_TAU_MAX, 300_000_000)
    node.param(ParamOp.STORE, 0)
    node.param(ParamOp.WRITE, IDX_TAU_MAX, 200_000_000)      # held, not stored
    sent = node.nmt(RESET_NODE)
    assert hb_states(sent) == [DriverState.BOOT, DriverState.PRE_OPERATIONAL] and emcy(sent) == []
    assert storage.calls == ["store", "load"] and not node.lib.jfw_node_reset_requested(node.n)
    assert node.n.params.tau_max_nm == 300_000_000


def test_reset_node_whose_load_fails_keeps_the_block_and_sends_emcy_105_with_the_ports_detail():
    node = Node(storage=MemoryStorage(Node().ffi, load_err=(105, 12)))
    node.boot()
    node.param(ParamOp.WRITE, IDX_TAU_MAX, 300_000_000)
    sent = node.nmt(RESET_NODE)
    assert emcy(sent) == [(105, DriverState.PRE_OPERATIONAL, 12)]
    assert node.state == DriverState.PRE_OPERATIONAL and node.n.params.tau_max_nm == 300_000_000


@pytest.mark.parametrize("op", [ParamOp.STORE, ParamOp.RESTORE_DEFAULTS])
def test_store_and_restore_defaults_outside_pre_operational_are_wrong_state(node, op):
    node.started()
    r = response(node.param(op, 0, seq=3))
    assert (r["param_op"], r["param_status"], r["param_seq"]) == (op, ParamStatus.WRONG_STATE, 3)
    assert not node.lib.jfw_node_store_requested(node.n) and node.n.rx_rejects == 1
    assert node.n.params.kp_nm_per_rad == round(P.kp_nm_per_rad * 1e6)


def test_restore_defaults_makes_the_held_block_the_factory_block_and_start_is_refused(node):
    node.boot()
    sent = node.param(ParamOp.RESTORE_DEFAULTS, 0, seq=4)
    factory = node.ffi.new("jfw_params_t *")
    node.lib.jfw_params_defaults(factory)
    assert bytes(node.ffi.buffer(node.ffi.addressof(node.n, "params"))) == bytes(node.ffi.buffer(factory))
    r = response(sent)
    assert (r["param_op"], r["param_status"], r["param_value_micro"]) == \
        (ParamOp.RESTORE_DEFAULTS, ParamStatus.OK, node.lib.jfw_params_crc32(factory))
    assert only(sent, "HEARTBEAT")[0]["hb_param_crc32"] == node.lib.jfw_params_crc32(factory)
    assert node.n.params.wd_sync_timeout_periods == WD_SYNC * 1_000_000 and node.n.params.e2e_policy == 1_000_000
    assert emcy(node.nmt(START))[0][0] == 101                   # control parameters 0
    assert node.state == DriverState.PRE_OPERATIONAL


def test_a_block_written_entirely_over_can_starts_out_of_the_box():
    n = Node()
    factory = n.ffi.new("jfw_params_t *")
    n.lib.jfw_params_defaults(factory)
    n.boot(factory)                                             # what joint_fw boots without --params
    good = n.block()
    for i in range(21):                                         # the control parameters, in order
        v = getattr(good, n.ffi.string(n.lib.jfw_param_name(i)).decode())
        assert response(n.param(ParamOp.WRITE, i, v))["param_status"] == ParamStatus.OK, i
    n.nmt(START)
    assert n.state == DriverState.OPERATIONAL


def test_a_reboot_answers_no_pending_store(node):
    node.boot()
    node.param(ParamOp.STORE, 0)
    node.nmt(RESET_NODE)
    node.boot()
    assert not node.lib.jfw_node_store_requested(node.n)


# --- issue 9: frame checks -------------------------------------------------------------------

@pytest.mark.parametrize("name", ["SYNC", "ENCODER", "SETPOINT"])
def test_a_cyclic_frame_as_classic_can_is_rejected(node, name):
    node.started()
    node.rx(name, None if name == "SYNC" else NODE, fd=False, e2e_counter=0)
    assert node.n.rx_rejects == 1 and node.n.e2e_errors == 0 and node.n.rx[0].count[0] == 0


def test_a_param_request_and_an_nmt_as_classic_can_are_rejected(node):
    # NMT is CAN FD since issue 23 (16 bytes: the freshness and the MAC), as every frame a drive takes
    node.boot()
    assert node.param(ParamOp.READ, IDX_TAU_MAX, fd=False) == []
    assert node.rx("NMT", None, fd=False, length=8, nmt_command=1, nmt_node=NODE) == []
    assert node.n.rx_rejects == 2 and node.state == DriverState.PRE_OPERATIONAL


@pytest.mark.parametrize("policy", [SAFETY_FIRST, AVAILABILITY])
def test_the_reserved_nibble_of_byte_1_must_be_0_rejected_not_an_e2e_error(node, policy):
    node.started(node.block(e2e_policy=policy))
    node.cycle(0)
    for _ in range(5):
        node.rx("ENCODER", NODE, reserved=0x8, e2e_counter=1, enc_count=0, cycle_index_lo=1)
    assert node.n.rx_rejects == 5 and node.n.e2e_errors == 0 and node.state == DriverState.OPERATIONAL
    assert emcy(node.cycle(1)) == []                            # the stream goes on: counter 1 next


def junk(node, name: str, stream: str, **raw) -> list:
    """A CRC-valid frame of DBC message `name` that is no sender's: its E2E counter the one the
    genuine stream sends next (the lucky case a babbler hits, odds ~ 1/256 x 2/15 per junk
    frame), the genuine sender's counter not advanced."""
    c = node.counters.get(stream, 0)
    return node.rx(name, None if name == "SYNC" else node.id, e2e_counter=c, **raw)


def test_a_sync_out_of_sequence_is_not_stepped_on_with_one_emcy_205_per_run(node):
    node.started()                                              # AVAILABILITY (the default)
    node.cycle(0)
    node.cycle(1)
    node.encoder(0, 2)
    node.setpoint(0, 0, 0, 0, 2)
    first = junk(node, "SYNC", "sync", cycle_index=5)           # 2 expected
    assert emcy(first) == [(205, DriverState.OPERATIONAL, 5)] and "TORQUE" not in names(first)
    second = junk(node, "SYNC", "sync", cycle_index=6)
    assert emcy(second) == [] and "TORQUE" not in names(second)
    assert node.n.rx_rejects == 2 and node.n.k_last == 1
    assert node.lib.JFW_E_INPUT_SEQUENCE == 205
    assert only(node.sync(2), "TORQUE")[0]["cycle_index_lo"] == 2   # the sequence goes on
    assert only(node.cycle(3), "TORQUE")[0]["cycle_index_lo"] == 3
    assert emcy(junk(node, "SYNC", "sync", cycle_index=9)) == [(205, DriverState.OPERATIONAL, 9)]  # a new run


@pytest.mark.parametrize("policy", [SAFETY_FIRST, AVAILABILITY])
def test_a_crc_valid_in_window_junk_sync_with_a_wrong_cycle_index(node, policy):
    """AVAILABILITY: never committed to the E2E receiver, the stream runs on (the reviewer's
    derailment: the junk as reference, the next genuine SYNC 'repeated', every later one out of
    sequence, 310 a second later). SAFETY_FIRST: counted as a corrupted frame, so one is bridged
    and max_errors (2) of them in a row are fault 321."""
    node.started(node.block(e2e_policy=policy))
    for k in range(3):
        node.cycle(k)
    sent = junk(node, "SYNC", "sync", cycle_index=1234)
    assert emcy(sent) == [(205, DriverState.OPERATIONAL, 1234)]
    for k in range(3, 40):
        sent = node.cycle(k)
        assert emcy(sent) == [] and only(sent, "TORQUE")[0]["cycle_index_lo"] == k
    assert node.state == DriverState.OPERATIONAL and node.n.deadline_misses == 0
    sync_rx = node.n.rx[0]
    junk(node, "SYNC", "sync", cycle_index=77)
    sent = junk(node, "SYNC", "sync", cycle_index=78)
    if policy == SAFETY_FIRST:
        assert [c for c, _, _ in emcy(sent)] == [321] and node.state == DriverState.FAULT
    else:
        assert emcy(sent) == [] and node.state == DriverState.OPERATIONAL
        assert sync_rx.count[0] == 1 and sync_rx.count[4] == 0 and sync_rx.count[3] == 0  # no repeat, no jump
        assert only(node.cycle(40), "TORQUE")[0]["cycle_index_lo"] == 40


@pytest.mark.parametrize("policy", [SAFETY_FIRST, AVAILABILITY])
def test_a_crc_valid_in_window_junk_encoder_with_a_wrong_cycle_index_is_never_stepped_on(node, policy):
    """In-range count, E2E counter in the window, cycle_index_lo not this SYNC's: lockstep takes
    only the inputs of the SYNC's own cycle from the staging slot, so the junk is never the step's
    input (the period is bridged on the last fresh count). AVAILABILITY rejects it at once as
    outside the next cycle (rx_reject_count, receiver untouched)."""
    node.started(node.block(e2e_policy=policy))
    for k in range(5):
        node.cycle(k, count=100)
    assert getattr(node.n, "in").enc_count == 100
    rejects = node.n.rx_rejects
    junk(node, "ENCODER", "enc", enc_count=5000, cycle_index_lo=999)
    node.setpoint(0, 0, 0, 0, 5)
    sent = node.sync(5)
    assert getattr(node.n, "in").enc_count == 100                   # bridged, not the junk
    assert node.n.deadline_misses == 1 and "TORQUE" in names(sent)
    if policy == AVAILABILITY:
        assert node.n.rx_rejects == rejects + 1 and node.n.rx[1].count[1] == 4   # not committed
    sent = node.cycle(6, count=101)
    # SAFETY_FIRST committed the junk's counter: the genuine frame after it is 'repeated' (one
    # period bridged, one discarded frame: below max_errors)
    assert emcy(sent) == [] and getattr(node.n, "in").enc_count == (101 if policy == AVAILABILITY else 100)
    node.cycle(7, count=102)
    assert getattr(node.n, "in").enc_count == 102 and node.state == DriverState.OPERATIONAL


def test_the_residual_risk_junk_with_the_next_counter_and_the_next_cycle_index_is_taken(node):
    """What lockstep cannot tell apart (documented in jfw_node.h "Receive"): a CRC-valid junk
    ENCODER with the genuine's next E2E counter, the next cycle's cycle_index_lo and an in-range
    count, arriving before the genuine frame, is the cycle's input, and the genuine frame is
    'repeated'. Odds per random junk frame ~ 1/256 (CRC) x 2/15 (counter window) x 2/65536
    (cycle window), times the share of in-range counts."""
    node.started()
    for k in range(3):
        node.cycle(k, count=100)
    junk(node, "ENCODER", "enc", enc_count=90, cycle_index_lo=3)
    node.cycle(3, count=103)
    assert getattr(node.n, "in").enc_count == 90 and node.n.rx[1].count[3] == 1
    node.cycle(4, count=104)
    assert getattr(node.n, "in").enc_count == 104                   # one period, then the stream


def test_a_sync_the_e2e_counter_shows_lost_is_expected_the_next_follows_it(node):
    node.started()
    node.cycle(0)
    node.counters["sync"] += 1                                  # SYNC 1 lost on the bus
    node.encoder(0, 2)
    node.setpoint(0, 0, 0, 0, 2)
    sent = node.sync(2)
    assert emcy(sent) == [] and only(sent, "TORQUE")[0]["cycle_index_lo"] == 2


def test_the_first_sync_after_start_may_have_any_index_and_restart_forgets_the_old(node):
    node.started()
    assert "TORQUE" in names(node.cycle(1000))
    node.nmt(STOP)
    node.nmt(START)
    assert "TORQUE" in names(node.cycle(5)) and node.n.rx_rejects == 0


def test_a_stale_encoder_is_a_bridged_period_counted_in_deadline_misses(node):
    node.started()
    node.cycle(0, count=10)
    node.encoder(99, 0)                                         # cycle_index_lo of the last period
    node.setpoint(0, 0, 0, 0, 1)
    node.sync(1)
    assert node.n.deadline_misses == 1 and node.state == DriverState.OPERATIONAL


# --- issue 9: the flood policy on the node ------------------------------------------------------

@pytest.mark.parametrize("policy", [SAFETY_FIRST, AVAILABILITY])
def test_a_flood_of_crc_invalid_syncs_beside_a_valid_stream_faults_only_safety_first(node, policy):
    node.started(node.block(e2e_policy=policy))
    assert all(rx.policy == policy for rx in node.n.rx)          # set at START from the block
    codes = []
    for k in range(200):
        sent = node.cycle(k)
        for _ in range(3):                                      # cangen-style junk on SYNC's id
            sent += node.rx("SYNC", None, corrupt=True, e2e_counter=(k * 7) % 15, cycle_index=k * 13)
        codes += [c for c, _, _ in emcy(sent)]
    if policy == SAFETY_FIRST:
        assert codes == [321] and node.state == DriverState.FAULT
    else:
        assert codes == [] and node.state == DriverState.OPERATIONAL
        assert node.n.e2e_errors == 600 and node.n.k_last == 199


@pytest.mark.parametrize("policy", [SAFETY_FIRST, AVAILABILITY])
def test_a_genuine_two_frame_loss_faults_320_under_both_within_two_periods(node, policy):
    node.started(node.block(e2e_policy=policy))
    for k in range(5):
        node.cycle(k)
    codes = []
    for k in (5, 6):                                            # the ENCODERs of 5 and 6 lost on the bus
        node.next_counter("enc")
        codes += emcy(node.setpoint(0, 0, 0, 0, k) + node.sync(k))
    assert codes == []                                          # two bridged periods, no fault yet
    faulted_at = None
    for k in range(7, 10):
        sent = node.cycle(k)
        if emcy(sent) and faulted_at is None:
            faulted_at = k
            assert emcy(sent)[0][0] == 320
    # SAFETY_FIRST at the first ENCODER after the loss, AVAILABILITY at the second (the confirmation)
    assert faulted_at == (7 if policy == SAFETY_FIRST else 8)
    assert node.error_code == 320


# --- issue 9: paced lateness ------------------------------------------------------------------

def test_paced_lateness_goes_into_late_max_us_since_the_last_telemetry():
    n = paced()
    n.encoder(0, 0)
    n.setpoint(0, 0, 0, 0, 0)
    n.period(TS_US, late_us=120)
    n.period(2 * TS_US, late_us=3_500)                          # 3.5 periods late: one step, no burst
    sent = n.period(3 * TS_US, late_us=-4)
    assert len(only(sent, "TORQUE")) == 1
    n.lib.jfw_node_send_telemetry(n.n, n.t)
    (tm,) = only(n.outbox(), "TELEMETRY")
    assert tm["late_max_us"] == 3_500 and tm["deadline_misses"] == 1 and n.state == DriverState.OPERATIONAL
    n.period(4 * TS_US, late_us=10**9)                          # saturates, no fault on lateness alone
    n.lib.jfw_node_send_telemetry(n.n, n.t)
    assert only(n.outbox(), "TELEMETRY")[0]["late_max_us"] == 65535 and n.state == DriverState.OPERATIONAL
    n.lib.jfw_node_send_telemetry(n.n, n.t)
    assert only(n.outbox(), "TELEMETRY")[0]["late_max_us"] == 0


def test_lockstep_reports_late_max_us_0(node):
    node.started()
    node.cycle(0)
    node.lib.jfw_node_send_telemetry(node.n, node.t)
    assert only(node.outbox(), "TELEMETRY")[0]["late_max_us"] == 0


def test_the_receivers_take_the_policy_written_before_start_and_keep_safety_first_before(node):
    node.boot()
    assert all(rx.policy == SAFETY_FIRST for rx in node.n.rx)      # nothing supervised before START
    assert response(node.param(ParamOp.WRITE, IDX_POLICY, 0))["param_status"] == ParamStatus.OK
    assert response(node.param(ParamOp.WRITE, IDX_POLICY, 2_000_000))["param_status"] == ParamStatus.OUT_OF_RANGE
    assert response(node.param(ParamOp.WRITE, IDX_POLICY, 500_000))["param_status"] == ParamStatus.OUT_OF_RANGE
    node.nmt(START)
    assert all(rx.policy == SAFETY_FIRST for rx in node.n.rx)
    node.nmt(STOP)
    node.param(ParamOp.WRITE, IDX_POLICY, 1_000_000)
    node.nmt(START)
    assert all(rx.policy == AVAILABILITY for rx in node.n.rx)


def test_store_done_with_a_null_node_is_refused(node):
    assert node.lib.jfw_node_store_done(node.ffi.NULL, 0, 0, 0) == 201
    assert not node.lib.jfw_node_store_requested(node.ffi.NULL)


# --- issue 9 review: per-mode watchdog defaults --------------------------------------------------

def wd_inputs(n: Node) -> tuple[int, int]:
    p = n.n.params
    return p.wd_encoder_timeout_periods // 10**6, p.wd_setpoint_timeout_periods // 10**6


def factory_of(n: Node):
    f = n.ffi.new("jfw_params_t *")
    n.lib.jfw_node_params_defaults(n.ffi.addressof(n.n, "cfg"), f)
    return f


def test_the_factory_block_is_per_mode_lockstep_10_paced_50():
    lock, pace = Node(), Node(paced=True)
    assert (WD_INPUT, WD_PACED) == (10, lock.lib.JFW_NODE_PACED_WD_PERIODS)
    assert wd_inputs(lock) == (10, 10) and wd_inputs(pace) == (50, 50)          # jfw_node_init
    for n in (lock, pace):
        assert n.n.params.wd_sync_timeout_periods == WD_SYNC * 10**6
        assert bytes(n.ffi.buffer(factory_of(n))) == bytes(n.ffi.buffer(n.ffi.addressof(n.n, "params")))
        assert n.n.params.kp_nm_per_rad == 0                                  # control parameters 0


@pytest.mark.parametrize("paced", [False, True])
def test_restore_defaults_is_the_factory_block_of_the_mode(paced):
    n = Node(paced=paced)
    n.boot(paced_block(n) if paced else None)
    sent = n.param(ParamOp.RESTORE_DEFAULTS, 0, seq=4)
    assert wd_inputs(n) == ((50, 50) if paced else (10, 10))
    assert response(sent)["param_value_micro"] == n.lib.jfw_params_crc32(factory_of(n)) == n.params_crc()


def test_params_defaults_with_null_does_nothing():
    n = Node()
    n.lib.jfw_node_params_defaults(n.ffi.NULL, n.ffi.addressof(n.n, "params"))
    n.lib.jfw_node_params_defaults(n.ffi.addressof(n.n, "cfg"), n.ffi.NULL)
    assert wd_inputs(n) == (10, 10)


def test_lockstep_an_e2e_invisible_loss_of_14_encoders_trips_the_watchdog_with_the_default_10():
    """14 ENCODERs lost (counter delta 0 then 1: REPEATED, then OK) is no E2E fault under either
    policy; with the lockstep default the 10th SYNC without a fresh ENCODER is 311."""
    n = Node().started()
    n.cycle(0)
    codes = []
    for k in range(1, 15):                                          # the ENCODERs of 1..14 lost
        n.counters["enc"] = (n.counters["enc"] + 1) % 15
        n.setpoint(0, 0, 0, 0, k)
        codes += [(k, c) for c, _, _ in emcy(n.sync(k))]
    assert codes[0] == (WD_INPUT, 311) and n.n.rx[1].count[4] == 0         # no E2E fault before


# --- issue 9 review: the real-time verdict counts the run ----------------------------------------

def test_deadline_misses_and_late_max_are_reset_at_start_lockstep(node):
    node.started()
    node.cycle(0)
    node.setpoint(0, 0, 0, 0, 1)
    node.sync(1)                                                    # no ENCODER: bridged
    assert node.n.deadline_misses == 1
    node.nmt(STOP)
    sent = node.nmt(START)
    assert node.n.deadline_misses == 0 and only(sent, "TELEMETRY")[0]["deadline_misses"] == 0


def test_deadline_misses_and_late_max_are_reset_at_start_paced():
    n = Node(paced=True)
    n.boot(paced_block(n))
    n.n.deadline_misses, n.n.late_max_us = 7, 900                   # what PRE_OPERATIONAL left
    sent = n.nmt(START)
    tm = only(sent, "TELEMETRY")[0]
    assert (tm["deadline_misses"], tm["late_max_us"]) == (0, 0)
    n.encoder(0, 0)
    n.setpoint(0, 0, 0, 0, 0)
    n.period(TS_US, late_us=TS_US)                                  # a full period late: a miss
    assert (n.n.deadline_misses, n.n.late_max_us) == (1, TS_US)


# --- issue 9 review: one STORE in flight, the cached CRC ----------------------------------------

def test_a_second_store_while_one_is_pending_is_bad_request_and_the_first_keeps_its_seq(node):
    node.boot()
    assert node.param(ParamOp.STORE, 0, seq=10) == []
    r = response(node.param(ParamOp.STORE, 0, seq=11))
    assert (r["param_op"], r["param_status"], r["param_seq"]) == (ParamOp.STORE, ParamStatus.BAD_REQUEST, 11)
    assert node.n.rx_rejects == 1 and node.lib.jfw_node_store_requested(node.n)
    r = response(node.store_done())
    assert (r["param_status"], r["param_seq"]) == (ParamStatus.OK, 10)


def test_the_cached_block_crc_follows_every_change(node):
    node.boot()
    assert node.n.params_crc == node.params_crc()
    node.param(ParamOp.WRITE, IDX_TAU_MAX, 123 * 10**6)
    assert node.n.params_crc == node.params_crc()
    node.param(ParamOp.RESTORE_DEFAULTS, 0)
    assert node.n.params_crc == node.params_crc()
    sent = node.process(HB_US)
    assert only(sent, "HEARTBEAT")[0]["hb_param_crc32"] == node.params_crc()
