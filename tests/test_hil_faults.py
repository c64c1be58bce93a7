"""The fault-injection suite on the HIL path (issue 5 item 7), run once through the bus (one UML
boot for every case: `python -m host.hil.bus -- python -m host.hil.faults`), then checked case by case
from its faults.json, which is read from the candump logs of the cases.

The properties: single losses, delays, duplicates and bit flips are bridged (no fault, the run
completes); beyond the E2E budget (two in a row) the driver faults with the right code within the
stated number of control periods and sends torque 0 from then on, only the affected node faults,
under either E2E policy for a genuine loss; under the availability policy (the default) junk beside
a valid stream (repeats, a flood of random frames at full rate, a flood of the SYNC id) is discarded
and counted and no joint stops, under safety-first it trips the fault it is documented to; a
stopped SYNC or plant stream trips the watchdog; a killed driver fails the run with a reason
naming it, with the CAN log and partial metrics on disk; the rig never leaves a joint_fw, candump
or cangen behind, not even when it is SIGKILLed itself. The same on the robot's bus as `make hil`
runs it (the l2_ cases: layout 2, the encoders on the drives' boards over the plant I/O link),
where a fault on a group's CYCLE faults both of its drives.
"""
from __future__ import annotations

import io
import json
import os
import sys
from pathlib import Path

import pytest

from host.hil import bus
from host.control import fw
from host.hil.faults.suite import cases
from tests.exclusive import once_per_run, wallclock_exclusive

REPO = Path(__file__).resolve().parent.parent
IFACE = os.environ.get("FLEXJOINT_IFACE", "vcan0")
# the timing-sensitive floods inside UML: not beside the other UML run (tests/test_hil.py) nor the
# dask sweep of tests/test_sweep.py, which take the CPU they are timed against (a flood's SYNC gap
# beyond the 1 s watchdog, 310, was seen in make test under load, never in this module alone)
pytestmark = [pytest.mark.hil, pytest.mark.uml]

BRIDGED = ("baseline", "drop_1pct", "delay_late_1pct", "dup_1pct", "corrupt_1pct",
           # the robot's bus (layout 2, the encoders on the boards): a lost CYCLE is bridged too
           "l2_baseline", "l2_drop_1pct", "l2_cycle_lost_safety", "l2_cycle_lost_avail", "l2_dup_1pct",
           "l2_corrupt_1pct")
# case: (faulting nodes, codes, stated bound on the periods to safe state counted by cycle index)
BEYOND_BUDGET = {
    "drop_burst3": ((1,), (320,), 3),       # availability: 303 is the candidate, 304 confirms the loss
    "drop_burst2_safety": ((1,), (320,), 2),
    "drop_burst2_avail": ((1,), (320,), 2),  # the loss confirmed by the frame after the first one seen
    "delay_reorder": ((1,), (320,), 1),     # the stale frame arrives one period later
    "dup_burst": ((1,), (320,), 0),         # 2 repeats in a row: in the same period
    "corrupt_burst2": ((1,), (321,), 0),    # the 2nd corrupted frame trips at once
    "corrupt_burst2_avail": ((1,), (320,), 2),   # corrupted = lost: the loss trips
    "flood_targeted": ((1,), (320, 321), None),
    "flood_sync_safety": ((1, 2), (320, 321), None),
}
# layout 2: the CYCLE is the group's SYNC and references: a fault on it faults both drives of the
# group; the first torque-0 answer comes one period later than layout 1's (the tripping frame is
# the trigger itself, or follows the trigger stepped on), and a CYCLE that trips is not answered,
# so the lockstep run stops in its period
BEYOND_BUDGET_L2 = {
    "l2_cycle_burst2_safety": ((1, 2), (320,), 1),   # 302 trips, is not answered: the run stops there
    "l2_delay_reorder": ((1, 2), (320,), 2),
    "l2_dup_burst": ((1, 2), (320,), 1),
    "l2_corrupt_burst2": ((1, 2), (321,), 1),
    "l2_cycle_burst2_avail_paced": ((1, 2), (320,), None),   # a paced master's next CYCLE confirms the loss
    "l2_flood_cycle_safety": ((1, 2), (320, 321), None),
}
# availability in lockstep: the CYCLE after the gap is the loss's candidate, not stepped on; the
# master's wait for its answer stops the run naming the group, whose drives trip 310
GROUP_STOPS_L2 = ("l2_cycle_burst3", "l2_cycle_burst2_avail", "l2_corrupt_burst2_avail")
# availability: junk beside the valid stream, discarded and counted, no joint stops
DISCARDED = ("dup_burst_avail", "flood_random_avail", "flood_sync_avail", "flood_targeted_avail",
             "l2_dup_burst_avail", "l2_flood_random_avail", "l2_flood_cycle_avail")


def _run_suite(out: Path) -> dict:
    plan = bus.probe(IFACE)          # BusUnavailable where there is no bus: a failure, never a skip
    buf = io.BytesIO()
    with wallclock_exclusive():       # no CPU-heavy test beside the suite's timing (tests/exclusive.py)
        r = bus.run_on_bus([sys.executable, "-m", "host.hil.faults", "--out", str(out)], iface=IFACE, cwd=REPO,
                           out=buf, timeout_s=600, io_iface="vcan1")
    text = buf.getvalue().decode(errors="replace")
    path = out / "faults.json"
    assert path.exists(), f"no faults.json ({plan.method}, exit {r.returncode}):\n{text[-4000:]}"
    doc = json.loads(path.read_text())
    doc["_stdout"], doc["_rc"] = text, r.returncode
    return doc


@pytest.fixture(scope="module")
def faults(tmp_path_factory):
    """The suite, run once per test run (both xdist workers may have tests of this module)."""
    out = tmp_path_factory.mktemp("faults")
    return once_per_run("faults.json", lambda: _run_suite(out), json.dumps, json.loads)


def _safe(case: dict, node: int) -> dict:
    return case["drivers"][str(node)]["safe_state"]


def test_the_suite_runs_every_case_and_prints_a_table(faults):
    assert set(faults["cases"]) == {c.name for c in cases()}
    assert "periods to safe" in faults["_stdout"]
    assert all("error" not in c for c in faults["cases"].values()), \
        {n: c["error"] for n, c in faults["cases"].items() if "error" in c}


@pytest.mark.parametrize("name", BRIDGED)
def test_single_losses_delays_duplicates_and_bit_flips_are_bridged_without_a_fault(faults, name):
    c = faults["cases"][name]
    assert c["completed"] and c["cycles_run"] == c["cycles"], c["failed"]
    for node in ("1", "2"):
        assert not c["drivers"][node]["safe_state"]["fault"], (name, node, c["drivers"][node])
        assert c["drivers"][node]["transitions"][-1] == "OPERATIONAL"
    if not name.endswith("baseline"):
        # what was injected was seen and counted by the drivers (E2E counters or bridged periods)
        seen = sum(sum(c["drivers"][n]["telemetry_last"].values()) for n in ("1", "2"))
        assert c["injected"].get("count", len(c["injected_events"])) > 0 and seen > 0, c["injected"]


def test_the_baseline_loses_no_frame(faults):
    f = faults["cases"]["baseline"]["frames"]
    assert f["sent_not_logged"] == 0 and f["torque_lost_to_plant"] == 0 and f["injected_drops"] == 0
    assert f["plant_sent"] == 5 * 1000          # SYNC + 2 x (ENCODER, SETPOINT) per period


def test_the_robot_bus_baseline_carries_one_cycle_a_period_and_the_counts_on_the_link(faults):
    c = faults["cases"]["l2_baseline"]
    f = c["frames"]
    assert f["sent_not_logged"] == 0 and f["torque_lost_to_plant"] == 0
    assert f["plant_sent"] == 1000              # the master's CYCLE, one per period for both drives
    assert f["torque_logged"] == 2 * 1000       # TORQUE_SLIM of both
    io = c["io_link"]
    assert io["counts_sent"] == io["torques_taken"] == 2 * 1000 and io["torque_rejects"] == 0
    assert c["plant"]["io_torque_mismatch"] == 0


@pytest.mark.parametrize("name", sorted(BEYOND_BUDGET))
def test_beyond_the_e2e_budget_the_node_faults_with_its_code_and_torque_is_off_from_then_on(faults, name):
    nodes, codes, bound = BEYOND_BUDGET[name]
    c = faults["cases"][name]
    for node in (1, 2):
        s = _safe(c, node)
        if node not in nodes:
            assert not s["fault"], (name, node, s)        # only the node whose stream was hit
            continue
        assert s["fault"] and s["code"] in codes, (name, node, s)
        assert s["torque_zero_after_fault"] and s["torque_frames_after_fault"] > 0, (s, c["failed"])
        assert c["drivers"][str(node)]["transitions"][-1] == f"FAULT({s['code']})"
        if bound is not None:
            assert s["time_basis"] == "cycle index"
            assert 0 <= s["time_to_safe_periods"] <= bound, (name, s)


@pytest.mark.parametrize("name", sorted(BEYOND_BUDGET_L2))
def test_on_the_robots_bus_beyond_the_budget_the_group_faults_within_its_stated_periods(faults, name):
    nodes, codes, bound = BEYOND_BUDGET_L2[name]
    c = faults["cases"][name]
    for node in nodes:
        s = _safe(c, node)
        assert s["fault"] and s["code"] in codes and s["torque_zero_after_fault"], (name, node, s)
        assert c["power_stage_end"][str(node)] == 0      # its board got torque 0, not only its answers
        assert c["drivers"][str(node)]["transitions"][-1] == f"FAULT({s['code']})"
        if bound is not None:
            assert s["time_basis"].startswith("cycle index"), s
            assert 0 <= s["time_to_safe_periods"] <= bound, (name, s)


@pytest.mark.parametrize("name", GROUP_STOPS_L2)
def test_under_availability_a_lockstep_burst_on_the_cycle_stops_the_run_naming_the_group(faults, name):
    c = faults["cases"][name]
    assert not c["completed"] and "no TORQUE from node(s) [1, 2]" in c["failed"], c["failed"]
    assert 300 <= c["cycles_run"] <= 303
    for node in (1, 2):
        s = _safe(c, node)
        # no TORQUE_SLIM follows (the run stopped): the torque 0 is the power stage's, on the link
        assert s["fault"] and s["code"] == 310 and c["power_stage_end"][str(node)] == 0, (s, c["power_stage_end"])


@pytest.mark.parametrize("name", ["l2_stop_cycle_safety", "l2_stop_cycle_avail"])
def test_a_stopped_cycle_trips_the_sync_watchdog_of_the_group_under_either_policy(faults, name):
    """No input stream runs ahead of a stopped CYCLE on the robot's bus (the counts are on the
    boards): 310 under availability too, unlike layout 1's stop_sync_avail."""
    c = faults["cases"][name]
    for node in (1, 2):
        s = _safe(c, node)
        assert s["fault"] and s["code"] == 310 and s["time_basis"].startswith("wall"), s
        assert s["time_to_safe_periods"] >= c["limits"]["wd_sync_timeout_periods"] - 1, s


def test_on_the_robots_bus_a_silent_io_link_trips_the_encoder_watchdog_of_that_drive_alone(faults):
    c = faults["cases"]["l2_io_link_lost"]
    s1, s2 = _safe(c, 1), _safe(c, 2)
    assert s1["fault"] and s1["code"] == 311 and s1["torque_zero_after_fault"], s1
    assert 0 < s1["time_to_safe_periods"] <= 11 and not s2["fault"], (s1, s2)


def test_a_stopped_sync_under_availability_stops_every_node_sooner_by_the_input_streams(faults):
    c = faults["cases"]["stop_sync_avail"]
    for node in (1, 2):
        s = _safe(c, node)
        assert s["fault"] and s["code"] in (310, 320) and s["torque_zero_after_fault"], s


def test_a_stopped_sync_trips_the_sync_watchdog_on_every_node(faults):
    c = faults["cases"]["stop_sync"]
    for node in (1, 2):
        s = _safe(c, node)
        assert s["fault"] and s["code"] == 310, s
        # wall time (the driver steps only on SYNC): from the stop (no TORQUE after the EMCY, so
        # not an earlier trip), at least the timeout; not bounded above here (no timed assertion)
        assert s["time_basis"].startswith("wall") and s["torque_frames_after_fault"] == 0, s
        assert s["time_to_safe_periods"] >= c["limits"]["wd_sync_timeout_periods"] - 1, s


@pytest.mark.parametrize("name", ["plant_stop", "l2_plant_stop"])
def test_a_stopped_plant_stream_trips_the_paced_watchdog_within_its_timeout(faults, name):
    c = faults["cases"][name]
    # a paced node's own default (its factory block), unless the case set one
    timeout = c["limits"].get("wd_encoder_timeout_periods", int(fw.load_library()[1].JFW_NODE_PACED_WD_PERIODS))
    for node in (1, 2):
        s = _safe(c, node)
        assert s["fault"] and s["code"] in (311, 312), s
        assert s["torque_zero_after_fault"], s
        # counted in the driver's own periods (its TORQUE frames since the last ENCODER)
        assert timeout - 1 <= s["time_to_safe_periods"] <= timeout + 1, s


@pytest.mark.parametrize("name", ["kill_driver", "kill_driver_paced", "l2_kill_driver", "l2_kill_driver_paced"])
def test_a_killed_driver_fails_the_run_naming_it_and_leaves_log_and_partial_metrics(faults, name):
    c = faults["cases"][name]
    assert not c["completed"] and c["names_the_node"] and c["error_lines"] == 1, c["failed"]
    assert c["metrics_failed"] and "joint_fw node 2" in c["metrics_failed"]
    done, k_kill = c["cycles_completed"]["II.FF+PD+VS"], c["injected"]["period"]
    if c["mode"] == "lockstep":
        assert done == k_kill and "node(s) [2]" in c["metrics_failed"]   # TORQUE(k) missing at once
    else:
        assert k_kill <= done <= k_kill + 100       # the paced rig checks its children every 100 periods
    assert c["can_log_on_disk"] and c["can_log_frames"] > 0
    assert c["drivers"]["1"]["exit_line"] is not None      # the other driver was stopped, cleanly
    assert not c["orphans_after"]


@pytest.mark.parametrize("name", DISCARDED)
def test_under_availability_junk_beside_a_valid_stream_is_discarded_and_counted_and_no_joint_stops(faults, name):
    c = faults["cases"][name]
    assert c["completed"] and c["cycles_run"] == c["cycles"], c["failed"]
    assert c["limits"]["e2e_policy"] == 1
    discarded = 0
    for node in ("1", "2"):
        assert not c["drivers"][node]["safe_state"]["fault"], (name, node, c["drivers"][node])
        tm = c["drivers"][node]["telemetry_last"]
        discarded += tm["rx_reject_count"] + tm["e2e_error_count"]
    assert discarded > 0


def test_a_flood_of_random_frames_under_safety_first_is_survived_and_counted(faults):
    c = faults["cases"]["flood_random_safety"]
    assert all(v == 0 for v in c["driver_exit"].values()), c["driver_exit"]   # alive until SIGTERM
    rejects = sum(c["drivers"][n]["telemetry_last"]["rx_reject_count"] + c["drivers"][n]["telemetry_last"]["e2e_error_count"]
                  for n in ("1", "2"))
    assert rejects > 0
    for node in (1, 2):
        s = _safe(c, node)
        assert not s["fault"] or (s["code"] in (320, 321) and s["torque_zero_after_fault"]), s


@pytest.mark.parametrize("name,codes", [("flood_sync_full_avail", (310, 311, 312, 320)),
                                        ("flood_sync_full_safety", (310, 311, 312, 320, 321)),
                                        ("l2_flood_cycle_full_avail", (310, 311, 312, 320)),
                                        ("l2_flood_cycle_full_safety", (310, 311, 312, 320, 321))])
def test_a_full_rate_flood_of_the_sync_id_ends_in_a_safe_state_and_under_availability_never_by_a_crc(faults, name, codes):
    """No policy keeps a starved stream alive; under availability the junk itself faults nothing
    (never 321): the genuine streams' loss (SYNCs the plant could not send) or absence stops a
    joint, with torque 0."""
    c = faults["cases"][name]
    for node in (1, 2):
        s = _safe(c, node)
        assert not s["fault"] or (s["code"] in codes and s["torque_zero_after_fault"]), (name, node, s)
    assert all(v == 0 for v in c["driver_exit"].values()), c["driver_exit"]


def test_no_process_outlives_a_case_not_even_when_the_rig_is_sigkilled(faults):
    for name, c in faults["cases"].items():
        assert c["orphans_after"] == [], (name, c["orphans_after"])
    k = faults["cases"]["kill_rig"]
    assert {p["comm"] for p in k["children_before_kill"]} >= {"joint_fw", "candump"}


def test_every_case_showed_its_property_and_the_suite_exit_status_says_so(faults):
    bad = {n: c["reaction"] for n, c in faults["cases"].items() if not c["ok"]}
    assert not bad, bad
    assert faults["_rc"] == 0
