"""The HIL over CAN (vcan, or User Mode Linux where this kernel has no CAN), as `make hil` runs it."""
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from host.canbus import busload, canlog, secoc, wire
from tests.exclusive import cpu_heavy

REPO = Path(__file__).resolve().parent.parent
pytestmark = [pytest.mark.hil, pytest.mark.uml]


def hil(out: Path, *extra: str) -> dict:
    with cpu_heavy():       # a UML run: not beside the fault suite's timing (tests/exclusive.py)
        r = subprocess.run([sys.executable, "-m", "host", "hil", "--out", str(out), *extra], cwd=REPO,
                           capture_output=True, text=True, timeout=900)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    return json.loads((out / "metrics.json").read_text())


@pytest.fixture(scope="module")
def lockstep(tmp_path_factory):
    """`make hil` as it is: layout 2, the encoders on the drives' boards over the plant I/O link."""
    out = tmp_path_factory.mktemp("hil")
    return out, hil(out)


def test_lockstep_hil_is_bit_identical_to_the_in_process_fixed_point_loop(lockstep):
    _, m = lockstep
    # every configuration that ran was compared (an empty comparison must not pass)
    assert set(m["hil_vs_in_process"]) == set(m["runs"]) == {"I.full", "II.FF+PD+VS"}
    for config, cmp in m["hil_vs_in_process"].items():
        assert cmp["bit_identical"], (config, cmp)
        assert cmp["max_link_error_diff_deg"] == 0.0


def test_hil_metrics_follow_the_paper_schema_plus_the_transport(lockstep):
    _, m = lockstep
    assert set(m["runs"]) == {"I.full", "II.FF+PD+VS"}
    for r in m["runs"].values():
        assert set(r) == {"rms_deg", "max_deg", "final_deg"}
        assert all(len(v) == 2 and all(np.isfinite(v)) for v in r.values())
    for key in ("transport", "mode", "cycles_per_s", "frames_per_cycle", "bus_load", "bitrate"):
        assert key in m
    assert m["mode"] == "lockstep" and m["layout"] == "grouped"
    assert m["frames_per_cycle"] == pytest.approx(3.0, abs=0.01)   # CYCLE + 2 x TORQUE_SLIM
    assert m["bus_load"] == pytest.approx(busload.cycle_bus_load(2, layout="grouped", encoder_on_bus=False)["load"],
                                          abs=1e-9)
    assert "plant I/O link vcan1" in m["encoder"]


def test_the_control_bus_carries_only_what_a_robots_bus_carries(lockstep):
    """Every period's CYCLE and both drives' TORQUE_SLIM, no count (no ENCODER, every CYCLE's
    enc_valid clear), and the plant applied the torque each power stage got on the I/O link,
    which is what each drive reported on the control bus."""
    out, m = lockstep
    by = m["can_log_by_message"]
    cycles = 2 * 5001
    assert by["CYCLE"] == cycles and by["TORQUE_SLIM"] == 2 * cycles
    assert not {"SYNC", "ENCODER", "SETPOINT", "TORQUE", "unknown"} & set(by)
    cycle_id = wire.can_id(wire.Cycle, 1)
    enc_valid = [int(wire.decode(cid, d)[1].enc_valid) for _, cid, d, _ in canlog.read_log(out / "can.log")
                 if cid == cycle_id]
    assert len(enc_valid) == cycles and set(enc_valid) == {0}
    for config in ("I.full", "II.FF+PD+VS"):
        assert m["plant"][config]["io_torque_mismatch"] == 0
        io = m["plant"][config]["io_link"]
        assert io["counts_sent"] == io["torques_taken"] == 2 * 5001 and io["torque_rejects"] == 0


def test_make_hils_bus_is_authenticated_and_every_mac_in_its_log_verifies(lockstep):
    """Issue 23: the run's drives got key files (mode 600) and ran with them; from the CAN log and
    the key files alone, every CYCLE verifies under the key of its run (the cycle key and the run
    id of the START before it), every HEARTBEAT and EMCY under its drive's session key with its
    freshness above the last of its kind, every TORQUE_SLIM under the run key with its step's k;
    nothing was refused on either side."""
    out, m = lockstep
    assert m["authenticated"] is True and m["auth_rejected_by_host"] == {}
    for n in (1, 2):
        kf = out / f"node{n}.keys"
        assert kf.stat().st_mode & 0o777 == 0o600
        assert "auth_fails 0" in (out / f"joint_fw_node{n}.log").read_text()
    keys = {n: dict(ln.split(" = ") for ln in (out / f"node{n}.keys").read_text().splitlines()
                    if ln and not ln.startswith("#")) for n in (1, 2)}
    cycle_key = bytes.fromhex(keys[1]["cycle_key"])
    run_key, k_last, seen = None, None, {"CYCLE": 0, "TORQUE_SLIM": 0, "HEARTBEAT": 0, "NMT": 0}
    session: dict[int, int] = {}
    last_fresh: dict[tuple, int] = {}
    for _, cid, d, _ in canlog.read_log(out / "can.log"):
        t, node = wire.split_id(cid) if cid else (wire.Nmt, None)
        if t is wire.Nmt:
            nmt = wire.decode(cid, d)[1]
            assert nmt.nmt_node in (1, 2) and nmt.secoc_mac != 0        # addressed, sealed
            if nmt.nmt_command == wire.NmtCommand.START:
                run_key = secoc.Key(secoc.derive(cycle_key, secoc.LABEL_RUN, nmt.nmt_run_id))
            seen["NMT"] += 1
        elif t is wire.Cycle:
            k_last = int(wire.decode(cid, d)[1].cycle_index)
            assert secoc.check(run_key, cid, d, k_last, e2e=True)
            seen["CYCLE"] += 1
        elif t is wire.TorqueSlim:
            assert secoc.check(run_key, cid, d, k_last, e2e=True)
            seen["TORQUE_SLIM"] += 1
        elif t in (wire.Heartbeat, wire.Emcy):
            m = wire.decode(cid, d)[1]
            if t is wire.Heartbeat:
                session[node] = m.secoc_session
            key = secoc.Key(secoc.derive(bytes.fromhex(keys[node]["drive_key"]), secoc.LABEL_SESSION, session[node]))
            assert secoc.check(key, cid, d, m.secoc_fresh, e2e=True)
            # a count per message and session, each frame above the last
            assert m.secoc_fresh > last_fresh.get((t, node, session[node]), 0)
            last_fresh[(t, node, session[node])] = m.secoc_fresh
            seen[t.DBC_NAME] = seen.get(t.DBC_NAME, 0) + 1
    assert seen["CYCLE"] == 2 * 5001 and seen["TORQUE_SLIM"] == 4 * 5001 and seen["HEARTBEAT"] > 10, seen


def test_the_candump_log_decodes_with_cantools_and_the_dbc(lockstep):
    out, _ = lockstep
    lines = (out / "can.log").read_text().splitlines()
    sample = "\n".join(lines[:300] + lines[len(lines) // 2:len(lines) // 2 + 300]) + "\n"
    r = subprocess.run([sys.executable, "-m", "cantools", "decode", "--frame-id-mask", "0x780", str(wire.DBC_PATH)],
                       input=sample, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    decoded = r.stdout
    for name in ("CYCLE(", "TORQUE_SLIM(", "HEARTBEAT("):
        assert name in decoded, name
    assert "Unknown frame id" not in decoded


def test_a_paced_run_completes_and_gives_a_real_time_verdict_that_its_exit_status_follows(tmp_path):
    with cpu_heavy():
        r = subprocess.run([sys.executable, "-m", "host", "hil", "--out", str(tmp_path), "--mode", "paced"],
                           cwd=REPO, capture_output=True, text=True, timeout=900)
    m = json.loads((tmp_path / "metrics.json").read_text())
    assert m["mode"] == "paced"
    assert set(m["deadline_misses"]) == {"1", "2"}
    periods = sum(5001 for _ in m["runs"])
    # a counter that is not counting periods (garbage, or counting frames) would exceed this
    assert all(isinstance(v, int) and v <= periods for v in m["deadline_misses"].values())
    # no SYNC paces a paced run (layout 2's CYCLE carries the references, the drives step on
    # their own clocks): every TORQUE_SLIM in the log is a step of a driver's own clock
    by = m["can_log_by_message"]
    assert m["layout"] == "grouped" and by.get("SYNC", 0) == 0
    assert by["TORQUE_SLIM"] > 0.5 * 2 * periods
    # the verdict follows from the counts against the stated budget, and the exit status from it
    rt, budget = m["realtime"], m["realtime"]["budget"]
    late = rt["plant"]["late_periods"] > budget["late_periods_fraction"] * periods or \
        rt["plant"]["late_max_periods"] > budget["late_max_periods"] or \
        any(d["deadline_misses"] > budget["late_periods_fraction"] * periods
            or d["late_max_periods"] > budget["late_max_periods"] for d in rt["drivers"].values())
    assert rt["within_budget"] == (not late), rt
    assert rt["line"] in r.stdout
    if late:
        assert r.returncode == 3 and "OVER ITS REAL-TIME BUDGET" in r.stderr, (r.returncode, r.stderr[-2000:])
    else:
        # in real time, a paced run tracks (or names the fault that stopped it)
        assert r.returncode == 0, r.stderr[-3000:]
        for config, run in m["runs"].items():
            assert max(run["max_deg"]) < 5.0 or m["driver_faults"][config], (config, run)
    for faults in m["driver_faults"].values():
        assert all(f["error_code"] in (310, 311, 312, 320, 321, 330, 331) for f in faults), faults


def test_layout_2s_step_telemetry_is_the_in_process_steps_at_the_wires_resolution(lockstep):
    """TELEMETRY_STEP at its rate (10 Hz of each driver's clock, whatever the run's rate): its
    samples are the in-process steps' at the wire's resolution; the ping-pong ran beside."""
    out, m = lockstep
    assert m["can_log_by_message"]["TELEMETRY_STEP"] >= 2 * 2
    for c in m["hil_vs_in_process"].values():
        assert c["telemetry_samples"] >= 2, c
        assert c["max_tau_obs_diff_nm"] <= 2.0 ** -13 and c["max_torsion_est_diff_deg"] <= 2.0 ** -20, c
    assert m["hil_vs_pingpong_ratio"] > 0 and m["pingpong_same_bus"]["c_to_c_round_trips_per_s"] > 0


@pytest.fixture(scope="module")
def layout1_on_bus(tmp_path_factory):
    out = tmp_path_factory.mktemp("hil-layout1")
    return out, hil(out, "--layout", "per_joint", "--encoder-on-bus")


def test_layout_1_with_the_encoder_on_the_bus_is_bit_identical_with_7_frames_a_period_all_in_the_log(layout1_on_bus):
    """The former default (firmware/dbc/README.md "Layout 1", encoder over CAN): the same
    trajectories bit for bit, SYNC and per joint ENCODER, SETPOINT and TORQUE every period."""
    out, m = layout1_on_bus
    assert set(m["hil_vs_in_process"]) == {"I.full", "II.FF+PD+VS"}
    assert all(c["bit_identical"] for c in m["hil_vs_in_process"].values()), m["hil_vs_in_process"]
    assert m["layout"] == "per_joint" and m["frames_per_cycle"] == pytest.approx(7.0, abs=0.01)
    assert m["bus_load"] == pytest.approx(busload.cycle_bus_load(2)["load"], abs=1e-9)
    cycles = 2 * 5001
    by = m["can_log_by_message"]
    assert by["SYNC"] == cycles
    assert by["ENCODER"] == by["SETPOINT"] == by["TORQUE"] == 2 * cycles
    assert not {"CYCLE", "TORQUE_SLIM", "unknown"} & set(by)
    assert m["encoder"] == "on the control bus"


def test_a_robots_hil_runs_from_a_cold_numba_cache(tmp_path):
    """`make hil ROBOT=...` in a fresh clone, where numba's cache is empty: the plant's kernels are
    compiled on the host before the bus starts (compiled inside UML, UR5's exhausted the host's
    vm.max_map_count and the guest killed the run: exit status 137), and the run is bit-identical."""
    cache = tmp_path / "numba-cache"
    cache.mkdir()
    out = tmp_path / "hil"
    # numba says each cache file it writes: all on the host, before the bus, none inside
    env = dict(os.environ, NUMBA_CACHE_DIR=str(cache), NUMBA_DEBUG_CACHE="1")
    with cpu_heavy():
        r = subprocess.run([sys.executable, "-m", "host", "hil", "--robot", "paper2link", "--cycles", "300",
                            "--out", str(out)], cwd=REPO, capture_output=True, text=True, timeout=900, env=env)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    host, marker, inside = r.stdout.partition("kernels of the run (feed-forward, plant, delay line) compiled or loaded from numba's cache on the host")
    assert marker and "[cache] data saved to" in host          # the cache was cold: the host compiled
    assert "[cache] data saved to" not in inside, [l for l in inside.splitlines() if "saved" in l]
    m = json.loads((out / "metrics.json").read_text())
    assert set(m["hil_vs_in_process"]) == {"I.full", "II.FF+PD+VS"}
    assert all(v["bit_identical"] for v in m["hil_vs_in_process"].values()), m["hil_vs_in_process"]
    assert m["driver_faults"] == {"I.full": [], "II.FF+PD+VS": []}
