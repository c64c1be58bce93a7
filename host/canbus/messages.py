"""The typed messages of the flexjoint wire: one frozen dataclass per message of
firmware/dbc/flexjoint.dbc, field names = signal names (the E2E CRC is computed, never a field),
values physical (units in the names); the enums are the DBC's VAL_ tables (host/canbus/dbc.py).
Frame is what goes on the bus. No arithmetic here: ids are host/canbus/ids.py, the encoding
host/canbus/codec.py."""
from __future__ import annotations

import dataclasses
from typing import ClassVar, Union

from host.canbus import dbc

NmtCommand, DriverState, Mode = dbc.NmtCommand, dbc.DriverState, dbc.Mode
ParamOp, ParamStatus = dbc.ParamOp, dbc.ParamStatus


@dataclasses.dataclass(frozen=True)
class Nmt:
    DBC_NAME: ClassVar[str] = "NMT"
    PER_NODE: ClassVar[bool] = False
    nmt_command: NmtCommand
    nmt_node: int = 0                  # 0: every node (unauthenticated drives only)
    nmt_run_id: int = 0                # START: the run's id (host/canbus/auth.py fills it in)
    secoc_fresh: int = 0               # the authentication's (host/canbus/auth.py seals the frame)
    secoc_mac: int = 0


@dataclasses.dataclass(frozen=True)
class Sync:
    DBC_NAME: ClassVar[str] = "SYNC"
    PER_NODE: ClassVar[bool] = False
    cycle_index: int
    e2e_counter: int = 0


@dataclasses.dataclass(frozen=True)
class Emcy:
    DBC_NAME: ClassVar[str] = "EMCY"
    PER_NODE: ClassVar[bool] = True
    emcy_error_code: int
    emcy_state: DriverState
    emcy_detail: int = 0
    emcy_count: int = 0
    e2e_counter: int = 0
    secoc_fresh: int = 0
    secoc_mac: int = 0


@dataclasses.dataclass(frozen=True)
class Encoder:
    DBC_NAME: ClassVar[str] = "ENCODER"
    PER_NODE: ClassVar[bool] = True
    enc_count: int
    cycle_index_lo: int
    e2e_counter: int = 0


@dataclasses.dataclass(frozen=True)
class Setpoint:
    DBC_NAME: ClassVar[str] = "SETPOINT"
    PER_NODE: ClassVar[bool] = True
    pos_ref_rad: float
    vel_ref_rad_s: float
    tau_ff_nm: float
    mode: Mode
    cycle_index_lo: int
    e2e_counter: int = 0


@dataclasses.dataclass(frozen=True)
class Torque:
    DBC_NAME: ClassVar[str] = "TORQUE"
    PER_NODE: ClassVar[bool] = True
    tau_cmd_nm: float
    tau_obs_nm: float
    torsion_est_deg: float
    cycle_index_lo: int
    saturated: bool = False
    e2e_counter: int = 0


@dataclasses.dataclass(frozen=True)
class Telemetry:
    DBC_NAME: ClassVar[str] = "TELEMETRY"
    PER_NODE: ClassVar[bool] = True
    omega_est_rad_s: float
    deadline_misses: int
    step_time_max_us: int
    e2e_error_count: int
    rx_reject_count: int
    cycle_index_lo: int
    late_max_us: int = 0
    e2e_counter: int = 0


@dataclasses.dataclass(frozen=True)
class ParamRequest:
    DBC_NAME: ClassVar[str] = "PARAM_REQUEST"
    PER_NODE: ClassVar[bool] = True
    param_op: ParamOp
    param_index: int
    param_value_micro: int = 0       # value in its unit * 10^6 (jfw_param_set)
    param_seq: int = 0
    secoc_fresh: int = 0
    secoc_mac: int = 0


@dataclasses.dataclass(frozen=True)
class ParamResponse:
    DBC_NAME: ClassVar[str] = "PARAM_RESPONSE"
    PER_NODE: ClassVar[bool] = True
    param_op: ParamOp
    param_status: ParamStatus
    param_index: int
    param_value_micro: int           # value in its unit * 10^6 (jfw_param_get)
    param_seq: int = 0


@dataclasses.dataclass(frozen=True)
class Heartbeat:
    DBC_NAME: ClassVar[str] = "HEARTBEAT"
    PER_NODE: ClassVar[bool] = True
    hb_state: DriverState
    hb_error_code: int = 0
    hb_cycle_index: int = 0
    hb_param_crc32: int = 0          # CRC-32 of the held parameter block (host.control.params.block_crc32)
    e2e_counter: int = 0
    hb_uptime_s: int = 0             # s since the node's last boot (power-up, RESET_NODE); after the counter: appended
    secoc_session: int = 0           # the authentication's (issue 23): the drive's session,
    secoc_req_fresh: int = 0         # the last request freshness it accepted,
    secoc_fresh: int = 0             # this frame's freshness and MAC
    secoc_mac: int = 0


# Layout 2 (issue 13, firmware/dbc/README.md "Layout 2"): group messages, one frame per group of
# group_size() joints, each driver reading its slot (joint_fw --grouped; layout 1 is the default).
# The slot fields are flat (the DBC's signals); enc_slot/sp_slot read one slot. Its drivers
# answer TORQUE_SLIM and send TELEMETRY_STEP in place of TELEMETRY.

@dataclasses.dataclass(frozen=True)
class Cycle:
    DBC_NAME: ClassVar[str] = "CYCLE"
    PER_NODE: ClassVar[bool] = False
    cycle_index: int
    enc_valid: int = 0                 # bit s-1: slot s carries an encoder count
    sp_valid: int = 0                  # bit s-1: slot s carries setpoints
    enc_count_1: int = 0
    pos_ref_rad_1: float = 0.0
    tau_ff_nm_1: float = 0.0
    vel_ref_rad_s_1: float = 0.0
    mode_1: int = 0
    enc_count_2: int = 0
    pos_ref_rad_2: float = 0.0
    tau_ff_nm_2: float = 0.0
    vel_ref_rad_s_2: float = 0.0
    mode_2: int = 0
    enc_count_3: int = 0
    pos_ref_rad_3: float = 0.0
    tau_ff_nm_3: float = 0.0
    vel_ref_rad_s_3: float = 0.0
    mode_3: int = 0
    e2e_counter: int = 0
    secoc_mac: int = 0


@dataclasses.dataclass(frozen=True)
class TorqueSlim:
    DBC_NAME: ClassVar[str] = "TORQUE_SLIM"
    PER_NODE: ClassVar[bool] = True
    tau_cmd_nm: float
    cycle_index_lo: int                # k mod 2
    fault: bool = False
    e2e_counter: int = 0
    secoc_fresh_lo: int = 0            # the authentication's: the freshness's low 16 bits
    secoc_mac: int = 0


@dataclasses.dataclass(frozen=True)
class TelemetryStep(Telemetry):
    """Layout 2's TELEMETRY: TELEMETRY's signals and the step telemetry of step cycle_index_lo."""
    DBC_NAME: ClassVar[str] = "TELEMETRY_STEP"
    tau_obs_nm: float = 0.0
    torsion_est_deg: float = 0.0
    auth_fail_count: int = 0           # frames that failed their authentication since START (issue 23)


@dataclasses.dataclass(frozen=True)
class Trace:
    """On request (parameter trace_period_periods, issue 20): step cycle_index_lo's encoder count,
    torque command, torsion estimate, observer torque and reference, what an experiment or a live view records
    from the control bus in either layout."""
    DBC_NAME: ClassVar[str] = "TRACE"
    PER_NODE: ClassVar[bool] = True
    enc_count: int
    tau_cmd_nm: float
    cycle_index_lo: int
    e2e_counter: int = 0
    torsion_est_deg: float = 0.0       # the step's virtual-sensor torsion (issue 22)
    tau_obs_nm: float = 0.0            # the step's observer torque
    pos_ref_rad: float = 0.0           # the reference the step ran on


WireMessage = Union[Nmt, Sync, Emcy, Encoder, Setpoint, Torque, Telemetry, ParamRequest,
                    ParamResponse, Heartbeat, Cycle, TorqueSlim, TelemetryStep, Trace]
MESSAGE_TYPES: tuple[type, ...] = (Nmt, Sync, Emcy, Encoder, Setpoint, Torque, Telemetry,
                                   ParamRequest, ParamResponse, Heartbeat, Cycle, TorqueSlim, TelemetryStep,
                                   Trace)
GROUP_TYPES: frozenset[type] = frozenset((Cycle,))   # addressed by group, not node


@dataclasses.dataclass(frozen=True)
class Frame:
    """What goes on the bus: python-can's Message(arbitration_id=can_id, data=data, is_fd=is_fd,
    bitrate_switch=brs); host/canbus/canlog.py writes it as a candump line."""
    can_id: int
    data: bytes
    is_fd: bool
    brs: bool
