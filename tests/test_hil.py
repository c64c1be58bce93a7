"""The HIL over CAN (vcan, or User Mode Linux where this kernel has no CAN), as `make hil` runs it."""
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from host.canbus import wire

REPO = Path(__file__).resolve().parent.parent
pytestmark = pytest.mark.hil


def hil(out: Path, *extra: str) -> dict:
    r = subprocess.run([sys.executable, "-m", "host", "hil", "--out", str(out), *extra], cwd=REPO,
                       capture_output=True, text=True, timeout=900)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    return json.loads((out / "metrics.json").read_text())


@pytest.fixture(scope="module")
def lockstep(tmp_path_factory):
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
    assert m["mode"] == "lockstep"
    assert m["frames_per_cycle"] == pytest.approx(7.0, abs=0.01)   # SYNC + 2 x (ENCODER, SETPOINT, TORQUE)
    assert 0.0 < m["bus_load"] < 0.5


def test_every_cycle_is_in_the_can_log(lockstep):
    out, m = lockstep
    by = m["can_log_by_message"]
    cycles = 2 * 5001
    assert by["SYNC"] == cycles
    assert by["ENCODER"] == by["SETPOINT"] == by["TORQUE"] == 2 * cycles
    assert by.get("unknown", 0) == 0


def test_the_candump_log_decodes_with_cantools_and_the_dbc(lockstep):
    out, _ = lockstep
    lines = (out / "can.log").read_text().splitlines()
    sample = "\n".join(lines[:300] + lines[len(lines) // 2:len(lines) // 2 + 300]) + "\n"
    r = subprocess.run([sys.executable, "-m", "cantools", "decode", "--frame-id-mask", "0x780", str(wire.DBC_PATH)],
                       input=sample, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    decoded = r.stdout
    for name in ("SYNC(", "ENCODER(", "SETPOINT(", "TORQUE(", "HEARTBEAT("):
        assert name in decoded, name
    assert "Unknown frame id" not in decoded


def test_a_paced_run_completes_and_reports_its_deadline_misses(tmp_path):
    m = hil(tmp_path, "--mode", "paced")
    assert m["mode"] == "paced"
    assert set(m["deadline_misses"]) == {"1", "2"}
    periods = sum(5001 for _ in m["runs"])
    # a counter that is not counting periods (garbage, or counting frames) would exceed this
    assert all(isinstance(v, int) and v <= periods for v in m["deadline_misses"].values())
    # no SYNC paces a paced run: every TORQUE in the log is a step of a driver's own clock
    by = m["can_log_by_message"]
    assert by.get("SYNC", 0) == 0
    assert by["TORQUE"] > 0.5 * 2 * periods
    # Not deterministic (inside UML the drivers miss deadlines, the plant's own periods run late,
    # and a long stall trips a velocity limit, safe torque off), but never silent: a run tracks,
    # or names its fault, or reports that its plant was late in more than a tenth of its periods
    # (measured here with the code before the restructure too: 1,962 and 3,387 of 5,001 late,
    # 3.6 deg worst error).
    for config, r in m["runs"].items():
        late = m["plant_late_periods"][config]
        assert max(r["max_deg"]) < 5.0 or m["driver_faults"][config] or late > 0.1 * 5001, (config, r, late)
    for faults in m["driver_faults"].values():
        assert all(f["error_code"] in (310, 311, 312, 320, 321, 330, 331) for f in faults), faults
