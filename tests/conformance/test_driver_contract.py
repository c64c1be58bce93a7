"""An independent client of joint_fw: the driver's contract on the bus, checked from the DBC and
the documents alone (firmware/dbc/flexjoint.dbc, firmware/dbc/README.md "Protocol",
firmware/include/jfw_params.def, firmware/include/jointfw.h). It imports python-can, cantools,
`cryptography` (AES-CMAC, for the authenticated bus) and the standard library, nothing of the
project's Python, so what it finds is what a third party
implementing a host would find.

It needs a CAN interface (FLEXJOINT_IFACE, default vcan0) and a built joint_fw. Where there is
no interface the suite's conftest deselects it (marker on_bus), and
`tests/test_conformance_on_bus.py` runs it inside a bus (User Mode Linux):
python -m pytest --noconftest tests/conformance
"""
from __future__ import annotations

import os
import re
import subprocess
import time
import zlib
from pathlib import Path

import can
import cantools
import pytest
from cryptography.hazmat.primitives.ciphers import algorithms
from cryptography.hazmat.primitives.cmac import CMAC

REPO = Path(__file__).resolve().parents[2]
DBC = cantools.database.load_file(str(REPO / "firmware" / "dbc" / "flexjoint.dbc"), strict=True)
JOINT_FW = REPO / "firmware" / "build" / "linux" / "joint_fw"
IFACE = os.environ.get("FLEXJOINT_IFACE", "vcan0")
# every test talks to a driver on IFACE; where there is none, tests/test_conformance_on_bus.py runs
# this file inside a bus (the suite's conftest deselects it here)
pytestmark = [pytest.mark.hil, pytest.mark.on_bus]
MSG = {m.name: m for m in DBC.messages}
CHOICE = {(m.name, s.name): {str(v): int(k) for k, v in (s.choices or {}).items()} for m in DBC.messages for s in m.signals}
STATE = CHOICE[("HEARTBEAT", "hb_state")]
NMT = CHOICE[("NMT", "nmt_command")]
OP = CHOICE[("PARAM_RESPONSE", "param_op")]
MODE = CHOICE[("SETPOINT", "mode")]
STATUS = CHOICE[("PARAM_RESPONSE", "param_status")]
ERR = {name: int(v) for name, v in re.findall(r"^\s*(JFW_(?:OK|E_[A-Z0-9_]+))\s*=\s*(\d+)",
                                               (REPO / "firmware" / "include" / "jointfw.h").read_text(), re.M)}


# --- the parameter table (jfw_params.def: one JFW_PARAM row per index) ---------------------------

def _micro(expr: str) -> int | None:
    expr = re.sub(r"(\d+)LL\b", r"\1", expr.strip())
    if expr == "JFW_NO_DEFAULT":
        return None
    max_delay = int(re.search(r"#define\s+JFW_MAX_DELAY\s+(\d+)", (REPO / "firmware" / "include" / "jointfw.h").read_text()).group(1))
    if not re.fullmatch(r"[\d\s+*()\-A-Z_]+", expr):
        raise ValueError(expr)
    return int(eval(expr, {"__builtins__": {}}, {"JFW_M": 1_000_000, "JFW_MAX_DELAY": max_delay}))


ROWS = []
for m in re.finditer(r"^\s*JFW_PARAM\((\w+),\s*\"([^\"]*)\",\s*([^,]+),\s*([^,]+),\s*([01]),\s*([^,]+),\s*\"([^\"]*)\"\)",
                     re.sub(r"/\*.*?\*/", "", (REPO / "firmware" / "include" / "jfw_params.def").read_text(), flags=re.S), re.M):
    ROWS.append({"name": m.group(1), "unit": m.group(2), "min": _micro(m.group(3)), "max": _micro(m.group(4)),
                 "default": _micro(m.group(6))})
INDEX = {r["name"]: i for i, r in enumerate(ROWS)}

# This client's own joint (a 1 kHz drive, Table II's values): what it writes over CAN.
MY_JOINT = {"ts_s": 0.001, "counts_per_rev": 16384, "kp_nm_per_rad": 1.3, "kd_nms_per_rad": 0.43, "l_per_s": 100,
            "j_kgm2": 1.0, "fc_nm": 10, "fs_nm": 5, "b_nms_per_rad": 1, "v_s_per_rad": 2, "mu": -2,
            "gamma_s_per_rad": 500, "k1_nm_per_deg": 300, "k3_nm_per_deg3": 50000, "w": 0.4, "psi": 300,
            "xi": 500, "eta": 1.5, "vel_bw_rad_s": 200, "tau_max_nm": 400, "actuation_delay_periods": 1,
            "dob_l_per_s": 100, "dob_bw_rad_s": 20}


def my_block(**override) -> list[int]:
    values = {**MY_JOINT, **override}
    return [round(values[r["name"]] * 1_000_000) if r["name"] in values else r["default"] for r in ROWS]


def block_crc(values: list[int]) -> int:
    """hb_param_crc32 as the DBC's comment defines it."""
    return zlib.crc32(b"".join(v.to_bytes(8, "little", signed=True) for v in values))


# --- the wire: CRC-8/SAE-J1850 and packing from the DBC -----------------------------------------

def crc8(data: bytes) -> int:
    crc = 0xFF
    for b in data:
        crc ^= b
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1D) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
    return crc ^ 0xFF


def e2e_crc(can_id: int, data: bytes) -> int:
    return crc8(bytes((can_id & 0xFF, (can_id >> 8) & 0xFF)) + bytes(data[1:]))


def is_fd(name: str) -> bool:
    return MSG[name].is_fd


def pack(name: str, can_id: int, **signals) -> bytes:
    m = MSG[name]
    values = {s.name: 0 for s in m.signals}
    values.update(signals)
    data = bytearray(m.encode(values, scaling=False, strict=False))
    if "e2e_crc8" in values:
        data[0] = e2e_crc(can_id, data)
    return bytes(data)


def unpack(name: str, data: bytes) -> dict:
    return MSG[name].decode(data, decode_choices=False, scaling=False)


def header_nibble_is_data(name: str) -> bool:
    """The E2E header's high nibble (byte 1, bits 12..15) is reserved, zero, unless the DBC puts a
    signal there (TORQUE_SLIM does)."""
    return any(s.start < 16 and s.start + s.length > 12 for s in MSG[name].signals if not s.name.startswith("e2e_"))


BASE = {name: MSG[name].frame_id for name in MSG}
NAME_OF_BASE = {v: k for k, v in BASE.items()}
# layout 2 (firmware/dbc/README.md "Layout 2"): group messages at the DBC's id + group - 1, node N
# in group (N - 1) / SLOTS + 1 at slot (N - 1) % SLOTS + 1, SLOTS = CYCLE's enc_count_s signals
GROUPED = ("CYCLE",)
SLOTS = sum(1 for s in MSG["CYCLE"].signals if s.name.startswith("enc_count_"))


def group_slot(node: int) -> tuple[int, int]:
    return (node - 1) // SLOTS + 1, (node - 1) % SLOTS + 1


def split(can_id: int) -> tuple[str | None, int]:
    if can_id in (BASE["NMT"], BASE["SYNC"]):
        return NAME_OF_BASE[can_id], 0
    return NAME_OF_BASE.get(can_id & 0x780), can_id & 0x7F


class Client:
    """The host: sends with its own E2E counters, books everything the node sends (checking its
    E2E header and counter continuity), waits for what it asks."""

    def __init__(self, bus: can.BusABC, node: int) -> None:
        self.bus, self.node = bus, node
        self.ctr: dict[str, int] = {}
        self.seq = 0
        self.state: int | None = None
        self.error = 0
        self.hb_crc: int | None = None
        self.emcy: list[dict] = []
        self.torques: list[dict] = []
        self.telemetry: dict | None = None
        self.bad_e2e: list[str] = []
        self.rx_ctr: dict[str, int] = {}
        self.hb: dict | None = None                  # the last HEARTBEAT's signals
        self.hb_data: bytes = b""
        # an authenticated client (firmware/dbc/README.md "Authentication"): seals what it sends
        # (name, can id, data) -> data
        self.sealer = None

    def send(self, name: str, fd: bool | None = None, length: int | None = None, corrupt: bool = False,
             reserved: int = 0, junk: bool = False, **signals) -> None:
        """One frame of `name`; a `junk` frame is not a frame of the stream: it takes the stream's
        next counter value without moving it on (as a masquerading sender's copy would)."""
        cid = BASE[name] + (0 if name in ("NMT", "SYNC") else
                            group_slot(self.node)[0] - 1 if name in GROUPED else self.node)
        if "e2e_counter" in {s.name for s in MSG[name].signals} and "e2e_counter" not in signals:
            c = self.ctr.get(name, 0)
            if not junk:
                self.ctr[name] = (c + 1) % 15
            signals["e2e_counter"] = c
        data = bytearray(pack(name, cid, **signals))
        if reserved:
            data[1] |= reserved << 4
            data[0] = e2e_crc(cid, data)
        if corrupt:
            data[0] ^= 0x5A
        if self.sealer is not None:
            data = bytearray(self.sealer(name, cid, bytes(data)))
        if length is not None:
            data = (data + bytes(64))[:length]
        fd = is_fd(name) if fd is None else fd
        self.bus.send(can.Message(arbitration_id=cid, data=bytes(data), is_extended_id=False, is_fd=fd,
                                  bitrate_switch=fd))

    def _book(self, m: can.Message) -> tuple[str | None, dict | None]:
        name, node = split(m.arbitration_id)
        if name is None or node != self.node or len(m.data) != MSG[name].length:
            return None, None
        data = bytes(m.data)
        sig = unpack(name, data)
        if "e2e_crc8" in sig:
            if data[0] != e2e_crc(m.arbitration_id, data) or (data[1] >> 4 and not header_nibble_is_data(name)):
                self.bad_e2e.append(name)
                return None, None
            last = self.rx_ctr.get(name)
            if last is not None and sig["e2e_counter"] != (last + 1) % 15:
                self.bad_e2e.append(f"{name} counter {last} -> {sig['e2e_counter']}")
            self.rx_ctr[name] = sig["e2e_counter"]
        if name == "HEARTBEAT":
            self.state, self.error, self.hb_crc = sig["hb_state"], sig["hb_error_code"], sig["hb_param_crc32"]
            self.hb, self.hb_data = sig, data
        elif name == "EMCY":
            self.emcy.append(sig)
        elif name in ("TORQUE", "TORQUE_SLIM"):
            self.torques.append(sig)
        elif name in ("TELEMETRY", "TELEMETRY_STEP"):
            self.telemetry = sig
        return name, sig

    def pump(self, timeout_s: float = 0.05, until=None) -> tuple[str | None, dict | None]:
        deadline = time.monotonic() + timeout_s
        while True:
            m = self.bus.recv(max(0.0, deadline - time.monotonic()))
            if m is None:
                return None, None
            got = self._book(m)
            if until is None or (got[0] is not None and until(*got)):
                return got
            if time.monotonic() > deadline:
                return None, None

    def wait(self, what, timeout_s: float = 5.0) -> None:
        deadline = time.monotonic() + timeout_s
        while not what():
            if time.monotonic() > deadline:
                raise AssertionError(f"node {self.node}: timed out; state {self.state}, error {self.error}, "
                                     f"EMCY {self.emcy[-3:]}")
            self.pump(0.05)

    def wait_state(self, state: str, timeout_s: float = 5.0) -> None:
        self.wait(lambda: self.state == STATE[state], timeout_s)

    def nmt(self, command: str) -> None:
        self.send("NMT", nmt_command=NMT[command], nmt_node=self.node)

    def param(self, op: str, index: int = 0, value: int = 0, **send_kw) -> dict:
        self.seq = (self.seq + 1) % 256
        seq = self.seq
        self.send("PARAM_REQUEST", param_op=OP[op] if op in OP else int(op), param_index=index,
                  param_value_micro=value, param_seq=seq, **send_kw)
        name, sig = self.pump(3.0, until=lambda n, s: n == "PARAM_RESPONSE")
        assert name == "PARAM_RESPONSE", f"no PARAM_RESPONSE to {op} {index}"
        return sig

    def write_block(self, values: list[int]) -> None:
        for i, v in enumerate(values):
            r = self.param("WRITE", i, v)
            assert (r["param_status"], r["param_value_micro"]) == (STATUS["OK"], v), (ROWS[i]["name"], r)

    def read_block(self) -> list[int]:
        out = []
        for i in range(len(ROWS)):
            r = self.param("READ", i)
            assert r["param_status"] == STATUS["OK"], r
            out.append(r["param_value_micro"])
        return out

    def cycle(self, k: int, enc: int = 0, pos: int = 0, vel: int = 0, tau: int = 0, mode: int = 0,
              skip: tuple[str, ...] = ()) -> dict | None:
        """One lockstep period; the TORQUE of cycle k (None if none came within 1 s)."""
        if "ENCODER" not in skip:
            self.send("ENCODER", enc_count=enc, cycle_index_lo=k & 0xFFFF)
        else:
            self.ctr["ENCODER"] = (self.ctr.get("ENCODER", 0) + 1) % 15      # lost, not withheld
        self.send("SETPOINT", pos_ref_rad=pos, vel_ref_rad_s=vel, tau_ff_nm=tau, mode=mode, cycle_index_lo=k & 0xFFFF)
        self.send("SYNC", cycle_index=k)
        name, sig = self.pump(1.0, until=lambda n, s: n == "TORQUE" and s["cycle_index_lo"] == (k & 0xFFFF))
        return sig


@pytest.fixture
def driver(tmp_path):
    """joint_fw node 9 out of the box (no parameter file) on IFACE, and a client bus."""
    if not JOINT_FW.exists():
        pytest.skip(f"{JOINT_FW} not built")
    try:
        bus = can.Bus(interface="socketcan", channel=IFACE, fd=True)
    except (OSError, can.CanError) as e:
        pytest.skip(f"no {IFACE}: {e}")
    procs = []

    def start(node: int = 9, params: Path | None = None, *extra: str) -> Client:
        # --no-auth: this client has no keys (the authenticated bus: tests/test_fw_node_auth.py,
        # tests/test_hil.py's authenticated run)
        argv = [str(JOINT_FW), "--iface", IFACE, "--node", str(node), "--no-auth",
                *(["--params", str(params)] if params else []), *extra]
        procs.append(subprocess.Popen(argv, stdin=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True))
        c = Client(bus, node)
        c.wait_state("PRE_OPERATIONAL")
        return c

    yield start
    for p in procs:
        p.terminate()
        assert p.wait(5) == 0, p.stderr.read()
    bus.shutdown()


def started(c: Client, **override) -> Client:
    c.write_block(my_block(**override))
    c.nmt("START")
    c.wait_state("OPERATIONAL")
    return c


# --- the contract ---------------------------------------------------------------------------------

def test_a_driver_out_of_the_box_holds_the_factory_block_and_refuses_to_start(driver):
    c = driver()
    values = c.read_block()
    assert values == [r["default"] if r["default"] is not None else 0 for r in ROWS]
    assert c.hb_crc == block_crc(values)
    c.nmt("START")
    c.wait(lambda: c.emcy)
    assert 100 <= c.emcy[-1]["emcy_error_code"] < 200 and c.emcy[-1]["emcy_state"] == STATE["PRE_OPERATIONAL"]
    c.pump(0.3)
    assert c.state == STATE["PRE_OPERATIONAL"]


def test_configured_over_can_it_shows_the_block_and_answers_every_sync_with_its_torque(driver):
    c = driver()
    block = my_block()
    c.write_block(block)
    c.wait(lambda: c.hb_crc == block_crc(block), 1.0)      # a changed block is reported at once
    c.nmt("START")
    c.wait_state("OPERATIONAL")
    for k in range(3000):
        tau = (k % 200 - 100) << 16
        t = c.cycle(k, tau=tau)
        assert t is not None, f"no TORQUE for cycle {k}"
        assert t["tau_cmd_nm"] == tau and t["saturated"] == 0       # FF_ONLY: u = tau_ff exactly
    assert not c.bad_e2e and not c.emcy


def test_the_sync_watchdog_starts_at_start_and_trips_at_its_default_in_wall_time(driver):
    c = started(driver())
    timeout_s = ROWS[INDEX["wd_sync_timeout_periods"]]["default"] / 1e6 * MY_JOINT["ts_s"]
    t0 = time.monotonic()
    c.wait(lambda: c.emcy, timeout_s + 2.0)
    assert c.emcy[-1]["emcy_error_code"] == ERR["JFW_E_WATCHDOG_SYNC"]
    assert time.monotonic() - t0 >= timeout_s * 0.9
    c.wait_state("FAULT")
    assert c.error == ERR["JFW_E_WATCHDOG_SYNC"]
    c.nmt("RESET_FAULT")
    c.wait_state("PRE_OPERATIONAL")


def test_a_driver_in_pre_operational_does_not_answer_sync(driver):
    c = driver()
    c.write_block(my_block())
    assert c.cycle(0) is None


def test_bad_frames_are_discarded_and_counted_and_bad_content_names_its_code(driver):
    c = started(driver())
    assert c.cycle(0) is not None
    c.send("SYNC", junk=True, length=6, cycle_index=1)         # wrong length
    c.send("SYNC", junk=True, fd=False, cycle_index=1)         # classic, the DBC says FD
    c.send("SYNC", junk=True, reserved=0x5, cycle_index=1)     # reserved bits of byte 1
    c.pump(0.2)
    assert c.cycle(1) is not None and not c.emcy               # discarded: the stream goes on
    c.send("ENCODER", enc_count=0, cycle_index_lo=2)
    c.send("SETPOINT", pos_ref_rad=0, vel_ref_rad_s=0, tau_ff_nm=0, mode=0, cycle_index_lo=2)
    c.send("SYNC", cycle_index=7)                               # a jump of the cycle index: not stepped on
    c.pump(0.3)
    assert [e["emcy_error_code"] for e in c.emcy] == [ERR["JFW_E_INPUT_SEQUENCE"]]
    # the rejected SYNC took its counter value: to the driver it is a lost frame of the sequence,
    # so the next SYNC in sequence is cycle 3 (the last accepted + 1 + the SYNCs the counter shows lost)
    assert c.cycle(3, vel=30 << 18) is not None                 # vel_ref beyond vel_max (20 rad/s): bridged
    c.pump(0.3)
    assert [e["emcy_error_code"] for e in c.emcy][-1] == ERR["JFW_E_INPUT_RANGE"]
    c.wait(lambda: c.telemetry is not None and c.telemetry["rx_reject_count"] >= 5, 1.0)
    assert c.state == STATE["OPERATIONAL"]


def test_parameter_requests_get_an_answer_for_every_mistake(driver):
    c = driver()
    assert c.param("READ", 250)["param_status"] == STATUS["UNKNOWN_INDEX"]
    row = ROWS[INDEX["tau_max_nm"]]
    assert c.param("WRITE", INDEX["tau_max_nm"], row["max"] + 1)["param_status"] == STATUS["OUT_OF_RANGE"]
    r = c.param("READ", 3, length=6)
    assert r["param_status"] == STATUS["BAD_REQUEST"]
    r = c.param(7, 3)                                            # no such op
    assert r["param_status"] == STATUS["BAD_REQUEST"] and r["param_op"] == 0
    started(c)
    assert c.param("WRITE", INDEX["tau_max_nm"], 300_000_000)["param_status"] == STATUS["WRONG_STATE"]


def test_written_values_are_volatile_until_stored_and_restore_defaults_is_the_factory_block(driver, tmp_path):
    pf = tmp_path / "my_joint.params"
    pf.write_text("".join(f"{name} {value}\n" for name, value in MY_JOINT.items()))
    c = driver(9, pf)
    kp = INDEX["kp_nm_per_rad"]
    assert c.param("READ", kp)["param_value_micro"] == 1_300_000
    c.param("WRITE", kp, 2_000_000)
    c.nmt("RESET_NODE")
    c.wait_state("BOOT")
    c.wait_state("PRE_OPERATIONAL")
    assert c.param("READ", kp)["param_value_micro"] == 1_300_000       # not stored: lost
    c.param("WRITE", kp, 2_000_000)
    assert c.param("STORE")["param_status"] == STATUS["OK"]
    c.nmt("RESET_NODE")
    c.wait_state("BOOT")
    c.wait_state("PRE_OPERATIONAL")
    assert c.param("READ", kp)["param_value_micro"] == 2_000_000       # stored: kept
    assert c.hb_crc == block_crc(my_block(kp_nm_per_rad=2.0))
    assert c.param("RESTORE_DEFAULTS")["param_status"] == STATUS["OK"]
    factory = [r["default"] if r["default"] is not None else 0 for r in ROWS]
    c.wait(lambda: c.hb_crc == block_crc(factory), 1.0)
    c.nmt("START")
    c.wait(lambda: c.emcy)
    assert c.state == STATE["PRE_OPERATIONAL"]


@pytest.mark.parametrize("policy,faults", [(0, True), (1, False)])
def test_invalid_sync_frames_beside_a_valid_stream_fault_only_under_safety_first(driver, policy, faults):
    c = started(driver(), e2e_policy=policy)
    for k in range(200):
        assert c.cycle(k) is not None
        if 50 <= k < 150:                                        # two junk SYNCs beside every genuine one
            c.send("SYNC", junk=True, corrupt=True, cycle_index=k + 1)
            c.send("SYNC", junk=True, corrupt=True, cycle_index=k + 1)
    c.pump(0.2)
    codes = [e["emcy_error_code"] for e in c.emcy]
    if faults:
        assert ERR["JFW_E_E2E_CRC"] in codes, codes
    else:
        assert codes == [] and c.state == STATE["OPERATIONAL"]
        c.wait(lambda: c.telemetry is not None and c.telemetry["e2e_error_count"] >= 200, 1.0)


@pytest.mark.parametrize("policy", [0, 1])
def test_a_genuine_two_frame_loss_faults_within_two_periods_under_either_policy(driver, policy):
    c = started(driver(), e2e_policy=policy)
    for k in range(100):
        t = c.cycle(k, skip=("ENCODER",) if k in (50, 51) else ())
        if c.emcy:
            break
    assert c.emcy and c.emcy[0]["emcy_error_code"] == ERR["JFW_E_E2E_COUNTER"], c.emcy
    assert k - 51 <= 2, k
    assert t is not None and t["tau_cmd_nm"] == 0


def test_heartbeat_and_emcy_carry_a_valid_e2e_header_with_consecutive_counters(driver):
    c = driver()
    c.nmt("START")                       # refused: an EMCY
    c.wait(lambda: c.emcy)
    c.nmt("START")                       # and another, to see the counter move on
    c.wait(lambda: len(c.emcy) == 2)
    c.wait(lambda: c.rx_ctr.get("HEARTBEAT") is not None, 1.0)
    assert c.emcy[1]["e2e_counter"] == (c.emcy[0]["e2e_counter"] + 1) % 15
    assert not c.bad_e2e


def test_a_junk_frame_that_passes_the_crc_beside_a_valid_stream_is_not_data_and_does_not_derail_it(driver):
    """Under availability (the default): a SYNC with a valid CRC and the stream's next counter but
    a wrong cycle_index, and an ENCODER with a valid CRC, an in-range count and another cycle's
    index, are discarded; the genuine frames of the same cycles are taken, every cycle is stepped."""
    c = started(driver())
    for k in range(20):
        assert c.cycle(k, enc=100) is not None
    c.send("SYNC", junk=True, cycle_index=0x12345678)             # the counter the genuine one will carry
    c.send("ENCODER", junk=True, enc_count=3000, cycle_index_lo=0xBEEF)
    for k in range(20, 60):
        t = c.cycle(k, enc=100)
        assert t is not None, f"cycle {k}: no TORQUE: the stream derailed"
    codes = [e["emcy_error_code"] for e in c.emcy]
    assert all(code < 300 for code in codes) and c.state == STATE["OPERATIONAL"], codes


def test_a_grouped_driver_steps_on_its_groups_cycle_with_its_slot_and_ignores_layout_1(driver):
    """joint_fw --grouped (layout 2): node 5 is slot 2 of group 2; the other slots carry other
    values, which it must not take; it answers TORQUE_SLIM; layout 1's SYNC is not its step's
    trigger."""
    c = started(driver(5, None, "--grouped"))
    _, slot = group_slot(5)
    others = [s for s in range(1, SLOTS + 1) if s != slot]
    for k in range(2000):
        tau = (k % 200 - 100) << 16
        sp = {f"tau_ff_nm_{s}": -tau for s in others}
        sp.update({f"tau_ff_nm_{slot}": tau, f"mode_{slot}": MODE["FF_ONLY"]})
        c.send("CYCLE", enc_valid=(1 << SLOTS) - 1, sp_valid=(1 << SLOTS) - 1, cycle_index=k,
               **{f"enc_count_{s}": 100 * s for s in range(1, SLOTS + 1)}, **sp)
        name, t = c.pump(1.0, until=lambda n, s: n == "TORQUE_SLIM" and s["cycle_index_lo"] == (k & 1))
        assert t is not None, f"no TORQUE_SLIM for cycle {k}"
        assert t["tau_cmd_nm"] == tau
    assert not [t for t in c.torques if "tau_obs_nm" in t]     # no layout 1 TORQUE
    n_torques = len(c.torques)
    c.send("SYNC", cycle_index=2000)
    c.pump(0.3)
    assert len(c.torques) == n_torques and not c.bad_e2e and not c.emcy


# --- what a client meets (issue 23, firmware/dbc/README.md "What a client meets") ----------------

def cycles_until(c, said, enc: int = 0, n_min: int = 150, n_max: int = 3000) -> None:
    """Cycles (the drive OPERATIONAL needs them: its SYNC watchdog) until a TELEMETRY_STEP says
    `said`, at least n_min of them: the one that comes first may have been sent before the drive
    took in what the test sent (the drive's 10 Hz is its own clock's, not the cycles')."""
    for k in range(n_max):
        assert c.cycle(k, enc=enc) is not None
        if k + 1 >= n_min and c.telemetry is not None and said(c.telemetry):
            return


def test_an_nmt_of_another_length_or_as_classic_can_is_ignored_and_counted(driver):
    c = started(driver())
    c.send("NMT", length=2, nmt_command=NMT["STOP"], nmt_node=c.node)       # NMT's length before issue 23
    c.send("NMT", fd=False, length=8, nmt_command=NMT["STOP"], nmt_node=c.node)
    cycles_until(c, lambda t: t["rx_reject_count"] >= 2, enc=100)
    assert c.state == STATE["OPERATIONAL"] and c.telemetry["rx_reject_count"] == 2


def test_a_host_whose_sync_index_runs_one_ahead_gets_205_then_320_at_the_fourth_sync(driver):
    c = started(driver())
    for k in range(3):
        assert c.cycle(k) is not None
    got = []
    for k in range(4, 8):                                                    # 3 expected
        c.send("ENCODER", enc_count=0, cycle_index_lo=k)
        c.send("SETPOINT", pos_ref_rad=0, vel_ref_rad_s=0, tau_ff_nm=0, mode=0, cycle_index_lo=k)
        c.send("SYNC", cycle_index=k)
        # well inside the SYNC watchdog's second (a faulted driver answers with torque 0)
        got.append(c.pump(0.2, until=lambda n, sig: n == "TORQUE")[1])
    assert got == [None] * 4
    c.wait(lambda: len(c.emcy) >= 2, 1.0)
    assert [e["emcy_error_code"] for e in c.emcy] == [ERR["JFW_E_INPUT_SEQUENCE"], ERR["JFW_E_E2E_COUNTER"]]
    assert c.emcy[0]["emcy_detail"] == 4


def test_an_observer_gain_beyond_one_per_period_is_refused_with_emcy_103(driver):
    c = driver()
    c.write_block(my_block())                                                # a block that loads, Ts 1 ms
    r = c.param("WRITE", INDEX["l_per_s"], 1_500 * 1_000_000)                # in its range, L Ts = 1.5
    assert r["param_status"] == STATUS["OUT_OF_RANGE"]
    c.wait(lambda: any(e["emcy_error_code"] == ERR["JFW_E_PARAM_DERIVED"] for e in c.emcy), 2.0)


def test_the_bad_input_counters_count_from_start(driver):
    c = started(driver())
    c.send("NMT", length=2, nmt_command=NMT["STOP"], nmt_node=c.node)
    cycles_until(c, lambda t: t["rx_reject_count"] >= 1)
    assert c.telemetry["rx_reject_count"] == 1
    c.nmt("STOP")
    c.wait_state("PRE_OPERATIONAL")
    c.nmt("START")
    c.wait_state("OPERATIONAL")
    c.telemetry = None
    cycles_until(c, lambda t: t["rx_reject_count"] == 0)       # one sent before the START may come first
    assert c.telemetry is not None and c.telemetry["rx_reject_count"] == 0


def test_the_boot_heartbeat_carries_the_crc_of_the_block_booted(driver, tmp_path):
    values = my_block()
    pf = tmp_path / "node.params"
    pf.write_text("".join(f"{r['name']} {v // 1_000_000}.{v % 1_000_000:06d}\n" if v >= 0 else
                          f"{r['name']} -{(-v) // 1_000_000}.{(-v) % 1_000_000:06d}\n"
                          for r, v in zip(ROWS, values)))
    c = Client(can.Bus(interface="socketcan", channel=IFACE, fd=True), 9)
    boot = []
    p = subprocess.Popen([str(JOINT_FW), "--iface", IFACE, "--node", "9", "--no-auth", "--params", str(pf)],
                         stdin=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    try:
        c.pump(3.0, until=lambda n, sig: n == "HEARTBEAT" and boot.append(sig) is None and sig["hb_state"] == STATE["BOOT"])
        assert boot and boot[0]["hb_state"] == STATE["BOOT"] and boot[0]["hb_param_crc32"] == block_crc(values)
    finally:
        p.terminate()
        p.wait(5)
        c.bus.shutdown()


def test_the_reserved_bits_of_a_cycle_are_ignored(driver):
    """CYCLE's bits 22..23 and the tail after its last slot are reserved, and a driver ignores them
    (unlike the E2E header's nibble): a frame with them set is stepped on."""
    c = started(driver(5, None, "--grouped"))
    _, slot = group_slot(5)
    cid = BASE["CYCLE"] + group_slot(5)[0] - 1
    tail = max(x.start + x.length for x in MSG["CYCLE"].signals if not x.name.startswith("secoc_"))
    for k in range(20):
        ctr = c.ctr.get("CYCLE", 0)
        c.ctr["CYCLE"] = (ctr + 1) % 15
        d = bytearray(pack("CYCLE", cid, e2e_counter=ctr, enc_valid=(1 << SLOTS) - 1, sp_valid=(1 << SLOTS) - 1,
                           cycle_index=k, **{f"enc_count_{slot}": 100, f"tau_ff_nm_{slot}": 1 << 16,
                                             f"mode_{slot}": MODE["FF_ONLY"]}))
        d[2] |= 0xC0                                   # bits 22, 23
        d[tail // 8] |= 0xFF << (tail % 8) & 0xFF      # the bits after the last slot in its byte
        d[0] = e2e_crc(cid, d)
        c.bus.send(can.Message(arbitration_id=cid, data=bytes(d), is_extended_id=False, is_fd=True, bitrate_switch=True))
        name, t = c.pump(1.0, until=lambda n, sig: n == "TORQUE_SLIM" and sig["cycle_index_lo"] == (k & 1))
        assert t is not None and t["tau_cmd_nm"] == 1 << 16, k
    assert not c.emcy


# --- the authenticated bus (issue 23, firmware/dbc/README.md "Authentication"), from the text alone ---

def cmac(key: bytes, msg: bytes) -> bytes:
    c = CMAC(algorithms.AES(key))
    c.update(msg)
    return c.finalize()


def mac(key: bytes, can_id: int, covered: bytes, fresh: int) -> bytes:
    """The first 4 bytes of AES-CMAC(key, id (2 bytes, big endian) || bytes || freshness (4, big endian))."""
    return cmac(key, can_id.to_bytes(2, "big") + covered + fresh.to_bytes(4, "big"))[:4]


def sealed(key: bytes, can_id: int, data: bytes, fresh: int, e2e: bool) -> bytes:
    """The MAC in the last 4 bytes, over bytes 1.. (E2E frames: byte 0, the CRC, computed after) or 0.."""
    n = len(data) - 4
    out = bytearray(data[:n] + mac(key, can_id, data[1 if e2e else 0:n], fresh))
    if e2e:
        out[0] = e2e_crc(can_id, out)
    return bytes(out)


def signal_byte(name: str, signal: str) -> int:
    return next(x.start for x in MSG[name].signals if x.name == signal) // 8


@pytest.fixture
def authed(tmp_path):
    """joint_fw node 4 (group 2, slot 1) with keys of this client's making, and the client that
    seals its requests with the drive's session key and its cycles with the run key."""
    drive_key, cycle_key = bytes(range(16)), bytes(range(100, 116))
    kf = tmp_path / "node4.keys"
    kf.write_text(f"drive_key = {drive_key.hex()}\ncycle_key = {cycle_key.hex()}\n")
    kf.chmod(0o600)
    bus = can.Bus(interface="socketcan", channel=IFACE, fd=True)
    p = subprocess.Popen([str(JOINT_FW), "--iface", IFACE, "--node", "4", "--grouped", "--keys", str(kf)],
                         stdin=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    c = Client(bus, 4)
    c.wait_state("PRE_OPERATIONAL")
    session = c.hb["secoc_session"]
    c.session_key = cmac(drive_key, b"FJ-S" + session.to_bytes(4, "big"))
    c.next_fresh = c.hb["secoc_req_fresh"] + 1
    c.run_id = 0x0BADCAFE
    c.run_key = cmac(cycle_key, b"FJ-R" + c.run_id.to_bytes(4, "big"))

    def seal(name: str, cid: int, data: bytes) -> bytes:
        if name in ("NMT", "PARAM_REQUEST"):
            fresh, c.next_fresh = c.next_fresh, c.next_fresh + 1
            d = bytearray(data)
            at = signal_byte(name, "secoc_fresh")
            d[at:at + 4] = fresh.to_bytes(4, "little")
            if name == "NMT" and d[0] == NMT["START"]:
                at = signal_byte("NMT", "nmt_run_id")
                d[at:at + 4] = c.run_id.to_bytes(4, "little")
            return sealed(c.session_key, cid, bytes(d), fresh, e2e=False)
        if name == "CYCLE":
            return sealed(c.run_key, cid, data, unpack("CYCLE", data)["cycle_index"], e2e=True)
        return data

    c.sealer = seal
    yield c
    p.terminate()
    assert p.wait(5) == 0, p.stderr.read()
    bus.shutdown()


def test_an_authenticated_driver_answers_only_frames_sealed_with_its_keys(authed):
    c = authed
    # its heartbeat verifies under the session key: the drive's own
    hb_id = BASE["HEARTBEAT"] + 4
    d = c.hb_data
    assert d[-4:] == mac(c.session_key, hb_id, d[1:-4], c.hb["secoc_fresh"])
    # a request without the key (the MAC zero): no answer, EMCY 206 naming it and the count
    c.sealer, seal = None, c.sealer
    c.send("PARAM_REQUEST", param_op=OP["READ"], param_index=0, param_seq=1, secoc_fresh=c.next_fresh)
    assert c.pump(0.5, until=lambda n, sig: n == "PARAM_RESPONSE") == (None, None)
    c.wait(lambda: c.emcy, 2.0)
    assert c.emcy[-1]["emcy_error_code"] == ERR["JFW_E_AUTH"]
    assert c.emcy[-1]["emcy_detail"] == ((BASE["PARAM_REQUEST"] + 4) << 16) | 1
    c.sealer = seal
    assert c.param("READ", INDEX["tau_max_nm"])["param_status"] == STATUS["OK"]
    started(c)
    # the cycles under the run key of this START; the answers under it too, with the step's k
    tq_id = BASE["TORQUE_SLIM"] + 4
    for k in range(200):
        c.send("CYCLE", enc_valid=1, sp_valid=1, cycle_index=k, enc_count_1=100, tau_ff_nm_1=(k % 50) << 16,
               mode_1=MODE["FF_ONLY"])
        m = None
        while m is None or m.arbitration_id != tq_id:
            m = c.bus.recv(1.0)
            assert m is not None, f"no TORQUE_SLIM for cycle {k}"
            c._book(m)
        d = bytes(m.data)
        assert d[-4:] == mac(c.run_key, tq_id, d[1:-4], k) and c.torques[-1]["tau_cmd_nm"] == (k % 50) << 16
    # a broadcast NMT is not taken from anyone: counted in TELEMETRY_STEP's auth_fail_count
    # (since START: the unsealed request before it is not in it)
    c.send("NMT", nmt_command=NMT["STOP"], nmt_node=0)
    # a TELEMETRY_STEP sent before the drive took the NMT in still says 0: the next ones say 1
    c.wait(lambda: c.telemetry is not None and c.telemetry["auth_fail_count"] >= 1, 2.0)
    assert c.state == STATE["OPERATIONAL"] and c.telemetry["auth_fail_count"] == 1
    assert not c.bad_e2e
