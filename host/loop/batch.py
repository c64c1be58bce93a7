"""The closed loop compiled for batch work: plant RK4, the C core per joint and the delay queue in
one numba function, calling the fixed-point core (the same libjointfw.so cffi loads) by address.

It is `host.loop.closed_loop.run_closed_loop` with `FixedJointController`, bit for bit (the test suite
compares every recorded signal), for any robot: the plant's own integrator (`rk4_steps_nb` on the
plant's `kernel_args`), the same encoder
quantizer (`rad_to_count_nb`, the formula of `rad_to_count`), the setpoints converted to the core's
Q formats exactly as `fw.to_fixed` does (round half to even of value * 2^frac, checked against
int32), the outputs decoded as `fw.from_fixed` does, and the timing of ARCHITECTURE.md: at t_k the
counts, the step, then [t_k, t_k+1] integrated with u_(k-d) (0 before any command exists).

What differs is where a fault goes: the Python loop raises (FirmwareError), the batch loop stops
at that period and returns its code, so a sweep books a driver fault as a result of the run.

    res = run_batch("II.FF+PD+VS", ff, setup.robot, setup.joints)   # -> BatchResult
    res.metrics(t_final_s)                                          # as RunResult.metrics
"""
from __future__ import annotations

import ctypes
import functools
import math
import os
import time
from dataclasses import dataclass, field
from pathlib import Path
from types import ModuleType

import numpy as np
from numba import njit

from host.control import fw
from host.control.feedforward import FeedForward
from host.control.params import JointControlParams
from host.errors import ConfigError
from host.loop.closed_loop import Setpoints, check_common_timing, setpoints_for
from host.loop.delay import delay_push
from sim_plant.encoder import rad_to_count_nb
from sim_plant.params import ParameterError
import sim_plant.plant
from sim_plant.plant import DEFAULT_DT_S, RAD2DEG, Plant, n_steps_of
from sim_plant.robot import Robot

# jfw_inputs_t as int32 words: enc_count, pos_ref_q24, vel_ref_q22, tau_ff_q16, mode (uint8 in the
# low byte of word 4, little-endian; the rest is padding). jfw_outputs_t: tau_cmd_q16, theta_q24,
# omega_q22, tau_obs_q16, torsion_q28, then saturated (byte 20) and status (byte 21).
_IN_WORDS, _OUT_WORDS = 5, 6
STOP_OK, STOP_NONFINITE, STOP_ENC_RANGE = 0, -1, -2      # stop codes besides the core's jfw_err_t
ENC_RANGE_ERR = 203                                       # JFW_E_INPUT_ENC_RANGE, as FixedJointController


def _check_layout(ffi) -> None:
    """The word layout above against the cffi-parsed header (so a change there fails loudly)."""
    want_in = {"enc_count": 0, "pos_ref_q24": 4, "vel_ref_q22": 8, "tau_ff_q16": 12, "mode": 16}
    want_out = {"tau_cmd_q16": 0, "theta_q24": 4, "omega_q22": 8, "tau_obs_q16": 12, "torsion_q28": 16,
                "saturated": 20, "status": 21}
    got_in = {k: ffi.offsetof("jfw_inputs_t", k) for k in want_in}
    got_out = {k: ffi.offsetof("jfw_outputs_t", k) for k in want_out}
    if got_in != want_in or got_out != want_out or ffi.sizeof("jfw_inputs_t") > 4 * _IN_WORDS \
            or ffi.sizeof("jfw_outputs_t") > 4 * _OUT_WORDS:
        raise RuntimeError(f"jfw_inputs_t/jfw_outputs_t layout changed: {got_in}, {got_out}")


def library_path(lib_path=None) -> str:
    """The library fw.load_library would pick (argument, $FLEXJOINT_FW_LIB, the default build)."""
    chosen = lib_path if lib_path is not None else (os.environ.get("FLEXJOINT_FW_LIB") or fw.DEFAULT_LIB)
    return str(Path(chosen).resolve())


@functools.cache
def _kernel(lib_path: str, kernels: ModuleType = sim_plant.plant):
    """The compiled loop for one library (compiled once per process: the C step's address is a
    constant of the machine code, so it is not cached on disk). `kernels`: the module whose
    rk4_steps_nb and joint_torques_nb the loop steps (sim_plant.plant; the bench passes the
    former 2-link kernel to time it in the same loop)."""
    rk4_steps_nb, joint_torques_nb = kernels.rk4_steps_nb, kernels.joint_torques_nb
    ffi, lib = fw.load_library(lib_path)
    _check_layout(ffi)
    addr = int(ffi.cast("uintptr_t", ffi.addressof(lib, "jfw_step")))
    proto = ctypes.CFUNCTYPE(ctypes.c_int32, ctypes.c_void_p, ctypes.c_void_p, ctypes.c_void_p)
    jfw_step = proto(addr)
    joint_size = ffi.sizeof("jfw_joint_t")

    @njit(nogil=True)
    def loop(links, pj, mount, y, dt, sub, cpr, delay, pos_q24, vel_q22, tff_q16, mode, joints, rec_q, rec_th,
             rec_counts, rec_u, rec_r, rec_d, rec_sat, rec_tau):
        n, nj = pos_q24.shape
        work = np.empty((7, 5 * nj))    # sim_plant.plant.new_work
        inp = np.zeros(_IN_WORDS, dtype=np.int32)
        out = np.zeros(_OUT_WORDS, dtype=np.int32)
        pending = np.zeros((delay + 1, nj))      # the delay line's ring (host/loop/delay.py)
        applied = np.zeros(nj)
        head = 0
        for k in range(n):
            for j in range(nj):
                rec_q[k, j] = y[j]
                rec_th[k, j] = y[2 * nj + j]
            joint_torques_nb(pj, y, nj, rec_tau[k])
            for j in range(nj):
                c = rad_to_count_nb(y[2 * nj + j], cpr)
                rec_counts[k, j] = c
                if c < -2147483648 or c > 2147483647:
                    return k, STOP_ENC_RANGE, j
                inp[0] = np.int32(c)
                inp[1] = pos_q24[k, j]
                inp[2] = vel_q22[k, j]
                inp[3] = tff_q16[k, j]
                inp[4] = mode
                err = jfw_step(joints[j * joint_size:].ctypes, inp.ctypes, out.ctypes)
                if err != 0:
                    return k, err, j
                rec_u[k, j] = out[0] / 65536.0
                rec_r[k, j] = out[3] / 65536.0
                rec_d[k, j] = out[4] / 268435456.0
                rec_sat[k, j] = out[5] & 0xFF
            # u_k goes in, u_(k-d) is applied over [t_k, t_k+1]
            head = delay_push(pending, head, rec_u[k], applied)
            if not rk4_steps_nb(links, pj, y, applied, dt, sub, mount, work):
                return k + 1, STOP_NONFINITE, -1
        return n, STOP_OK, -1

    return loop, ffi, lib, joint_size


def _fixed(a: np.ndarray, frac: int, name: str) -> np.ndarray:
    """fw.to_fixed on a whole array: round half to even of a * 2^frac (exact power-of-two scaling,
    as Python's round on the product), NaN, inf and int32 overflow rejected naming the signal."""
    q = np.rint(np.asarray(a, dtype=np.float64) * float(1 << frac))
    if not np.all(np.isfinite(q)) or q.min() < fw.INT32_MIN or q.max() > fw.INT32_MAX:
        bad = np.asarray(a).ravel()[np.argmax(~np.isfinite(q.ravel()) | (np.abs(q.ravel()) > fw.INT32_MAX))]
        raise fw.InputError(204, f"{name} = {bad} is not a finite number inside Q{frac} int32")
    return q.astype(np.int32)


@dataclass
class BatchResult:
    """One compiled run: the records up to `n_done` periods, and why it stopped.

    stop: 0 = ran to the end; a jfw_err_t (3xx: the driver of joint `stop_joint` faulted at period
    n_done, e.g. 331 a velocity beyond the limit); -1 = the plant state became non-finite;
    -2 = an encoder count outside int32 (203 in the Python loop)."""
    config: str
    t_s: np.ndarray
    q_ref_rad: np.ndarray
    q_rad: np.ndarray
    theta_rad: np.ndarray
    counts: np.ndarray
    joint_torque_nm: np.ndarray
    tau_cmd_nm: np.ndarray
    tau_obs_nm: np.ndarray
    torsion_est_deg: np.ndarray
    saturated: np.ndarray
    n_done: int
    stop: int
    stop_joint: int
    wall_s: float = 0.0
    extra: dict = field(default_factory=dict)

    @property
    def completed(self) -> bool:
        return self.stop == STOP_OK

    @property
    def link_error_deg(self) -> np.ndarray:
        return np.degrees(self.q_ref_rad[:self.n_done] - self.q_rad[:self.n_done])

    @property
    def torsion_deg(self) -> np.ndarray:
        k = self.n_done
        return (self.theta_rad[:k] - self.q_rad[:k]) * RAD2DEG

    def metrics(self, t_final_s: float) -> dict[str, list[float]]:
        """RunResult.metrics over the periods run (a stopped run: up to its stop)."""
        e = self.link_error_deg
        if e.shape[0] == 0:
            nan = [math.nan] * self.q_rad.shape[1]
            return {"rms_deg": nan, "max_deg": nan, "final_deg": nan}
        late = self.t_s[:self.n_done] > t_final_s
        final = np.abs(e[late]).mean(axis=0).tolist() if late.any() else [math.nan] * e.shape[1]
        return {"rms_deg": np.sqrt(np.mean(e**2, axis=0)).tolist(),
                "max_deg": np.abs(e).max(axis=0).tolist(), "final_deg": final}


def run_batch(config: str, ff: FeedForward, robot: Robot, joints: list[JointControlParams],
              *, setpoints: Setpoints | None = None, payload_kg: float = 0.0,
              limits: dict[str, float] | None = None, lib_path=None,
              plant_kernels: tuple[ModuleType, tuple] | None = None) -> BatchResult:
    """One configuration over the whole trajectory in the compiled loop on the fixed-point core;
    the same arguments (and the same records) as run_closed_loop with FixedJointController.
    payload_kg: a point mass at the last link's centre of mass, in the plant only (the model of
    the controllers does not know it). plant_kernels: (a module with sim_plant.plant's
    rk4_steps_nb and joint_torques_nb, its (links, pj, mount)) in place of the robot's Plant: how
    the bench times the former 2-link kernel in this same loop (host/sweep/bench.py)."""
    sp = setpoints if setpoints is not None else setpoints_for(config, ff)
    ts, delay = check_common_timing(joints)
    nj = robot.n_joints
    if len(joints) != nj or sp.pos_ref_rad.shape[1] != nj:
        raise ConfigError(f"joints: {robot.name} has {nj} joints, got {len(joints)} parameter sets and "
                          f"setpoints for {sp.pos_ref_rad.shape[1]}")
    try:
        plant = Plant(robot.with_payload(payload_kg), q0_rad=ff.q_r[0], dt_s=DEFAULT_DT_S)
    except ParameterError as e:
        raise ConfigError(str(e)) from None
    kernels, (links, pj, mount) = plant_kernels if plant_kernels is not None else (sim_plant.plant, plant.kernel_args)
    loop, ffi, lib, joint_size = _kernel(library_path(lib_path), kernels)
    bufs = np.zeros(nj * joint_size, dtype=np.uint8)
    bad = ffi.new("int32_t *")
    for j, jp in enumerate(joints):
        ptr = ffi.from_buffer("jfw_joint_t *", bufs[j * joint_size:(j + 1) * joint_size])
        lib.jfw_init(ptr)
        err = lib.jfw_configure(ptr, fw.params_to_c(ffi, jp, limits), bad)
        if err != 0:
            raise fw._param_error(ffi, lib, int(err), int(bad[0]))
    n = sp.pos_ref_rad.shape[0]
    sub = n_steps_of(ts, plant.dt_s)
    y = plant.state
    rec = {k: np.zeros((n, nj)) for k in ("q", "th", "u", "r", "d", "tau")}
    counts = np.zeros((n, nj), dtype=np.int64)
    sat = np.zeros((n, nj), dtype=np.uint8)
    pos = _fixed(sp.pos_ref_rad, fw.Q_ANGLE, "pos_ref_rad")
    vel = _fixed(sp.vel_ref_rad_s, fw.Q_VEL, "vel_ref_rad_s")
    tff = _fixed(sp.tau_ff_nm, fw.Q_TORQUE, "tau_ff_nm")
    t0 = time.perf_counter()
    k, stop, sj = loop(links, pj, mount, y, plant.dt_s, sub, float(robot.encoder.counts_per_rev), delay, pos, vel,
                       tff, int(sp.mode), bufs, rec["q"], rec["th"], counts, rec["u"], rec["r"], rec["d"], sat,
                       rec["tau"])
    wall = time.perf_counter() - t0
    return BatchResult(config=config, t_s=ff.t_s, q_ref_rad=ff.q_r, q_rad=rec["q"], theta_rad=rec["th"],
                       counts=counts, joint_torque_nm=rec["tau"], tau_cmd_nm=rec["u"], tau_obs_nm=rec["r"],
                       torsion_est_deg=rec["d"], saturated=sat, n_done=int(k), stop=int(stop),
                       stop_joint=int(sj), wall_s=wall)
