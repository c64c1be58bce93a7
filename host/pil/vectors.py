"""The vector stream of the PIL image (firmware/port/cortex-m4/pil_main.c documents it): cases
written as little-endian 32-bit words, the image's answers read back, nothing interpreted here.

Four kinds of case: CALIB (what one stamp tick is, in instructions, and what the measurement
itself costs), STEP (jfw_step per control period for n joints over a recorded input sequence),
BLOCK (one block of core/blocks.h on a list of argument tuples) and NODE (the node layer of one
driver on the frames and times it received in a recorded session, its outbox after each)."""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

MAGIC = 0x314C4950
KIND_STEP, KIND_BLOCK, KIND_CALIB, KIND_NODE = 1, 2, 3, 4
EV_BOOT, EV_RX, EV_PROCESS = 0, 1, 2         # pil_main.c PIL_EV_*
FRAME_DATA = 64                              # JFW_FRAME_MAX_DATA
FRAME_WORDS = 3 + FRAME_DATA // 4
CALIB_REPS = 1024                 # pil_main.c PIL_CALIB_REPS
TICKS_INVALID = 0xFFFFFFFF
STEP_IN_FIELDS = ("enc_count", "pos_ref_q24", "vel_ref_q22", "tau_ff_q16", "mode")
STEP_OUT_FIELDS = ("err", "tau_cmd_q16", "theta_q24", "omega_q22", "tau_obs_q16", "torsion_q28",
                   "saturated", "status", "vs_iterations")
STEP_OUT_WORDS = len(STEP_OUT_FIELDS) + 1     # + the ticks of the step

# pil_main.c BLOCK_SHAPES, by id: (name, input words, output words); the image echoes the shape
# of each block case, so a table that drifted from the C one fails the run, not a comparison
BLOCKS: dict[str, tuple[int, int, int]] = {
    "enc_theta_q40": (1, 1, 2), "pll": (2, 1, 2), "sigmoid_q30": (3, 1, 1),
    "stribeck_exp_q30": (4, 1, 1), "friction_q16": (5, 1, 1), "observer": (6, 2, 1),
    "alpha_q16": (7, 2, 2), "vs": (8, 1, 4), "control_law": (9, 7, 2), "q_log2_q24": (10, 3, 1),
    "q_exp2_q24": (11, 2, 2), "q_pow_abs_q30": (12, 2, 2), "q_sadd": (13, 2, 1), "q_ssub": (14, 2, 1),
    "q_smul": (15, 3, 1), "q_sabs": (16, 1, 1), "q_sneg": (17, 1, 1), "dob": (18, 4, 1),
    "q_pow15_abs_q30": (19, 1, 2), "q_recip_u32": (20, 1, 1), "q_udiv_u64_u32_soft": (21, 3, 1),
    "q_div_s64_32bit": (22, 4, 2),
}


class VectorFormatError(ValueError):
    """The image's answer does not have the shape of the cases sent."""


@dataclass
class CalibCase:
    n_loops: int = 100_000


@dataclass
class StepCase:
    """n_steps x n_joints inputs (int32 [n, nj, 5]) for joints configured with `params`
    (the int64 micro-unit blocks, one per joint), `reps` runs per measured step."""
    name: str
    params: list[list[int]]
    inputs: np.ndarray
    period_us: int
    reps: int = 1
    expected: np.ndarray | None = None     # the x86 outputs [n, nj, len(STEP_OUT_FIELDS)]
    config_err: list[int] = field(default_factory=list)


@dataclass
class BlockCase:
    """One block on n argument tuples (uint32 words [n, n_in]) with the config of `params`."""
    name: str
    block: str
    params: list[int]
    args: np.ndarray
    expected: np.ndarray | None = None     # the x86 outputs [n, n_out] (uint32 words)
    expected_cfg: np.ndarray | None = None  # the x86 jfw_config_t as words


Frame = tuple[int, bytes, bool]          # can_id, data, fd (as host.hil.virtual)


@dataclass
class NodeEvent:
    kind: int                      # EV_BOOT / EV_RX / EV_PROCESS
    now_us: int
    frame: Frame | None = None     # EV_RX: the frame received
    block: list[int] | None = None  # EV_BOOT: the block booted (micro-units)
    expected: list[Frame] = field(default_factory=list)    # the x86 node's outbox after it
    # with a board: what its encoder answered the x86 node in this event, in order (None: no
    # count), the cycle of each read, and each torque written (k, tau_cmd_q16)
    answers: list[int | None] = field(default_factory=list)
    expected_reads: list[int] = field(default_factory=list)
    expected_writes: list[tuple[int, int]] = field(default_factory=list)


NODE_BOARD, NODE_GROUPED, NODE_AUTH = 1, 2, 4    # pil_main.c PIL_NODE_* flags
MAX_BOARD_CALLS = 8                              # pil_main.c PIL_MAX_IO


@dataclass
class NodeCase:
    name: str
    node_id: int
    events: list[NodeEvent]
    board: bool = False            # the node reads its encoder and writes its torque on a board
    grouped: bool = False          # layout 2
    # the node authenticates (issue 23): its drive key, the cycle key, its first session
    keys: tuple[bytes, bytes, int] | None = None

    @property
    def flags(self) -> int:
        return ((NODE_BOARD if self.board else 0) | (NODE_GROUPED if self.grouped else 0)
                | (NODE_AUTH if self.keys is not None else 0))


@dataclass
class NodeResult:
    case: NodeCase
    init_err: int
    outboxes: list[list[Frame]]
    ticks: np.ndarray              # per event
    reads: list[list[int]] = field(default_factory=list)              # with a board, per event
    writes: list[list[tuple[int, int]]] = field(default_factory=list)


@dataclass
class CalibResult:
    n_loops: int
    loop_ticks: int
    empty_ticks: int

    @property
    def instructions_per_tick(self) -> float:
        """The loop is two instructions (subs, bne) per iteration."""
        return 2.0 * self.n_loops / self.loop_ticks

    @property
    def overhead_instructions(self) -> float:
        """One measured empty call (restore the state, call, return) in instructions."""
        return self.empty_ticks * self.instructions_per_tick / CALIB_REPS


@dataclass
class StepResult:
    case: StepCase
    config_err: list[int]
    outputs: np.ndarray          # [n, nj, len(STEP_OUT_FIELDS)] int64
    ticks: np.ndarray            # [n, nj] uint32 (TICKS_INVALID: the period overran)


@dataclass
class BlockResult:
    case: BlockCase
    load_err: int
    cfg_words: np.ndarray
    outputs: np.ndarray          # [n, n_out] uint32


Case = CalibCase | StepCase | BlockCase | NodeCase


def _frame_words(f: Frame) -> bytes:
    can_id, data, fd = f
    return _w(can_id, len(data), 1 if fd else 0) + bytes(data).ljust(FRAME_DATA, b"\0")


def _w(*v: int) -> bytes:
    return np.asarray(v, dtype="<u4").tobytes()


def _params(p: list[int]) -> bytes:
    return np.asarray(p, dtype="<i8").tobytes()


def encode(cases: list[Case]) -> bytes:
    out = [_w(MAGIC, len(cases))]
    for c in cases:
        if isinstance(c, CalibCase):
            out.append(_w(KIND_CALIB, c.n_loops))
        elif isinstance(c, NodeCase):
            out.append(_w(KIND_NODE, c.node_id, len(c.events), c.flags))
            if c.keys is not None:
                drive_key, cycle_key, seed = c.keys
                out.append(bytes(drive_key) + bytes(cycle_key) + _w(seed & 0xFFFFFFFF))
            for e in c.events:
                out.append(_w(e.kind) + np.asarray([e.now_us], dtype="<i8").tobytes())
                if c.board:
                    if len(e.answers) > MAX_BOARD_CALLS:
                        raise VectorFormatError(f"{c.name}: {len(e.answers)} encoder reads in one event")
                    out.append(_w(len(e.answers)) + b"".join(
                        _w(0, 0) if v is None else _w(1, v & 0xFFFFFFFF) for v in e.answers))
                if e.kind == EV_BOOT:
                    assert e.block is not None
                    out.append(_params(e.block))
                elif e.kind == EV_RX:
                    assert e.frame is not None
                    out.append(_frame_words(e.frame))
        elif isinstance(c, StepCase):
            n, nj, _ = c.inputs.shape
            out.append(_w(KIND_STEP, nj, n, c.reps, c.period_us))
            out += [_params(p) for p in c.params]
            out.append(np.asarray(c.inputs, dtype="<i8").astype("<i4").astype("<u4").tobytes())
        else:
            bid, n_in, _ = BLOCKS[c.block]
            if c.args.shape[1] != n_in:
                raise VectorFormatError(f"{c.name}: {c.block} takes {n_in} words, not {c.args.shape[1]}")
            out.append(_w(KIND_BLOCK, bid, c.args.shape[0]))
            out.append(_params(c.params))
            out.append(np.asarray(c.args, dtype="<u4").tobytes())
    return b"".join(out)


class _Reader:
    def __init__(self, data: bytes) -> None:
        if len(data) % 4:
            raise VectorFormatError(f"the answer is {len(data)} bytes, not whole words")
        self.w, self.i = np.frombuffer(data, dtype="<u4"), 0

    def take(self, n: int) -> np.ndarray:
        if self.i + n > len(self.w):
            raise VectorFormatError(f"the answer ends after {len(self.w)} words; {self.i + n} expected")
        v = self.w[self.i:self.i + n]
        self.i += n
        return v

    def expect(self, what: str, want: list[int]) -> None:
        got = [int(v) for v in self.take(len(want))]
        if got != want:
            raise VectorFormatError(f"{what}: header {got}, expected {want}")


Result = CalibResult | StepResult | BlockResult | NodeResult


def decode(cases: list[Case], data: bytes) -> list[Result]:
    r = _Reader(data)
    res: list[Result] = []
    for c in cases:
        if isinstance(c, NodeCase):
            r.expect(c.name, [KIND_NODE, c.node_id, len(c.events), c.flags])
            init_err = int(r.take(1)[0])
            boxes, ticks, reads, writes = [], [], [], []
            for _ in c.events:
                n_tx, t = (int(v) for v in r.take(2))
                ticks.append(t)
                box = []
                for _ in range(n_tx):
                    w = r.take(FRAME_WORDS)
                    box.append((int(w[0]), w[3:].tobytes()[:int(w[1])], bool(w[2])))
                boxes.append(box)
                if c.board:
                    reads.append([int(v) for v in r.take(int(r.take(1)[0]))])
                    n_wr = int(r.take(1)[0])
                    w = r.take(2 * n_wr).reshape(n_wr, 2)
                    # the cycle unsigned as the node's k, the torque a signed Q16
                    writes.append([(int(k), int(np.uint32(tau).view(np.int32))) for k, tau in w])
            res.append(NodeResult(c, init_err, boxes, np.asarray(ticks, dtype=np.uint32), reads, writes))
        elif isinstance(c, CalibCase):
            r.expect("calib", [KIND_CALIB, c.n_loops])
            loop, empty = (int(v) for v in r.take(2))
            res.append(CalibResult(c.n_loops, loop, empty))
        elif isinstance(c, StepCase):
            n, nj, _ = c.inputs.shape
            r.expect(c.name, [KIND_STEP, nj, n, c.reps])
            err = [int(v) for v in r.take(nj).astype(np.int32)]
            words = r.take(n * nj * STEP_OUT_WORDS).reshape(n, nj, STEP_OUT_WORDS)
            res.append(StepResult(c, err, words[:, :, :-1].astype(np.int32).astype(np.int64),
                                  words[:, :, -1].copy()))
        else:
            bid, n_in, n_out = BLOCKS[c.block]
            n = c.args.shape[0]
            r.expect(c.name, [KIND_BLOCK, bid, n, n_in, n_out])
            load_err, cfg_n = (int(v) for v in r.take(2))
            cfg = r.take(cfg_n).copy()
            res.append(BlockResult(c, load_err, cfg, r.take(n * n_out).reshape(n, n_out).copy()))
    if r.i != len(r.w):
        raise VectorFormatError(f"{len(r.w) - r.i} words after the last case")
    return res
