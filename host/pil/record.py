"""The x86 side of PIL: the vectors and what the x86 build answers to them.

Step vectors are recorded from the in-process fixed-point closed loop (host.loop.closed_loop with the C
core through cffi): every joint's integer inputs and outputs at every period, so the image replays
exactly what the x86 core saw. Node vectors are a lockstep session of the rig over a memory bus
with the drivers' node layer through cffi (host/hil/virtual.py): every frame and time each node
was given and its outbox after it. Block vectors are the cffi block tests' kinds of sweep (the same
grids, seeds and corners as tests/test_fw_blocks.py and tests/test_fw_qmath.py), evaluated by the
cffi library (libjointfw.so) the tests use."""
from __future__ import annotations

from dataclasses import replace
from typing import Callable

import numpy as np

from host.canbus import wire
from host.canbus.transport import MemoryBus
from host.canbus.wire import DriverState, NmtCommand
from host.control import fw
from host.control.params import JointControlParams
from host.errors import PilError
from host.hil.io_link import MemoryIoLink
from host.hil.session import NODES, RigSession, quantized_setpoints
from host.canbus.auth import HostAuth, Keyring
from host.hil.virtual import VirtualDriver, monotonic_us
from host.pil.sweeps import DIVISION_QUOTIENTS, divisors, omega_grid, torque_history
from host.pil.vectors import (BLOCKS, EV_BOOT, EV_PROCESS, EV_RX, STEP_OUT_FIELDS, BlockCase, Frame, NodeCase,
                              NodeEvent, StepCase)
from host.loop.closed_loop import run_closed_loop, setpoints_for
from host.loop.runs import StudySetup, feedforward_for


class RecordingController(fw.FixedJointController):
    """The C core through cffi, keeping every step's integer inputs and outputs."""

    def __init__(self, params: JointControlParams) -> None:
        super().__init__(params)
        self.inputs: list[tuple[int, int, int, int, int]] = []
        self.outputs: list[tuple[int, ...]] = []

    def step_raw(self, enc_count, pos_ref_q24, vel_ref_q22, tau_ff_q16, mode):
        self.inputs.append((enc_count, pos_ref_q24, vel_ref_q22, tau_ff_q16, mode))
        try:
            o = super().step_raw(enc_count, pos_ref_q24, vel_ref_q22, tau_ff_q16, mode)
            err = 0
        except fw.FirmwareError as e:
            o, err = self._out, e.code
            self.outputs.append((err,) + tuple(int(getattr(o, f)) for f in STEP_OUT_FIELDS[1:]))
            raise
        self.outputs.append((err,) + tuple(int(getattr(o, f)) for f in STEP_OUT_FIELDS[1:]))
        return o


def param_words(params: JointControlParams) -> list[int]:
    ffi, _ = fw.load_library()
    return fw.block_values(fw.params_to_c(ffi, params))


def record_steps(setup: StudySetup, config: str, name: str, n_steps: int | None = None,
                 reps: int = 1) -> StepCase:
    """The closed loop of `config` with the C core, recorded (the first n_steps periods, or all)."""
    ctrls: list[RecordingController] = []

    def factory(p: JointControlParams) -> RecordingController:
        c = RecordingController(p)
        ctrls.append(c)
        return c

    run_closed_loop(config, feedforward_for(setup), setup.robot, setup.joints, controller_factory=factory)
    n = len(ctrls[0].inputs) if n_steps is None else n_steps
    inputs = np.stack([np.asarray(c.inputs[:n], dtype=np.int64) for c in ctrls], axis=1)
    expected = np.stack([np.asarray(c.outputs[:n], dtype=np.int64) for c in ctrls], axis=1)
    return StepCase(name=name, params=[param_words(j) for j in setup.joints], inputs=inputs,
                    period_us=round(setup.ts_s * 1e6), reps=reps, expected=expected)


# --- the blocks, as the image calls them (pil_main.c call_block) ------------------------------------

def _u32(v: int) -> int:
    return int(v) & 0xFFFFFFFF


def _split64(v: int) -> tuple[int, int]:
    v = int(v) & 0xFFFFFFFFFFFFFFFF
    return v & 0xFFFFFFFF, v >> 32


def _s32(w: int) -> int:
    w = int(w) & 0xFFFFFFFF
    return w - (1 << 32) if w >> 31 else w


def _join64(lo: int, hi: int) -> int:
    v = (int(hi) << 32) | int(lo)
    return v - (1 << 64) if v >> 63 else v


BlockFn = Callable[[object, object, object, dict, list[int]], tuple[int, ...]]


def _pll(ffi, lib, cfg, s, w):
    pd = ffi.new("int32_t *")
    om = lib.jfw_pll_update(cfg, s["st"], lib.jfw_enc_theta_q40(cfg, _s32(w[0])), pd)
    s["st"].started = 1
    return _u32(om), _u32(pd[0])


def _observer(ffi, lib, cfg, s, w):
    st = s["st"]
    st.u_hist_q16[cfg.delay] = _s32(w[1])
    r = lib.jfw_observer_update(cfg, st, _s32(w[0]))
    st.started, st.omega_prev_q22, st.r_prev_q16 = 1, _s32(w[0]), r
    return (_u32(r),)


def _dob(ffi, lib, cfg, s, w):
    st = s["st"]
    st.u_hist_q16[cfg.delay], st.tff_hist_q16[cfg.delay] = _s32(w[2]), _s32(w[3])
    d = lib.jfw_dob_update(cfg, st, _s32(w[0]), _s32(w[1]))
    st.dob_prev_q16 = d
    return (_u32(d),)


def _vs(ffi, lib, cfg, s, w):
    it = ffi.new("uint8_t *")
    d = lib.jfw_vs_update_iter(cfg, s["x"], s["delta"], _s32(w[0]), it, ffi.NULL)
    return _u32(d), _u32(s["x"][0]), _u32(s["delta"][0]), int(it[0])


def _law(ffi, lib, cfg, s, w):
    sat = ffi.new("uint8_t *")
    u = lib.jfw_control_law(cfg, int(w[0]) & 0xFF, *(_s32(v) for v in w[1:7]), sat)
    return _u32(u), int(sat[0])


BLOCK_FNS: dict[str, BlockFn] = {
    "enc_theta_q40": lambda ffi, lib, cfg, s, w: _split64(lib.jfw_enc_theta_q40(cfg, _s32(w[0]))),
    "pll": _pll,
    "sigmoid_q30": lambda ffi, lib, cfg, s, w: (_u32(lib.jfw_sigmoid_q30(cfg, _s32(w[0]))),),
    "stribeck_exp_q30": lambda ffi, lib, cfg, s, w: (_u32(lib.jfw_stribeck_exp_q30(cfg, _s32(w[0]))),),
    "friction_q16": lambda ffi, lib, cfg, s, w: (_u32(lib.jfw_friction_q16(cfg, _s32(w[0]))),),
    "observer": _observer,
    "dob": _dob,
    "alpha_q16": lambda ffi, lib, cfg, s, w: _split64(lib.jfw_alpha_q16(cfg, _join64(w[0], w[1]))),
    "vs": _vs,
    "control_law": _law,
    "q_log2_q24": lambda ffi, lib, cfg, s, w: (_u32(lib.jfw_q_log2_q24((int(w[1]) << 32) | int(w[0]), int(w[2]))),),
    "q_exp2_q24": lambda ffi, lib, cfg, s, w: _split64(lib.jfw_q_exp2_q24(_s32(w[0]), int(w[1]))),
    "q_pow_abs_q30": lambda ffi, lib, cfg, s, w: _split64(lib.jfw_q_pow_abs_q30(_s32(w[0]), _s32(w[1]))),
    "q_pow15_abs_q30": lambda ffi, lib, cfg, s, w: _split64(lib.jfw_q_pow15_abs_q30(_s32(w[0]))),
    "q_recip_u32": lambda ffi, lib, cfg, s, w: (_u32(lib.jfw_q_recip_u32(int(w[0]))),),
    "q_udiv_u64_u32_soft": lambda ffi, lib, cfg, s, w: (_u32(lib.jfw_q_udiv_u64_u32_soft(
        (int(w[1]) << 32) | int(w[0]), int(w[2]))),),
    "q_div_s64_32bit": lambda ffi, lib, cfg, s, w: _split64(lib.jfw_q_div_s64_32bit(
        _join64(w[0], w[1]), _join64(w[2], w[3]))),
    "q_sadd": lambda ffi, lib, cfg, s, w: (_u32(lib.jfw_q_sadd(_s32(w[0]), _s32(w[1]))),),
    "q_ssub": lambda ffi, lib, cfg, s, w: (_u32(lib.jfw_q_ssub(_s32(w[0]), _s32(w[1]))),),
    "q_smul": lambda ffi, lib, cfg, s, w: (_u32(lib.jfw_q_smul(_s32(w[0]), _s32(w[1]), int(w[2]))),),
    "q_sabs": lambda ffi, lib, cfg, s, w: (_u32(lib.jfw_q_sabs(_s32(w[0]))),),
    "q_sneg": lambda ffi, lib, cfg, s, w: (_u32(lib.jfw_q_sneg(_s32(w[0]))),),
}


def block_case(name: str, block: str, params: JointControlParams, args) -> BlockCase:
    """The case with the x86 library's answers (outputs and the loaded jfw_config_t as words)."""
    ffi, lib = fw.load_library()
    a = np.asarray(args, dtype=np.int64)
    a = (a.reshape(len(a), -1) & 0xFFFFFFFF).astype(np.uint32)
    n_out = BLOCKS[block][2]
    cfg = ffi.new("jfw_config_t *")
    bad = ffi.new("int32_t *")
    words = param_words(params)
    blk = ffi.new("jfw_params_t *")
    for i, v in enumerate(words):
        lib.jfw_param_set(blk, i, v)
    lib.jfw_params_load(cfg, blk, bad)
    state = {"st": ffi.new("jfw_state_t *"), "x": ffi.new("int32_t *"), "delta": ffi.new("int32_t *")}
    fn = BLOCK_FNS[block]
    out = np.array([fn(ffi, lib, cfg, state, [int(v) for v in row]) for row in a], dtype=np.uint64)
    cfg_words = np.frombuffer(ffi.buffer(cfg), dtype="<u4").copy()
    return BlockCase(name=name, block=block, params=words, args=a, expected=out.reshape(len(a), n_out).astype(np.uint32),
                     expected_cfg=cfg_words)


def _i64_words(v: np.ndarray) -> np.ndarray:
    u = np.asarray(v, dtype=np.int64).astype(np.uint64)
    return np.stack([(u & 0xFFFFFFFF).astype(np.int64), (u >> np.uint64(32)).astype(np.int64)], axis=1)


def _division_args(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """The words of the 32-bit targets' divisions (qmath.h, issue 12 item 4, fifth round): n = q d
    + r with quotients at the ends of the long division's 16-bit digits and remainders 0, 1, d - 1
    (where its digit estimates are corrected), divisors of every bit length; and signed numerators
    over each way of q_div_s64_32bit (32-bit, long, the library's beyond 2^32 quotients or divisors)."""
    m32 = (1 << 32) - 1
    udiv, sdiv = [], []
    for d in divisors(rng, 120):
        for q in DIVISION_QUOTIENTS + (int(rng.integers(0, 1 << 32)),):
            for r in sorted({0, 1, d - 1, int(rng.integers(0, d))}):
                if r < d:
                    n = q * d + r
                    udiv.append((n & m32, n >> 32, d))
                    for num in (n >> 1, -(n >> 1)):
                        sdiv.append((num & m32, (num >> 32) & m32, d, 0))
    for den in ((1 << 32), (1 << 32) + 1, (1 << 62) + 3, (1 << 63) - 1, 5):
        for num in (0, 1, -1, (1 << 63) - 1, -(1 << 63) + 1, 1 << 40, -(1 << 40)):
            sdiv.append((num & m32, (num >> 32) & m32, den & m32, den >> 32))
    return np.array(udiv, dtype=np.int64), np.array(sdiv, dtype=np.int64)


def block_cases(p: JointControlParams, p_deg: JointControlParams, scale: float = 1.0) -> list[BlockCase]:
    """Every block on the cffi tests' sweeps; `scale` < 1 thins each sweep (the short case of
    make test), keeping its ends."""
    def thin(a: np.ndarray) -> np.ndarray:
        if scale >= 1.0 or len(a) < 8:
            return a
        idx = np.unique(np.linspace(0, len(a) - 1, max(8, int(len(a) * scale))).astype(int))
        return a[idx]

    def seq(n: int) -> int:           # stateful blocks: a shorter prefix, never a thinned sequence
        return max(50, int(n * min(scale, 1.0)))

    cfg = fw.load_config(p)
    i32 = (-(1 << 31), (1 << 31) - 1)
    rng = np.random.default_rng(12)
    counts = np.unique(np.concatenate([np.arange(-20000, 20001),
                                       np.linspace(-cfg.count_max, cfg.count_max, 20001).astype(np.int64)]))
    t = np.arange(4000) * 1e-3
    theta = np.sin(2 * np.pi * 0.5 * t) + 0.3 * np.sin(2 * np.pi * 3.0 * t)
    pll_counts = np.floor(theta / (2 * np.pi) * p.counts_per_rev).astype(np.int64)[:seq(4000)]
    t3 = np.arange(3000) * 1e-3
    om = np.round((2.0 * np.sin(2 * np.pi * 0.7 * t3) + 0.5 * np.sin(2 * np.pi * 5 * t3)) * 2**22).astype(np.int64)
    u_app = np.round((40 * np.sin(2 * np.pi * 0.3 * t3) + np.random.default_rng(3).normal(0, 5, 3000)) * 2**16)
    obs = np.stack([om, u_app.astype(np.int64)], axis=1)[:seq(3000)]
    # the disturbance observer (PD_VS_DOB): the same motion against a reference 50 ms ahead, the
    # feed-forward 5 Nm short of the torque, and the torques at the int32 corners at the end
    vr = np.round(2.0 * np.sin(2 * np.pi * 0.7 * (t3 + 0.05)) * 2**22).astype(np.int64)
    dob = np.stack([om, vr, u_app.astype(np.int64), u_app.astype(np.int64) - (5 << 16)], axis=1)[:seq(3000)]
    dob = np.concatenate([dob, [[i32[1], i32[0], i32[1], i32[0]]] * 3 + [[i32[0], i32[1], i32[0], i32[1]]] * 3])
    alpha_d = np.unique(np.round(np.linspace(-0.3, 0.3, 20001) * 2**28).astype(np.int64))
    alpha_d = np.concatenate([alpha_d, [-(1 << 30), 1 << 30]])     # beyond the +-2 deg clamp
    w = omega_grid()
    law = np.stack([rng.integers(0, 4, 3000), rng.integers(-(1 << 28), 1 << 28, 3000),
                    rng.integers(-(1 << 28), 1 << 28, 3000), rng.integers(-(1 << 26), 1 << 26, 3000),
                    rng.integers(-(1 << 26), 1 << 26, 3000), rng.integers(-(1 << 27), 1 << 27, 3000),
                    rng.integers(-(1 << 25), 1 << 25, 3000)], axis=1)
    corners = np.array([[m, 0, 0, 0, 0, 0, v] for m in (0, 1, 2, 3) for v in i32]
                       + [[2, i32[1], i32[0], i32[1], i32[0], i32[1], i32[1]],
                          [2, i32[0], i32[1], i32[0], i32[1], i32[0], i32[0]]], dtype=np.int64)
    law = np.concatenate([law, corners])
    logv = np.unique(np.round(np.logspace(0, 62, 20000, base=2.0)).astype(np.uint64))
    logv = np.concatenate([np.zeros(1, np.uint64), logv, rng.integers(1, 1 << 62, 500, dtype=np.uint64) * np.uint64(3)])
    log_args = np.stack([(logv & np.uint64(0xFFFFFFFF)).astype(np.int64),
                         (logv >> np.uint64(32)).astype(np.int64),
                         np.where(np.arange(len(logv)) % 2 == 0, 28, rng.integers(0, 63, len(logv)))], axis=1)
    y = np.unique(np.linspace(-24 * 2**24, 2**24 - 1, 40000).astype(np.int64))
    y = np.concatenate([y, [40 << 24, -(40 << 24), i32[0], 0]])
    exp_args = np.stack([y, np.where(np.arange(len(y)) % 3 == 0, 0, 30)], axis=1)
    px = np.unique(np.round(np.logspace(-20, 0, 5000, base=2.0) * 2**28).astype(np.int64))
    pow_args = np.concatenate([np.stack([s * px, np.full(len(px), round(eta * 2**24))], axis=1)
                               for eta in (0.5, 1.0, 1.5, 2.0) for s in (1, -1)])
    p15 = np.unique(np.concatenate([px, np.round(np.logspace(0, 31, 2000, base=2.0)).astype(np.int64) - 1]))
    pow15_args = np.concatenate([p15, -p15, [i32[0], i32[1], 0]])[:, None]
    rk = np.arange(1, 1 << 15, 16, dtype=np.int64) << 16
    recip_args = np.concatenate([(1 << 31) + rk - 1, (1 << 31) + rk, [1 << 31, (1 << 32) - 1, 0, 1],
                                 rng.integers(1 << 31, 1 << 32, 2000)])[:, None]
    edge = np.array([i32[0], i32[0] + 1, -1, 0, 1, i32[1] - 1, i32[1]], dtype=np.int64)
    udiv_args, sdiv_args = _division_args(rng)
    pairs = np.concatenate([np.stack(np.meshgrid(edge, edge), axis=-1).reshape(-1, 2),
                            rng.integers(*i32, (2000, 2), endpoint=True)])
    smul = np.concatenate([np.stack([pairs[:, 0], pairs[:, 1], np.full(len(pairs), s)], axis=1)
                           for s in (1, 16, 31, 62)])
    cases = [
        block_case("enc_theta_q40 (count sweep)", "enc_theta_q40", p, thin(counts)),
        block_case("pll (sine sequence)", "pll", p, pll_counts),
        block_case("sigmoid_q30 (omega grid)", "sigmoid_q30", p, thin(w)),
        block_case("friction_q16 (omega grid)", "friction_q16", p, thin(w)),
        block_case("observer (Euler sequence)", "observer", p, obs),
        block_case("dob (Euler sequence + corners)", "dob", p, dob),
        block_case("alpha_q16 (torsion sweep)", "alpha_q16", p, thin(_i64_words(alpha_d))),
        block_case("control_law (random + corners, gains per rad)", "control_law", p, thin(law)),
        block_case("control_law (random + corners, gains per deg)", "control_law", p_deg, thin(law)),
        block_case("q_log2_q24 (log sweep)", "q_log2_q24", p, thin(log_args)),
        block_case("q_exp2_q24 (sweep)", "q_exp2_q24", p, thin(exp_args)),
        block_case("q_pow_abs_q30 (eta 0.5..2)", "q_pow_abs_q30", p, thin(pow_args)),
        block_case("q_pow15_abs_q30 (both signs, the int32 range)", "q_pow15_abs_q30", p, thin(pow15_args)),
        block_case("q_recip_u32 (the seed's boundaries + random)", "q_recip_u32", p, thin(recip_args)),
        block_case("q_udiv_u64_u32_soft (digit ends, remainders 0, 1, d - 1)", "q_udiv_u64_u32_soft", p,
                   thin(udiv_args)),
        block_case("q_div_s64_32bit (each of its three ways, both signs)", "q_div_s64_32bit", p, thin(sdiv_args)),
        block_case("q_sadd (corners + random)", "q_sadd", p, thin(pairs)),
        block_case("q_ssub (corners + random)", "q_ssub", p, thin(pairs)),
        block_case("q_smul (corners + random)", "q_smul", p, thin(smul)),
        block_case("q_sabs", "q_sabs", p, thin(pairs[:, :1])),
        block_case("q_sneg", "q_sneg", p, thin(pairs[:, :1])),
    ]
    for mu in (-2.0, -1.0, 0.5, 2.0):
        cases.append(block_case(f"stribeck_exp_q30 (mu {mu})", "stribeck_exp_q30", replace(p, mu=mu), thin(w)))
    for v in (1e-3, 1000.0):          # mu = -2's reciprocal path: its shifts depend on V
        cases.append(block_case(f"stribeck_exp_q30 (mu -2, V {v:g})", "stribeck_exp_q30",
                                replace(p, mu=-2.0, v_s_per_rad=v), thin(w)))
    for seed, amp in ((0, 300.0), (1, 50.0), (2, 5.0), (3, 400.0)):
        tau = np.round(torque_history(seed, 4000, amp) * 2**16).astype(np.int64)[:seq(4000)]
        cases.append(block_case(f"vs (seed {seed}, {amp:g} Nm)", "vs", p, tau[:, None]))
    for eta, psi, xi in ((0.5, 300.0, 500.0), (1.0, 300.0, 500.0), (2.0, 300.0, 500.0), (1.5, 500.0, 300.0)):
        tau = np.round(torque_history(5, 4000, 300.0) * 2**16).astype(np.int64)[:seq(4000)]
        cases.append(block_case(f"vs (eta {eta}, psi {psi:g}, xi {xi:g})", "vs",
                                replace(p, eta=eta, psi=psi, xi=xi), tau[:, None]))
    return cases


# --- the node layer: one driver's events in a session over a memory bus ------------------------------

class RecordingDriver(VirtualDriver):
    """host.hil.virtual's driver (the node layer through cffi), keeping every call it makes into
    the node layer with its time, its frame and the outbox after it: the events of a PIL NODE case.
    Its clock: while OPERATIONAL the lockstep's own, one control period per SYNC received and 1 us
    per other call, so the run's timers (HEARTBEAT, TELEMETRY, the SYNC watchdog) go as on a bus at
    1 kHz whatever the build machine's load (a wall clock trips the SYNC watchdog when the machine
    is slow); before and after, the wall clock's progress (the host's configuration waits for
    HEARTBEATs in wall time)."""

    def __init__(self, node_id: int, params: JointControlParams | None = None, period_us: int = 1000,
                 board=None, grouped: bool = False, keys: Keyring | None = None, session_seed: int = 0) -> None:
        """board: the drive's board (host.hil.io_link's), whose every call is kept with the event
        it happened in; grouped: layout 2 (the step's trigger is the group's CYCLE)."""
        self.events: list[NodeEvent] = []
        self._now, self._period_us, self._wall = 1_000_000, period_us, monotonic_us()
        self._sync_id = wire.step_trigger_id(node_id, grouped)
        self._calls: tuple[list, list, list] = ([], [], [])     # answers, read cycles, writes
        self._inner = board
        super().__init__(node_id, params, clock_us=self._clock, storage=False, grouped=grouped,
                         board=None if board is None else self, keys=keys, session_seed=session_seed)

    # the board as the node layer calls it (VirtualDriver's board=): the recorded one's answers
    def encoder_read(self, k: int) -> int | None:
        v = self._inner.encoder_read(k)
        self._calls[0].append(v)
        self._calls[1].append(int(k))
        return v

    def torque_write(self, k: int, tau_cmd_q16: int) -> None:
        self._inner.torque_write(k, tau_cmd_q16)
        self._calls[2].append((int(k), int(tau_cmd_q16)))

    def _event(self, e: NodeEvent) -> None:
        e.answers, e.expected_reads, e.expected_writes = (list(c) for c in self._calls)
        for c in self._calls:
            c.clear()
        self.events.append(e)

    def _clock(self) -> int:
        wall = monotonic_us()
        operational = hasattr(self, "node") and self.state == DriverState.OPERATIONAL
        self._now += 1 if operational else max(1, wall - self._wall)
        self._wall = wall
        return self._now

    def _boot(self) -> None:
        super()._boot()
        self._event(NodeEvent(EV_BOOT, self._now, block=fw.block_values(self.stored)))

    def on_frame(self, can_id: int, data: bytes, fd: bool) -> list[Frame]:
        if can_id == self._sync_id:
            self._now += self._period_us - 1
        out = super().on_frame(can_id, data, fd)
        # no storage here (storage=False): a request stays pending, and the image has none either
        if self.lib.jfw_node_store_requested(self.node):
            raise PilError("a recorded session asked for PARAM STORE: the PIL image has no storage")
        if self.lib.jfw_node_reset_requested(self.node):
            raise PilError("a recorded session reset the node: the PIL image has no parameter file")
        self._event(NodeEvent(EV_RX, self._now, frame=(can_id, bytes(data), bool(fd)), expected=list(out)))
        return out

    def poll(self) -> list[Frame]:
        out = super().poll()
        self._event(NodeEvent(EV_PROCESS, self._now, expected=list(out)))
        return out


# the authenticated session's keys: fixed, so that a PIL run replays the same frames (they are a
# test's, never a robot's)
PIL_KEYS = Keyring(bytes(range(16)), {n: bytes([n]) * 16 for n in range(1, 8)})
PIL_SESSION_SEED = 0x5E55_0001


def record_nodes(setup: StudySetup, config: str, cycles: int | None = None,
                 robot_bus: bool = False, authenticated: bool = False) -> list[NodeCase]:
    """A lockstep session over a memory bus (host/hil/session.py, as tests/test_rig_protocol.py
    runs it): boot, configuration over CAN, START, `cycles` periods of `config` (all: None), STOP;
    one NODE case per driver. `robot_bus`: as `make hil` runs it, layout 2 with each drive's
    encoder and torque on its board (the plant I/O link in memory), every board call recorded;
    else layout 1 with the encoder over CAN. `authenticated` (robot_bus only): the drives and the
    host authenticate the bus (issue 23) with PIL_KEYS."""
    keys = PIL_KEYS if authenticated and robot_bus else None
    ff = feedforward_for(setup)
    bus = MemoryBus()
    link = MemoryIoLink() if robot_bus else None
    drivers = [RecordingDriver(n, period_us=round(setup.ts_s * 1e6), board=None if link is None else link.board(n),
                               grouped=robot_bus, keys=keys, session_seed=PIL_SESSION_SEED)
               for n in NODES[:len(setup.joints)]]
    for d in drivers:
        bus.attach(d)
    session = RigSession(setup, bus.endpoint, NODES, progress=lambda s: None, grouped=robot_bus, io_link=link,
                         auth=None if keys is None else HostAuth(keys, run_id=0x0123_4567))
    session.configure()
    session.nmt(NmtCommand.START, DriverState.OPERATIONAL)
    session.run(config, ff, quantized_setpoints(setpoints_for(config, ff)), "lockstep", cycles=cycles)
    faulted = [d.node_id for d in drivers if d.state == DriverState.FAULT or d.node.joint.last_error != 0]
    if faulted:
        raise PilError(f"the recorded {config} session faulted node(s) {faulted}: not a run to replay")
    session.nmt(NmtCommand.STOP, DriverState.PRE_OPERATIONAL)
    where = " on the robot's bus (layout 2, encoder and torque on the board)" if robot_bus else ""
    where += ", authenticated" if keys is not None else ""
    return [NodeCase(f"node {d.node_id}, {config} session{where}", d.node_id, d.events, board=robot_bus,
                     grouped=robot_bus,
                     keys=None if keys is None else (keys.drive_keys[d.node_id], keys.cycle_key, PIL_SESSION_SEED))
            for d in drivers]
