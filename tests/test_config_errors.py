"""Bad configuration gives a one-line ConfigError naming the field and the allowed range, before
anything runs (issue 5 item 5): host.control.params.load_joint_params checks every
control.toml field against the firmware's ranges; the CLI's choices are checked by argparse."""
from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest

from host.control.params import FW_GAIN_MAX, FW_L_MAX_PER_S, FW_MAX_DELAY, FW_TS_RANGE_S, FW_VEL_BW_MAX_RAD_S, WIRE_TAU_MAX_NM, load_joint_params
from host.paths import CONTROL_TOML, PLANT_TOML
from host.errors import ConfigError
from host.canbus import wire
from host.control import fw

ROOT = Path(__file__).resolve().parents[1]
CONTROL = CONTROL_TOML.read_text()


def write(tmp_path: Path, text: str) -> Path:
    p = tmp_path / "control.toml"
    p.write_text(text)
    return p


def set_key(key: str, value: str, text: str = CONTROL) -> str:
    new, n = re.subn(rf"(?m)^{re.escape(key)}\s*=.*$", f"{key} = {value}", text)
    assert n == 1, key
    return new


def add_key(section: str, line: str, text: str = CONTROL) -> str:
    return text.replace(f"[{section}]", f"[{section}]\n{line}", 1)


def error_of(tmp_path, text, gain_unit=None) -> str:
    with pytest.raises(ConfigError) as ei:
        load_joint_params(control_toml=write(tmp_path, text), gain_unit=gain_unit)
    msg = str(ei.value)
    assert "\n" not in msg, msg
    return msg


def test_the_packaged_files_load():
    assert len(load_joint_params()) == 2
    assert load_joint_params(gain_unit="deg")[0].kp_nm_per_rad == pytest.approx(1.3 * 180 / 3.141592653589793)


# --- range, one per field -------------------------------------------------------------------------

@pytest.mark.parametrize("key,value,expect", [
    ("tau_max_nm", "[400.0, -3.0]", "driver.tau_max_nm[1]: -3.0 is outside the allowed range (0, 400]"),
    ("tau_max_nm", "[400.5, 400.0]", "driver.tau_max_nm[0]: 400.5 is outside the allowed range (0, 400]"),
    ("sample_period_s", "0.0", "driver.sample_period_s: 0.0 is outside the allowed range [1e-05, 0.03]"),
    ("sample_period_s", "-0.001", "driver.sample_period_s: -0.001 is outside the allowed range [1e-05, 0.03]"),
    ("vel_bw_rad_s", "[200.0, 1000.0]", "driver.vel_bw_rad_s[1]: 1000.0 is outside the allowed range (0, 1000)"),
    ("vel_bw_rad_s", "[0.0, 200.0]", "driver.vel_bw_rad_s[0]: 0.0 is outside the allowed range (0, 1000)"),
    ("actuation_delay_periods", "9", "driver.actuation_delay_periods: 9 is outside the allowed range [0, 8]"),
    ("actuation_delay_periods", "-1", "driver.actuation_delay_periods: -1 is outside the allowed range [0, 8]"),
    ("observer_l_per_s", "[100.0, 1000.5]", "gains.observer_l_per_s[1]: 1000.5 is outside the allowed range (0, 1000]"),
    ("observer_l_per_s", "[0.0, 100.0]", "gains.observer_l_per_s[0]: 0.0 is outside the allowed range (0, 1000]"),
    ("kp_printed", "[-1.0, 1.3]", "gains.kp_printed[0]: -1.0 is outside the allowed range [0, 2047]"),
    ("kd_printed", "[0.43, 2048.0]", "gains.kd_printed[1]: 2048.0 is outside the allowed range [0, 2047]"),
    ("tau_max_nm", "[nan, 400.0]", "driver.tau_max_nm[0]: nan is outside the allowed range (0, 400]"),
    ("sample_period_s", "inf", "driver.sample_period_s: inf is outside the allowed range [1e-05, 0.03]"),
])
def test_out_of_range_names_field_and_range(tmp_path, key, value, expect):
    assert error_of(tmp_path, set_key(key, value)).startswith(expect)


def test_derived_ranges_follow_the_sample_period(tmp_path):
    text = set_key("sample_period_s", "0.002")
    assert "observer_l_per_s[0]: 600.0 is outside the allowed range (0, 500] (1/s; L Ts <= 1 at sample_period_s = 0.002)" \
        in error_of(tmp_path, set_key("observer_l_per_s", "[600.0, 100.0]", text))
    assert "vel_bw_rad_s[0]: 600.0 is outside the allowed range (0, 500)" \
        in error_of(tmp_path, set_key("vel_bw_rad_s", "[600.0, 200.0]", text))


def test_gain_range_is_stated_in_the_unit_of_the_file(tmp_path):
    text = set_key("gain_unit", '"deg"', set_key("kp_printed", "[40.0, 1.3]"))
    assert error_of(tmp_path, text).startswith(
        "gains.kp_printed[0]: 40.0 is outside the allowed range [0, 35.7269] (Nm/deg;")
    load_joint_params(control_toml=write(tmp_path, set_key("kp_printed", "[40.0, 1.3]")))   # rad: fine


# --- kinds, type and shape --------------------------------------------------------------------------

def test_gain_unit_in_the_file(tmp_path):
    assert error_of(tmp_path, set_key("gain_unit", '"furlongs"')) == \
        "gains.gain_unit: 'furlongs' is not one of 'rad', 'deg'"


def test_gain_unit_argument(tmp_path):
    assert error_of(tmp_path, CONTROL, gain_unit="furlongs") == "--gain-unit: 'furlongs' is not one of 'rad', 'deg'"


def test_wrong_type(tmp_path):
    assert error_of(tmp_path, set_key("sample_period_s", '"1 ms"')) == \
        "driver.sample_period_s: expected a number, got str '1 ms'"
    assert error_of(tmp_path, set_key("tau_max_nm", "[true, 400.0]")) == \
        "driver.tau_max_nm[0]: expected a number, got bool True"
    assert error_of(tmp_path, set_key("actuation_delay_periods", "1.0")) == \
        "driver.actuation_delay_periods: expected an integer in [0, 8], got float 1.0"


def test_wrong_shape(tmp_path):
    assert error_of(tmp_path, set_key("vel_bw_rad_s", "[200.0]")) == \
        "driver.vel_bw_rad_s: expected 2 numbers [joint 1, joint 2], got [200.0]"
    assert error_of(tmp_path, set_key("kp_printed", "1.3")) == \
        "gains.kp_printed: expected 2 numbers [joint 1, joint 2], got 1.3"


def test_unknown_key(tmp_path):
    assert error_of(tmp_path, add_key("driver", "tau_max = 3")) == \
        ("driver.tau_max: unknown field; allowed: sample_period_s, vel_bw_rad_s, tau_max_nm, "
         "actuation_delay_periods")
    assert error_of(tmp_path, add_key("gains", "ki_printed = [1.0, 1.0]")).startswith("gains.ki_printed: unknown field")


def test_unknown_section(tmp_path):
    assert error_of(tmp_path, CONTROL + "\n[limits]\nx = 1\n") == \
        "limits: unknown section; allowed: gains, driver, trajectory"


def test_missing_key_and_section(tmp_path):
    text = re.sub(r"(?m)^tau_max_nm.*\n", "", CONTROL)
    assert error_of(tmp_path, text) == "driver.tau_max_nm: missing"
    text = CONTROL.replace("[driver]", "[drivers]")
    assert error_of(tmp_path, text).startswith("drivers: unknown section")


def test_missing_file_and_bad_toml(tmp_path):
    with pytest.raises(ConfigError, match="parameter file not found"):
        load_joint_params(control_toml=tmp_path / "nope.toml")
    msg = error_of(tmp_path, CONTROL + "\n[[[\n")
    assert "not valid TOML" in msg


def test_bad_plant_file_is_a_config_error_too(tmp_path):
    plant = PLANT_TOML.read_text()
    p = tmp_path / "plant.toml"
    p.write_text(re.sub(r"(?m)^counts_per_rev\s*=.*$", "counts_per_rev = -5", plant))
    with pytest.raises(ConfigError) as ei:
        load_joint_params(plant_toml=p)
    assert "encoder.counts_per_rev" in str(ei.value) and "\n" not in str(ei.value)


# --- consistency with the firmware and the wire -------------------------------------------------

def test_host_ranges_are_the_firmware_ranges():
    ffi, lib = fw.load_library()
    lo, hi = ffi.new("int64_t *"), ffi.new("int64_t *")
    idx = {n: i for i, n in enumerate(fw.C_PARAM_FIELDS)}
    for name, value in (("kp_nm_per_rad", FW_GAIN_MAX), ("l_per_s", FW_L_MAX_PER_S),
                        ("ts_s", FW_TS_RANGE_S[1]), ("vel_bw_rad_s", FW_VEL_BW_MAX_RAD_S),
                        ("actuation_delay_periods", FW_MAX_DELAY)):
        lib.jfw_param_range(idx[name], lo, hi)
        assert hi[0] == round(value * 1e6), name
    lib.jfw_param_range(idx["ts_s"], lo, hi)
    assert lo[0] == round(FW_TS_RANGE_S[0] * 1e6)
    assert lib.JFW_MAX_DELAY == FW_MAX_DELAY
    sig = {s.name: s for s in wire.database().get_message_by_name("TORQUE").signals}
    assert sig["tau_cmd_nm"].maximum == WIRE_TAU_MAX_NM


def test_edge_values_the_host_accepts_the_firmware_accepts(tmp_path):
    text = CONTROL
    for k, v in (("vel_bw_rad_s", "[999.0, 0.001]"), ("observer_l_per_s", "[1000.0, 0.001]"),
                 ("tau_max_nm", "[400.0, 0.001]"), ("actuation_delay_periods", "8"),
                 ("kp_printed", "[2047.0, 0.0]"), ("kd_printed", "[0.0, 2047.0]"),
                 ("dob_l_per_s", "[1000.0, 0.0]"), ("dob_bw_rad_s", "[0.0, 0.0]")):
        text = set_key(k, v, text)
    params = load_joint_params(control_toml=write(tmp_path, text))
    assert len(params) == 2
    for p in params:
        fx = fw.FixedJointController(p)          # the firmware's own range check: jfw_configure
        assert fx.status == fx.lib.JFW_STATUS_READY
        assert fx.joint.cfg.delay == 8           # the edge value reached the configured block


def test_the_third_modes_stiffness_is_checked_against_the_gains_it_adds_to(tmp_path):
    """w_c adds J w_c^2 to Kp (J = 1 kg m^2 in Table II): with Kp at 2047 Nm/rad nothing is left
    (the firmware would refuse the block with 103), with Kp = 1.3 up to sqrt(2045.7) = 45.2 rad/s."""
    assert error_of(tmp_path, set_key("dob_bw_rad_s", "[20.0, 46.0]", CONTROL)) == (
        "gains.dob_bw_rad_s[1]: 46.0 is outside the allowed range [0, 45.2294] (rad/s; Kp + J w_c^2 and "
        "Kd + 2 J w_c <= 2047 per rad with J = 1)")
    text = set_key("kp_printed", "[2047.0, 1.3]", CONTROL)
    assert error_of(tmp_path, text).startswith("gains.dob_bw_rad_s[0]: 20.0 is outside the allowed range [0, 0]")
    load_joint_params(control_toml=write(tmp_path, set_key("dob_bw_rad_s", "[45.2, 45.2]", CONTROL)))


# --- command line ------------------------------------------------------------------------------------

def test_cli_rejects_an_unknown_gain_unit_naming_the_allowed_values():
    r = subprocess.run([sys.executable, "-m", "host", "run", "I.full", "--gain-unit", "furlongs"],
                       cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert r.returncode == 2
    err = [ln for ln in r.stderr.splitlines() if "error" in ln]
    assert len(err) == 1 and "--gain-unit" in err[0] and "'rad'" in err[0] and "'deg'" in err[0], r.stderr
    assert r.stdout == ""
