"""The authenticated bus (issue 23; jfw_node.h "Authentication", firmware/dbc/README.md
"Authentication"), played as an attacker would, against the C node layer through cffi with the host's
side (host/canbus/auth.py) as the genuine master: every authenticated message forged (no key),
replayed, reordered and with a broken or cut MAC is refused and counted, and the robot does what it
would have done without the attack, step for step."""
from __future__ import annotations

import math

import pytest

from host.canbus import wire
from host.canbus.auth import HostAuth, Keyring
from host.canbus.errors import AuthError
from host.canbus.wire import DriverState, NmtCommand, ParamOp
from host.control.fw import load_library

from tests.node_harness import Node, Sent, frame_data, only

NODE = 4                     # group 2, slot 1
KEYS = Keyring(bytes(range(16)), {NODE: bytes(range(16, 32)), 5: bytes(range(32, 48))})
E_AUTH = 206
IDX_KP = 2                   # kp_nm_per_rad


def authed(**kw) -> Node:
    return Node(NODE, grouped=True, keys=KEYS, **kw)


def frames(sent: list[Sent], name: str) -> list[Sent]:
    return [s for s in sent if s.name == name]


def emcy(sent) -> list[tuple[int, int]]:
    return [(e["emcy_error_code"], e["emcy_detail"]) for e in only(sent, "EMCY")]


def cycle_data(node: Node, k: int) -> tuple[int, bytes]:
    """The genuine master's CYCLE(k), sealed: a slow sine in node's slot (slot 1 of group 2)."""
    g, slot = wire.group_slot(NODE)
    assert slot == 1
    cid, data = frame_data("CYCLE", g, e2e_counter=node.next_counter("sync"), cycle_index=k, enc_valid=1,
                           sp_valid=1, enc_count_1=round(300 * math.sin(k / 20)),
                           pos_ref_rad_1=round(2**24 * 0.1 * math.sin(k / 30)),
                           tau_ff_nm_1=round(2**16 * 5 * math.sin(k / 15)), mode_1=2)
    return cid, data if node.host is None else node.host.outgoing(cid, data)


def cycle(node: Node, k: int):
    return node.rx_bytes(*cycle_data(node, k))


def torque(sent) -> list[int]:
    return [t["tau_cmd_nm"] for t in only(sent, "TORQUE_SLIM")]


def forged(name: str, node: int | None, **raw) -> tuple[int, bytes]:
    """A frame of `name` as anyone on the bus can make it: the DBC's layout, the public E2E CRC, a
    MAC of zeros (the key unknown)."""
    return frame_data(name, node, **raw)


def test_every_frame_a_drive_sends_verifies_on_the_host_and_its_torque_is_the_steps():
    node = authed().started()
    sent = []
    for k in range(50):
        sent += cycle(node, k)
    assert len(only(sent, "TORQUE_SLIM")) == 50
    assert all(s.authentic for s in sent)
    assert node.n.auth_fails == 0 and node.n.e2e_errors == 0 and node.n.rx_rejects == 0


def test_a_forged_frame_of_each_command_message_is_dropped_counted_and_changes_nothing():
    node = authed().started()
    cycle(node, 0)
    g, _ = wire.group_slot(NODE)
    attacks = [forged("NMT", None, nmt_command=int(NmtCommand.STOP), nmt_node=NODE, secoc_fresh=10**6),
               forged("PARAM_REQUEST", NODE, param_op=int(ParamOp.WRITE), param_index=IDX_KP,
                      param_value_micro=1, secoc_fresh=10**6),
               forged("CYCLE", g, e2e_counter=1, cycle_index=1, sp_valid=1, pos_ref_rad_1=2**24)]
    for i, (cid, data) in enumerate(attacks, 1):
        sent = node.rx_bytes(cid, data)
        assert node.n.auth_fails == i and torque(sent) == [], (i, sent)
        assert node.state == DriverState.OPERATIONAL
    assert node.n.e2e_errors == 0 and node.n.rx_rejects == 0      # dropped before the E2E and the service
    assert torque(cycle(node, 1)) != []                           # the genuine cycle 1 still runs


def test_a_replayed_request_is_refused_and_a_reordered_one_too():
    node = authed()
    node.boot()
    first = node.sealed("PARAM_REQUEST", NODE, param_op=int(ParamOp.READ), param_index=IDX_KP, param_seq=1)
    second = node.sealed("PARAM_REQUEST", NODE, param_op=int(ParamOp.READ), param_index=IDX_KP, param_seq=2)
    assert only(node.rx_bytes(*second), "PARAM_RESPONSE")          # the later one first: taken
    assert only(node.rx_bytes(*first), "PARAM_RESPONSE") == []     # the earlier one after it: refused
    assert only(node.rx_bytes(*second), "PARAM_RESPONSE") == []    # and the same one again
    assert node.n.auth_fails == 2


def test_a_broken_or_cut_mac_is_refused_at_every_byte():
    node = authed().started()
    cycle(node, 0)
    stop = node.sealed("NMT", None, nmt_command=int(NmtCommand.STOP), nmt_node=NODE)
    for i in range(1, 5):                                            # each byte of the 4-byte MAC
        d = bytearray(stop[1])
        d[-i] ^= 0x01
        node.rx_bytes(stop[0], bytes(d))
    assert node.n.auth_fails == 4 and node.state == DriverState.OPERATIONAL
    node.rx_bytes(stop[0], stop[1][:-4] + bytes(4))                  # a MAC of zeros: what no-auth sends
    assert node.n.auth_fails == 5
    node.rx_bytes(stop[0], stop[1][:12])                             # cut to the MAC's start: malformed
    assert node.n.rx_rejects == 1 and node.n.auth_fails == 5 and node.state == DriverState.OPERATIONAL
    node.rx_bytes(*stop)                                             # the genuine frame: taken
    assert node.state == DriverState.PRE_OPERATIONAL


def test_a_replayed_or_reordered_cycle_is_refused_and_the_robot_runs_as_without_the_attack():
    """Two drives on the same trajectory, one under attack after each genuine cycle (that cycle
    replayed, the run's first one again, a forged next one, a forged STOP and gain write): the same
    torques step for step, the attacked one counting each attack and nothing else."""
    calm, attacked = authed().started(), authed().started()
    g, _ = wire.group_slot(NODE)
    tq_calm, tq_attacked, log = [], [], []
    for k in range(40):
        tq_calm += torque(cycle(calm, k))
        log.append(cycle_data(attacked, k))
        tq_attacked += torque(attacked.rx_bytes(*log[-1]))
        for a in (log[-1], log[0], forged("CYCLE", g, e2e_counter=3, cycle_index=k + 1, sp_valid=1),
                  forged("NMT", None, nmt_command=int(NmtCommand.STOP), nmt_node=NODE, secoc_fresh=99),
                  forged("PARAM_REQUEST", NODE, param_op=int(ParamOp.WRITE), param_index=IDX_KP,
                         param_value_micro=0, secoc_fresh=99)):
            assert torque(attacked.rx_bytes(*a)) == []
    assert tq_calm == tq_attacked and len(tq_calm) == 40
    assert attacked.state == DriverState.OPERATIONAL and attacked.n.e2e_errors == 0 and attacked.n.rx_rejects == 0
    assert attacked.n.auth_fails == 5 * 40 and calm.n.auth_fails == 0
    assert attacked.n.params.kp_nm_per_rad == calm.n.params.kp_nm_per_rad


def test_a_cycle_of_an_earlier_run_fails_its_mac_after_a_new_start():
    node = authed().started()
    g, _ = wire.group_slot(NODE)
    old = []
    for k in range(3):
        cid, data = node.sealed("CYCLE", g, e2e_counter=node.next_counter("sync"), cycle_index=k, sp_valid=1)
        old.append((cid, data))
        node.rx_bytes(cid, data)
    node.nmt(NmtCommand.STOP)
    node.host.new_run()                                              # the master's next run: a new id
    node.nmt(NmtCommand.START)
    node.counters.clear()
    for cid, data in old:                                            # the old run's cycles 0, 1, 2
        assert torque(node.rx_bytes(cid, data)) == []
    assert node.n.auth_fails == 3
    assert torque(cycle(node, 0)) != []                              # the new run's cycle 0


def test_a_request_of_an_earlier_session_fails_after_a_reset():
    node = authed()
    node.boot()
    start = node.sealed("NMT", None, nmt_command=int(NmtCommand.START), nmt_node=NODE)
    session = node.n.session
    node.nmt(NmtCommand.RESET_NODE)
    node.boot()
    assert node.n.session == session + 1
    node.rx_bytes(*start)                                            # recorded before the reset
    assert node.state == DriverState.PRE_OPERATIONAL and node.n.auth_fails == 1


def test_a_broadcast_nmt_is_refused_by_an_authenticating_drive_and_the_host_will_not_send_one():
    node = authed()
    node.boot()
    node.rx_bytes(*forged("NMT", None, nmt_command=int(NmtCommand.START), nmt_node=0))
    assert node.state == DriverState.PRE_OPERATIONAL and node.n.auth_fails == 1
    with pytest.raises(AuthError, match="broadcast"):
        node.sealed("NMT", None, nmt_command=int(NmtCommand.START), nmt_node=0)


def test_a_flood_of_forged_frames_is_reported_once_a_second_with_the_count():
    node = authed()
    node.boot()
    cid, data = forged("PARAM_REQUEST", NODE, param_op=int(ParamOp.READ), param_index=0, secoc_fresh=1)
    reports = []
    for i in range(300):                                             # 300 frames over 3 s
        node.t = i * 10_000
        reports += [(node.t, c, d) for c, d in emcy(node.rx_bytes(cid, data))]
    assert [t for t, _, _ in reports] == [0, 1_000_000, 2_000_000]
    assert all(c == E_AUTH for _, c, _ in reports)
    assert [d >> 16 for _, _, d in reports] == [cid] * 3 and [d & 0xFFFF for _, _, d in reports] == [1, 101, 201]
    assert node.n.auth_fails == 300


def test_the_failed_count_travels_in_telemetry_step_and_starts_again_at_start():
    node = authed()
    node.boot()
    node.rx_bytes(*forged("PARAM_REQUEST", NODE, param_op=int(ParamOp.READ), param_index=0, secoc_fresh=1))
    assert node.n.auth_fails == 1
    (tm,) = only(node.nmt(NmtCommand.START), "TELEMETRY_STEP")
    assert tm["auth_fail_count"] == 0
    cycle(node, 0)
    g, _ = wire.group_slot(NODE)
    node.rx_bytes(*forged("CYCLE", g, e2e_counter=1, cycle_index=1))
    (tm,) = only(node.nmt(NmtCommand.STOP), "TELEMETRY_STEP")
    assert tm["auth_fail_count"] == 1


def test_the_host_refuses_a_forged_replayed_or_stale_status_frame_of_a_drive():
    node = authed()
    boot = node.boot()
    assert all(s.authentic for s in boot)
    host = node.host
    first, hb = frames(boot, "HEARTBEAT")                            # BOOT, then PRE_OPERATIONAL
    hb_id = wire.can_id(wire.Heartbeat, NODE)
    assert not host.incoming(hb_id, first.data)                      # the older one again: a replay
    assert not host.incoming(hb_id, hb.data)                         # the last one again: a replay too
    fake = frame_data("HEARTBEAT", NODE, e2e_counter=5, hb_state=int(DriverState.FAULT), hb_error_code=310,
                      secoc_session=hb.sig["secoc_session"], secoc_fresh=hb.sig["secoc_fresh"] + 1)
    assert not host.incoming(*fake)                                  # a FAULT 310 with the public CRC: forged
    em_id, em = frame_data("EMCY", NODE, e2e_counter=1, emcy_error_code=310, emcy_state=3, secoc_fresh=10**6)
    assert not host.incoming(em_id, em)
    tq_id, tq = frame_data("TORQUE_SLIM", NODE, e2e_counter=1, tau_cmd_nm=2**16 * 100)
    assert not host.incoming(tq_id, tq)
    assert host.rejected[hb_id] == 3 and host.rejected[em_id] == 1 and host.rejected[tq_id] == 1
    later = node.process(node.t + 100_000)                           # the next genuine heartbeat: taken
    assert [s.authentic for s in frames(later, "HEARTBEAT")] == [True]


def test_a_heartbeat_of_an_earlier_session_is_a_replay_once_the_host_saw_a_later_one():
    node = authed()
    first = frames(node.boot(), "HEARTBEAT")[-1]
    node.nmt(NmtCommand.RESET_NODE)
    later = frames(node.boot(), "HEARTBEAT")
    assert later and all(s.authentic for s in later)
    assert not node.host.incoming(wire.can_id(wire.Heartbeat, NODE), first.data)


def test_the_host_cannot_seal_a_request_before_it_knows_the_drives_session():
    host = HostAuth(KEYS)
    cid, data = frame_data("NMT", None, nmt_command=int(NmtCommand.START), nmt_node=NODE)
    with pytest.raises(AuthError, match="session is not known"):
        host.outgoing(cid, data)
    with pytest.raises(AuthError, match="no key for node 9"):
        host.outgoing(*frame_data("PARAM_REQUEST", 9, param_op=1, param_index=0))


def test_without_keys_a_drive_takes_unauthenticated_frames_as_before():
    node = Node(NODE, grouped=True).started()                        # keys NULL: chosen by the port
    assert torque(cycle(node, 0)) != [] and node.n.auth_fails == 0
    node.nmt(NmtCommand.STOP, node=0)                                # broadcast: allowed without keys
    assert node.state == DriverState.PRE_OPERATIONAL


def test_keys_with_layout_1_are_refused_at_init():
    ffi, lib = load_library()
    keys = ffi.new("jfw_node_keys_t *")
    cfg = ffi.new("jfw_node_config_t *", {"node_id": NODE, "grouped": 0, "keys": keys})
    n = ffi.new("jfw_node_t *")
    assert lib.jfw_node_init(n, cfg) == 204                          # JFW_E_INPUT_RANGE
    cfg.grouped = 1
    assert lib.jfw_node_init(n, cfg) == 0


# --- after the review: what an attacker could still try ----------------------------------------------

def test_the_host_refuses_a_replayed_torque_answer_of_the_same_run():
    node = authed().started()
    answers = []
    for k in range(40):
        answers += frames(cycle(node, k), "TORQUE_SLIM")
    assert all(a.authentic for a in answers)
    tq_id = wire.can_id(wire.TorqueSlim, NODE)
    for old in (answers[5], answers[9], answers[-1]):               # the same E2E counter as a later one, too
        assert not node.host.incoming(tq_id, old.data)
    assert [a.authentic for a in frames(cycle(node, 40), "TORQUE_SLIM")] == [True]


def test_a_heartbeat_of_a_lower_session_never_takes_the_host_off_the_drives_session():
    """A drive's sessions only go up (the Linux port keeps them in a file): a HEARTBEAT recorded at
    an earlier power-up (a lower session) is a replay, however genuine its MAC; the host goes on
    with the drive it follows and can still command it."""
    earlier = Node(NODE, grouped=True, keys=KEYS, session_seed=1000)
    recorded = frames(earlier.boot(), "HEARTBEAT")[-1]
    node = authed(session_seed=5000)
    node.boot()
    hb_id = wire.can_id(wire.Heartbeat, NODE)
    assert not node.host.incoming(hb_id, recorded.data)
    assert node.host.session(NODE) == 5000
    node.param(ParamOp.READ, IDX_KP)
    assert node.n.auth_fails == 0 and node.host.rejected[hb_id] == 1
    # and a genuine reboot of a higher session is followed
    node.nmt(NmtCommand.RESET_NODE)
    assert [s.authentic for s in frames(node.boot(), "HEARTBEAT")] == [True, True] and node.host.session(NODE) == 5001


def test_a_start_of_the_run_a_drive_is_in_keeps_the_runs_freshness():
    """A START with the run id the drive runs under (a host that did not make a new run) does not
    make the run's recorded cycles fresh again; this host makes a new run for a second START."""
    node = authed().started()
    g, _ = wire.group_slot(NODE)
    recorded = [cycle_data(node, k) for k in range(3)]
    for c in recorded:
        node.rx_bytes(*c)
    run_id = node.host.run_id
    node.nmt(NmtCommand.STOP)
    node.host._started.clear()                                       # a host that did not make a new run
    node.nmt(NmtCommand.START)
    assert node.host.run_id == run_id and node.state == DriverState.OPERATIONAL
    for c in recorded:
        assert torque(node.rx_bytes(*c)) == []
    assert node.n.auth_fails == 3
    node.nmt(NmtCommand.STOP)
    node.nmt(NmtCommand.START)                                       # this host: a second START, a new run
    assert node.host.run_id != run_id


def test_a_param_request_of_another_length_is_a_failed_frame_not_a_bad_request_answer():
    node = authed()
    node.boot()
    sent = node.rx("PARAM_REQUEST", NODE, raw_frame=True, length=12, param_op=int(ParamOp.READ), param_index=0,
                   param_seq=42)
    assert only(sent, "PARAM_RESPONSE") == [] and node.n.auth_fails == 1


def test_heartbeat_and_emcy_count_their_freshness_apart():
    node = authed()
    boot = node.boot()
    (hb,) = [s for s in frames(boot, "HEARTBEAT")][-1:]
    em = frames(node.rx_bytes(*forged("PARAM_REQUEST", NODE, param_op=1, param_index=0, secoc_fresh=1)), "EMCY")
    assert em and em[0].authentic and em[0].sig["secoc_fresh"] == 1 and hb.sig["secoc_fresh"] == 2
