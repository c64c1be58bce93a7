"""Writes the seed corpus of the parameter-file harness (firmware/fuzz/fuzz_param_file.c):
tests/fuzz/param_file/. The valid seed is the file the HIL rig gives joint_fw, written from the
project's TOML parameters; the others are the rejections tests/test_bus_joint_fw.py checks, so the
fuzzer starts at every error path. Rerun after a change of jfw_params_t or of the TOML files:
    .venv/bin/python tests/fuzz/gen_param_file_seeds.py"""
from __future__ import annotations

from pathlib import Path

from host.control.params import load_joint_params
from host.hil.params_file import params_file_text

OUT = Path(__file__).resolve().parent / "param_file"


def seeds() -> dict[str, str]:
    text = params_file_text(load_joint_params()[0])
    deg = params_file_text(load_joint_params(gain_unit="deg")[0])
    return {
        "valid_lockstep": text,
        "valid_deg_gains": deg,
        "equals_tabs_crlf": text.replace(" ", " = ", 3).replace("\n", "\r\n", 5).replace(" ", "\t", 2),
        "out_of_range": text.replace("tau_max_nm 400.000000", "tau_max_nm 40000.5"),
        "seven_decimals": text.replace("w 0.400000", "w 0.4000001"),
        "missing": text.replace("eta 1.500000\n", ""),
        "twice": text + "psi 1\n",
        "unknown": text + "nonsense 1\n",
        "limits_negative": text + "theta_min_rad -6.3\nvel_max_rad_s 1.5 # comment\n",
        "three_tokens": text + "psi 1 2\n",
    }


def main() -> None:
    OUT.mkdir(exist_ok=True)
    for name, body in seeds().items():
        (OUT / name).write_text(body)
    print(f"{len(seeds())} seeds in {OUT}")


if __name__ == "__main__":
    main()
