"""Where the project's files are: one place, so that moving a module moves no path."""
from __future__ import annotations

from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
FIRMWARE = REPO / "firmware"
FW_BUILD = FIRMWARE / "build"
FW_BIN = FW_BUILD / "linux"
JOINT_FW = FW_BIN / "joint_fw"
CAN_LOG = FW_BIN / "can_log"
PINGPONG = FW_BIN / "can_pingpong"
CAN_UDP_GATEWAY = FW_BIN / "can_udp_gateway"
DBC = FIRMWARE / "dbc" / "flexjoint.dbc"
IO_DBC = FIRMWARE / "dbc" / "plant_io.dbc"     # the plant I/O link, a bus of its own
PARAMS_DEF = FIRMWARE / "include" / "jfw_params.def"
ROBOTS = REPO / "sim_plant" / "robots"   # one folder per robot: robot.toml, its plant and control files
CONTROL_TOML = ROBOTS / "paper2link" / "control.toml"
PLANT_TOML = ROBOTS / "paper2link" / "plant.toml"
UML_INIT = REPO / "host" / "hil" / "uml" / "init.sh"
