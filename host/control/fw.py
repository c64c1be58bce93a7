"""The fixed-point C core (firmware/) from Python, through cffi in ABI mode.

    from host.control.fw import FixedJointController
    ctl = FixedJointController(params)          # same interface as host.control.jointfw.JointController
    out = ctl.step(JointInputs(...))             # -> JointOutputs (floats, decoded from the Q formats)

Library selection: the `lib_path` argument, else $FLEXJOINT_FW_LIB, else firmware/build/libjointfw.so;
`sanitize=True` picks firmware/build/libjointfw_san.so (then python must run with ASan preloaded,
see `make -C firmware test-sanitize`). The cdef is firmware/build/jointfw_cdef.h, which the Makefile
preprocesses from include/jointfw.h and core/blocks.h, so it cannot drift from the headers.

Floats become integers only here, and never silently: NaN, inf and values outside a Q format's
int32 range raise (a NaN must not reach the core as some integer).
"""
from __future__ import annotations

import dataclasses
import functools
import math
import os
import re
from pathlib import Path
from typing import Callable

from cffi import FFI

from host.canbus.dbc import Mode
from host.control.jointfw import JointInputs, JointOutputs
from host.control.params import CONTROL_FIELDS_C, PARAM_TABLE, JointControlParams
from host.control.params import LIMIT_FIELDS as _LIMIT_FIELDS
from host.paths import FIRMWARE

FW_DIR = FIRMWARE
BUILD_DIR = FW_DIR / "build"
DEFAULT_LIB = BUILD_DIR / "libjointfw.so"
SANITIZE_LIB = BUILD_DIR / "libjointfw_san.so"
CDEF = BUILD_DIR / "jointfw_cdef.h"

PARAM_SCALE = 1_000_000

# Q formats of the signals at the seam (FIXED_POINT.md)
Q_ANGLE, Q_VEL, Q_TORQUE, Q_TORSION = 24, 22, 16, 28

# jfw_params_t's fields are the rows of jfw_params.def (host.control.params reads the same file):
# the control parameters (JointControlParams), then the limits and watchdog timeouts, which have
# defaults in the core and are set per controller through `limits=` (values in their units)
PARAM_FIELDS = list(CONTROL_FIELDS_C)
LIMIT_FIELDS = list(_LIMIT_FIELDS)
C_PARAM_FIELDS = [p.name for p in PARAM_TABLE]
# watchdog streams (jfw_stream_t), bit s of the arm mask
STREAM_SYNC, STREAM_ENCODER, STREAM_SETPOINT = 0, 1, 2


# --- errors: one class per range of jfw_err_t ----------------------------------------------------

class FirmwareError(Exception):
    """A jfw_err_t other than JFW_OK. `.code` is the C value."""

    def __init__(self, code: int, message: str):
        super().__init__(f"[{code}] {message}")
        self.code = code


class ParamError(FirmwareError):
    """1xx: a parameter was rejected; `.field` names it (None if no single field applies)."""

    def __init__(self, code: int, message: str, field: str | None = None):
        super().__init__(code, message)
        self.field = field


class InputError(FirmwareError, ValueError):
    """2xx: an input of the step (or a value that does not fit its Q format) was rejected."""


class RuntimeFault(FirmwareError):
    """3xx: the joint is not configured, or in fault."""


@functools.cache
def error_names() -> dict[int, str]:
    """jfw_err_t's members by value, as cffi parses them from jointfw.h (no copy of the enum here)."""
    ffi = FFI()
    ffi.cdef(_cdef_text())
    return dict(ffi.typeof("jfw_err_t").elements)


def error_for(code: int, detail: str = "", field: str | None = None) -> FirmwareError:
    name = error_names().get(code, "unknown error")
    msg = f"{name}{': ' + detail if detail else ''}"
    if 100 <= code < 200:
        return ParamError(code, msg, field)
    if 200 <= code < 300:
        return InputError(code, msg)
    if 300 <= code < 400:
        return RuntimeFault(code, msg)
    return FirmwareError(code, msg)


# --- float <-> fixed -------------------------------------------------------------------------------

INT32_MIN, INT32_MAX = -(1 << 31), (1 << 31) - 1


def to_fixed(value: float, frac: int, name: str, bits: int = 32) -> int:
    """round(value * 2^frac) as a signed `bits`-bit integer; NaN, inf and overflow raise InputError."""
    v = float(value)
    if not math.isfinite(v):
        raise InputError(204, f"{name} = {v} is not a finite number")
    q = round(v * (1 << frac)) if frac >= 0 else round(v / (1 << -frac))
    lo, hi = -(1 << (bits - 1)), (1 << (bits - 1)) - 1
    if not lo <= q <= hi:
        raise InputError(204, f"{name} = {v} outside Q{frac} int{bits} range "
                              f"[{lo / 2**frac:g}, {hi / 2**frac:g}]")
    return q


def from_fixed(q: int, frac: int) -> float:
    return q / float(1 << frac)


def to_micro(value: float, name: str) -> int:
    v = float(value)
    if not math.isfinite(v):
        raise ParamError(101, f"{name} = {v} is not a finite number", name)
    q = round(v * PARAM_SCALE)
    if not -(1 << 63) <= q < (1 << 63):
        raise ParamError(101, f"{name} = {v} does not fit int64 micro-units", name)
    return q


# --- the library ------------------------------------------------------------------------------------

_LIBS: dict[str, tuple[FFI, object]] = {}


def _cdef_text() -> str:
    if not CDEF.exists():
        raise FileNotFoundError(f"{CDEF} is missing: run `make -C firmware` first")
    defines = []
    for h in sorted((FW_DIR / "include").glob("*.h")):
        defines += re.findall(r"^#define\s+(JFW_[A-Z0-9_]+)\s+(\d+)\s*(?:/\*.*)?$", h.read_text(), re.M)
    return CDEF.read_text() + "\n" + "\n".join(f"#define {k} {v}" for k, v in defines) + "\n"


def load_library(lib_path: str | os.PathLike | None = None, sanitize: bool = False) -> tuple[FFI, object]:
    """(ffi, lib) for the chosen build, cached per path."""
    if lib_path is None:
        env = os.environ.get("FLEXJOINT_FW_LIB")
        lib_path = env if env else (SANITIZE_LIB if sanitize else DEFAULT_LIB)
    path = str(Path(lib_path).resolve())
    if path in _LIBS:
        return _LIBS[path]
    if not Path(path).exists():
        raise FileNotFoundError(f"firmware library {path} not found: run `make -C firmware`")
    ffi = FFI()
    ffi.cdef(_cdef_text())
    lib = ffi.dlopen(path)
    n = int(lib.JFW_N_PARAMS)
    names = [ffi.string(lib.jfw_param_name(i)).decode() for i in range(n)]
    if names != C_PARAM_FIELDS:
        raise RuntimeError(f"jfw_params_t order {names} != JointControlParams + limits {C_PARAM_FIELDS}")
    _LIBS[path] = (ffi, lib)
    return ffi, lib


def _lib_of(ffi: FFI):
    for f, lib in _LIBS.values():
        if f is ffi:
            return lib
    raise RuntimeError("params_to_c: this ffi does not belong to a library loaded by load_library")


def limit_defaults(lib_path=None, sanitize: bool = False) -> dict[str, float]:
    """The core's defaults of the limit and watchdog fields (jfw_param_default), in their units."""
    ffi, lib = load_library(lib_path, sanitize)
    v = ffi.new("int64_t *")
    out = {}
    for i, name in enumerate(C_PARAM_FIELDS):
        if lib.jfw_param_default(i, v):
            out[name] = v[0] / PARAM_SCALE
    return out


def params_to_c(ffi: FFI, params: JointControlParams, limits: dict[str, float] | None = None,
                node_mode: str | None = None):
    """JointControlParams (+ optional limit/watchdog overrides, units as the field names say) ->
    jfw_params_t (micro-units), the core's defaults for the limits not given; rejects NaN/inf
    and unknown limit names naming the field. `node_mode` ("lockstep" or "paced"): the defaults a
    driver node of that mode starts from instead (jfw_node_params_defaults: a paced node's
    watchdog is longer), i.e. the block such a driver holds after loading these values."""
    p = ffi.new("jfw_params_t *")
    lib = _lib_of(ffi)
    if node_mode is None:
        lib.jfw_params_defaults(p)
    else:
        cfg = ffi.new("jfw_node_config_t *", {"node_id": 1, "paced": 1 if node_mode == "paced" else 0,
                                              "period_us": max(1, round(params.ts_s * 1e6))})
        lib.jfw_node_params_defaults(cfg, p)
    for name in PARAM_FIELDS:
        setattr(p, name, to_micro(getattr(params, name), name))
    for name, value in (limits or {}).items():
        if name not in LIMIT_FIELDS:
            raise ParamError(104, f"{name}: not a limit field (one of {', '.join(LIMIT_FIELDS)})", name)
        setattr(p, name, to_micro(value, name))
    return p


@dataclasses.dataclass(frozen=True)
class NodeStorage:
    """A jfw_node_storage_t (firmware/include/jfw_node.h) whose store and load are Python
    callables: `struct` goes into jfw_node_config_t.storage; the object keeps the cffi callbacks
    alive, and must live as long as the node."""
    struct: object
    callbacks: tuple


def node_storage(ffi: FFI, lib, store: Callable, load: Callable) -> NodeStorage:
    """store(ctx, block, detail) and load(ctx, block, detail) as the node calls them (jfw_err_t
    returned, *detail set on failure). An exception inside one cannot cross the C call: it is
    printed by cffi and answered as a failed store (JFW_E_PARAM_STORE) or load (JFW_E_PARAM_FILE)."""
    callbacks = (
        ffi.callback("jfw_err_t(void *, const jfw_params_t *, uint32_t *)", store, error=int(lib.JFW_E_PARAM_STORE)),
        ffi.callback("jfw_err_t(void *, jfw_params_t *, uint32_t *)", load, error=int(lib.JFW_E_PARAM_FILE)))
    return NodeStorage(ffi.new("jfw_node_storage_t *", {"store": callbacks[0], "load": callbacks[1]}), callbacks)


@dataclasses.dataclass(frozen=True)
class NodeBoard:
    """A jfw_board_t (firmware/include/jfw_node.h) of Python callables: `struct` goes into
    jfw_node_config_t.board; the object keeps the cffi callbacks alive, and must live as long as
    the node."""
    struct: object
    callbacks: tuple


def node_board(ffi: FFI, encoder_read: Callable[[int], int | None], torque_write: Callable[[int, int], None]
               ) -> NodeBoard:
    """A drive's board for the node (jfw_node.h jfw_board_t): encoder_read(k) -> the count of
    cycle k or None (none for this cycle), torque_write(k, tau_cmd_q16). An exception inside one
    cannot cross the C call: cffi prints it, a read counts as no count."""
    def read(ctx, k, count) -> bool:
        c = encoder_read(int(k))
        if c is None:
            return False
        count[0] = int(c)
        return True

    callbacks = (ffi.callback("bool(void *, uint32_t, int32_t *)", read, error=False),
                 ffi.callback("void(void *, uint32_t, int32_t)", lambda ctx, k, tau: torque_write(int(k), int(tau))))
    return NodeBoard(ffi.new("jfw_board_t *", {"encoder_read": callbacks[0], "torque_write": callbacks[1]}),
                     callbacks)


def block_values(block) -> list[int]:
    """The micro-unit values of a jfw_params_t in index order."""
    return [int(getattr(block, name)) for name in C_PARAM_FIELDS]


def load_config(params: JointControlParams, lib_path=None, sanitize: bool = False,
                limits: dict[str, float] | None = None):
    """jfw_params_load on these parameters: the jfw_config_t the core will run with, or ParamError."""
    ffi, lib = load_library(lib_path, sanitize)
    cfg = ffi.new("jfw_config_t *")
    bad = ffi.new("int32_t *")
    err = lib.jfw_params_load(cfg, params_to_c(ffi, params, limits), bad)
    if err != 0:
        raise _param_error(ffi, lib, int(err), int(bad[0]))
    return cfg


def _param_error(ffi, lib, code: int, idx: int) -> ParamError:
    name = ffi.string(lib.jfw_param_name(idx)).decode() if idx >= 0 else None
    detail = "invalid parameter block"
    if name is not None:
        lo, hi = ffi.new("int64_t *"), ffi.new("int64_t *")
        lib.jfw_param_range(idx, lo, hi)
        detail = (f"field {idx} '{name}' rejected (allowed [{lo[0] / PARAM_SCALE:g}, "
                  f"{hi[0] / PARAM_SCALE:g}], plus the derived-constant checks)")
    err = error_for(code, detail, name)
    assert isinstance(err, ParamError)
    return err


def quantized_params(params: JointControlParams, lib_path=None, sanitize: bool = False) -> dict:
    """The parameter values the core actually uses, as floats (for double references in tests)."""
    c = load_config(params, lib_path, sanitize)
    return {
        "ts_s": c.ts_q36 / 2**36, "rad_per_count": c.rad_per_count_q48 / 2**48,
        "pll_g1": c.pll_g1_q30 / 2**30, "pll_g2": c.pll_g2_q16 / 2**16, "pll_kp": c.pll_kp_q16 / 2**16,
        "kp": c.kp_q20 / 2**20, "kd": c.kd_q20 / 2**20, "l": c.l_q16 / 2**16, "j": c.j_q24 / 2**24,
        "fc": c.fc_q16 / 2**16, "fs": c.fs_q16 / 2**16, "b": c.b_q16 / 2**16, "mu": c.mu_q24 / 2**24,
        "gamma": params.gamma_s_per_rad, "v": params.v_s_per_rad,
        "k1": c.k1_q16 / 2**16, "k3": c.k3_q12 / 2**12, "w": c.w_q24 / 2**24,
        "psi": c.psi_q16 / 2**16, "xi": c.xi_q16 / 2**16, "eta": c.eta_q24 / 2**24,
        "x_sat": c.x_sat_q28 / 2**28, "tau_max": c.tau_max_q16 / 2**16, "delay": c.delay,
        "count_max": c.count_max, "dob_l": c.dob_l_q16 / 2**16, "kp_dob": c.kp_dob_q20 / 2**20,
        "kd_dob": c.kd_dob_q20 / 2**20,
    }


class FixedJointController:
    """One joint on the C core: `.step(JointInputs) -> JointOutputs`, `.reset()`, like
    host.control.jointfw.JointController, so the two swap in the closed loop."""

    def __init__(self, params: JointControlParams, lib_path=None, sanitize: bool = False,
                 limits: dict[str, float] | None = None):
        self.params = params
        self.ffi, self.lib = load_library(lib_path, sanitize)
        self.joint = self.ffi.new("jfw_joint_t *")
        self._in = self.ffi.new("jfw_inputs_t *")
        self._out = self.ffi.new("jfw_outputs_t *")
        self.lib.jfw_init(self.joint)
        bad = self.ffi.new("int32_t *")
        err = self.lib.jfw_configure(self.joint, params_to_c(self.ffi, params, limits), bad)
        if err != 0:
            raise _param_error(self.ffi, self.lib, int(err), int(bad[0]))

    # watchdog (jointfw.h jfw_wd_*): the codes come back as ints, 0 = OK, 31x = the fault latched
    def wd_arm(self, stream_mask: int = 7) -> None:
        self._check(self.lib.jfw_wd_arm(self.joint, stream_mask))

    def wd_feed(self, stream: int) -> None:
        self._check(self.lib.jfw_wd_feed(self.joint, stream))

    def wd_tick(self) -> int:
        return int(self.lib.jfw_wd_tick(self.joint))

    def reset(self) -> None:
        self._check(self.lib.jfw_reset(self.joint))

    def fault(self, code: int) -> None:
        self.lib.jfw_fault(self.joint, code)

    def clear_fault(self) -> None:
        self._check(self.lib.jfw_clear_fault(self.joint))

    @property
    def status(self) -> int:
        return int(self.joint.status)

    def _check(self, err: int) -> None:
        if err != 0:
            raise error_for(int(err))

    def step_raw(self, enc_count: int, pos_ref_q24: int, vel_ref_q22: int, tau_ff_q16: int, mode: int):
        """One step on integer inputs; returns the jfw_outputs_t (its fields are the Q values)."""
        i = self._in
        i.enc_count, i.pos_ref_q24, i.vel_ref_q22, i.tau_ff_q16, i.mode = (
            enc_count, pos_ref_q24, vel_ref_q22, tau_ff_q16, mode)
        self._check(self.lib.jfw_step(self.joint, i, self._out))
        return self._out

    def step(self, inputs: JointInputs) -> JointOutputs:
        c = int(inputs.enc_count)
        if not INT32_MIN <= c <= INT32_MAX:
            raise InputError(203, f"enc_count = {c} outside int32")
        o = self.step_raw(c, to_fixed(inputs.pos_ref_rad, Q_ANGLE, "pos_ref_rad"),
                          to_fixed(inputs.vel_ref_rad_s, Q_VEL, "vel_ref_rad_s"),
                          to_fixed(inputs.tau_ff_nm, Q_TORQUE, "tau_ff_nm"), int(Mode(inputs.mode)))
        return JointOutputs(from_fixed(o.tau_cmd_q16, Q_TORQUE), from_fixed(o.theta_q24, Q_ANGLE),
                            from_fixed(o.omega_q22, Q_VEL), from_fixed(o.tau_obs_q16, Q_TORQUE),
                            from_fixed(o.torsion_q28, Q_TORSION), bool(o.saturated))
