"""The command line a new user meets: help for every command, one-line errors for bad input."""
import re
import subprocess
import sys
from pathlib import Path

import pytest

from host.__main__ import COMMANDS

REPO = Path(__file__).resolve().parent.parent


def cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "host", *args], cwd=REPO, capture_output=True, text=True,
                          timeout=120)


@pytest.mark.parametrize("cmd", [[], ["figures"], ["run"], ["bench"], ["pil"], ["hil"], ["identify"], ["sweep"],
                                 ["drive"], ["drive", "params"], ["sim"]])
def test_every_command_has_help(cmd):
    r = cli(*cmd, "--help")
    assert r.returncode == 0, r.stderr
    assert f"usage: flexjoint {' '.join(cmd)}".rstrip() in r.stdout


def test_the_whole_help_lists_every_command():
    r = cli("--help")
    assert all(name in r.stdout for name in COMMANDS)


def test_the_console_script_is_the_same_cli():
    """`flexjoint` in .venv/bin (host/scripts/setup.sh writes it from pyproject.toml) runs host.__main__."""
    exe = Path(sys.executable).parent / "flexjoint"
    r = subprocess.run([str(exe), "drive", "--help"], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0 and "usage: flexjoint drive" in r.stdout


def _edited(tmp_path: Path, source: Path, old: str, new: str) -> Path:
    text = source.read_text()
    assert old in text
    out = tmp_path / source.name
    out.write_text(text.replace(old, new))
    return out


@pytest.mark.parametrize("kind, source, old, new, field, allowed", [
    ("control", REPO / "sim_plant/robots/paper2link/control.toml", "tau_max_nm = [400.0, 400.0]", "tau_max_nm = [400.0, -3.0]",
     "driver.tau_max_nm[1]", "(0, 400]"),
    ("plant", REPO / "sim_plant/robots/paper2link/plant.toml", "weight = [0.4, 0.4]", "weight = [0.4, 1.7]",
     "joint.weight[1]", "(0, 1]"),
    # in range for the plant, beyond what the fixed-point formats hold: refused before any start
    ("plant", REPO / "sim_plant/robots/paper2link/plant.toml", "k3_nm_per_deg3 = [50000.0, 50000.0]",
     "k3_nm_per_deg3 = [50000.0, 200000.0]", "joint.k3_nm_per_deg3[1]", "[0, 131071]"),
    ("control", REPO / "sim_plant/robots/paper2link/control.toml", "start_deg = [-90.0, 0.0]", 'start_deg = [-90.0, "x"]',
     "trajectory.start_deg[1]", "a number"),
    ("control", REPO / "sim_plant/robots/paper2link/control.toml", "t_end_s = 5.0", "t_end_s = 2.0",
     "trajectory.t_end_s", ">= t_return_end_s"),
])
def test_a_bad_parameter_file_gives_one_line_naming_the_field_and_range(tmp_path, kind, source, old, new,
                                                                        field, allowed):
    bad = _edited(tmp_path, source, old, new)
    r = cli("run", "I.full", f"--{kind}-params", str(bad))
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1, r.stderr
    assert field in lines[0] and allowed in lines[0]


def test_a_bad_command_line_value_names_the_allowed_values():
    r = cli("run", "I.full", "--gain-unit", "furlongs")
    assert r.returncode == 2
    assert re.search(r"--gain-unit.*furlongs.*'rad', 'deg'", r.stderr)
