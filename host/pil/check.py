"""Bit for bit: the image's outputs against the x86 build's, and the first difference if any."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from host.pil.vectors import BLOCKS, STEP_OUT_FIELDS, BlockResult, Frame, NodeResult, StepResult


@dataclass(frozen=True)
class Difference:
    """Where the two builds first differ: the step (or call), the joint (-1 for a block), the
    field (or output word) and both values."""
    case: str
    step: int
    joint: int
    field: str
    pil: int
    x86: int

    def __str__(self) -> str:
        where = f"{'event' if 'node' in self.case else 'step'} {self.step}" + (
            f", joint {self.joint + 1}" if self.joint >= 0 else "")
        return f"{self.case}: first difference at {where}, {self.field}: Cortex-M4 {self.pil}, x86 {self.x86}"


@dataclass(frozen=True)
class CaseCheck:
    name: str
    kind: str                    # "step", "block" or "node"
    records: int                 # steps (x joints), calls or node events
    identical: int               # of them, the bit-identical ones
    first: Difference | None

    @property
    def ok(self) -> bool:
        return self.first is None and self.identical == self.records

    def as_dict(self) -> dict:
        return {"name": self.name, "kind": self.kind, "records": self.records, "identical": self.identical,
                "first_difference": str(self.first) if self.first else None}


def check_step(res: StepResult) -> CaseCheck:
    c = res.case
    assert c.expected is not None
    n, nj, nf = c.expected.shape
    name = c.name
    bad_cfg = [j for j, e in enumerate(res.config_err) if e != 0]
    if bad_cfg:
        j = bad_cfg[0]
        return CaseCheck(name, "step", n * nj, 0, Difference(name, -1, j, "jfw_configure", res.config_err[j], 0))
    diff = res.outputs != c.expected
    per_record = diff.any(axis=2)
    first = None
    if per_record.any():
        k, j = (int(v) for v in np.argwhere(per_record)[0])
        f = int(np.argmax(diff[k, j]))
        first = Difference(name, k, j, STEP_OUT_FIELDS[f], int(res.outputs[k, j, f]), int(c.expected[k, j, f]))
    return CaseCheck(name, "step", n * nj, int((~per_record).sum()), first)


def check_block(res: BlockResult) -> CaseCheck:
    c = res.case
    assert c.expected is not None and c.expected_cfg is not None
    n = len(c.expected)
    if res.load_err != 0:
        return CaseCheck(c.name, "block", n, 0, Difference(c.name, -1, -1, "jfw_params_load", res.load_err, 0))
    if len(res.cfg_words) != len(c.expected_cfg) or np.any(res.cfg_words != c.expected_cfg):
        w = int(np.argmax(res.cfg_words != c.expected_cfg)) if len(res.cfg_words) == len(c.expected_cfg) else -1
        return CaseCheck(c.name, "block", n, 0, Difference(
            c.name, -1, -1, f"jfw_config_t word {w}", int(res.cfg_words[w]) if w >= 0 else len(res.cfg_words),
            int(c.expected_cfg[w]) if w >= 0 else len(c.expected_cfg)))
    diff = res.outputs != c.expected
    per_call = diff.any(axis=1)
    first = None
    if per_call.any():
        k = int(np.argmax(per_call))
        f = int(np.argmax(diff[k]))
        first = Difference(c.name, k, -1, f"{c.block} output word {f} of {BLOCKS[c.block][2]} (args {c.args[k].tolist()})",
                           int(res.outputs[k, f]), int(c.expected[k, f]))
    return CaseCheck(c.name, "block", n, int((~per_call).sum()), first)


def _frame_diff(pil: Frame, x86: Frame) -> tuple[str, int, int]:
    for i, (name, a, b) in enumerate((("can_id", pil[0], x86[0]), ("len", len(pil[1]), len(x86[1])),
                                      ("fd", int(pil[2]), int(x86[2])))):
        if a != b:
            return name, a, b
    k = next(i for i, (a, b) in enumerate(zip(pil[1], x86[1])) if a != b)
    return f"data[{k}]", pil[1][k], x86[1][k]


def check_node(res: NodeResult) -> CaseCheck:
    c = res.case
    n = len(c.events)
    if res.init_err != 0:
        return CaseCheck(c.name, "node", n, 0, Difference(c.name, -1, -1, "jfw_node_init", res.init_err, 0))
    same_box = [box == e.expected for box, e in zip(res.outboxes, c.events)]
    # with a board its calls too: the cycle of every encoder read, every torque written
    same_io = [not c.board or (rd == e.expected_reads and wr == e.expected_writes)
               for e, rd, wr in zip(c.events, res.reads or [[]] * n, res.writes or [[]] * n)]
    same = [a and b for a, b in zip(same_box, same_io)]
    first = None
    if not all(same):
        k = same.index(False)
        box, exp = res.outboxes[k], c.events[k].expected
        if same_box[k]:
            e, rd, wr = c.events[k], res.reads[k], res.writes[k]
            what, a, b = (("encoder reads (cycles)", rd, e.expected_reads) if rd != e.expected_reads
                          else ("torques written (k, tau_cmd_q16)", wr, e.expected_writes))
            first = Difference(c.name, k, -1, what, a, b)
        elif len(box) != len(exp):
            first = Difference(c.name, k, -1, "frames in the outbox", len(box), len(exp))
        else:
            i = next(i for i, (a, b) in enumerate(zip(box, exp)) if a != b)
            name, a, b = _frame_diff(box[i], exp[i])
            first = Difference(c.name, k, -1, f"outbox frame {i} (id 0x{exp[i][0]:03X}) {name}", a, b)
    return CaseCheck(c.name, "node", n, sum(same), first)
