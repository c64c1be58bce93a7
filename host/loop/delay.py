"""The actuation delay, the one delay line of the project (ARCHITECTURE.md, the timing of a
control period): the torque u_k a driver computes in period k is applied by the plant over
[t_(k+d), t_(k+d+1)], d = actuation_delay_periods, and 0 before the first command.

Every place that applies it runs this code: the Python loop (DelayLine, one push per period),
the compiled batch loop (delay_push inside its numba function), and whole recorded runs
(delayed: the benchmark's replay of a run's torques, the identification's pairing of a log's
commands with its encoder samples). The values are moved, never computed, so all of them are
bit for bit the same."""
from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True)
def delay_push(ring: np.ndarray, head: int, u: np.ndarray, applied: np.ndarray) -> int:
    """One period: `u` (a command per joint) goes into the ring of d + 1 rows, the command of d
    periods ago comes out into `applied` (0 in the first d periods); returns the next head."""
    rows = ring.shape[0]
    tail = (head + rows - 1) % rows
    for j in range(u.shape[0]):
        ring[tail, j] = u[j]
    for j in range(u.shape[0]):
        applied[j] = ring[head, j]
        ring[head, j] = 0.0
    return (head + 1) % rows


class DelayLine:
    """The delay line of a loop stepped from Python: push(u_k) returns the command to apply now."""

    def __init__(self, delay_periods: int, n_joints: int) -> None:
        if delay_periods < 0:
            raise ValueError(f"delay_periods: {delay_periods}; allowed: 0 or more")
        self._ring = np.zeros((delay_periods + 1, n_joints))
        self._head = 0

    def push(self, u: np.ndarray) -> np.ndarray:
        applied = np.empty(self._ring.shape[1])
        self._head = delay_push(self._ring, self._head, np.ascontiguousarray(u, dtype=np.float64), applied)
        return applied


@njit(cache=True)
def _delayed_nb(commands: np.ndarray, delay_periods: int, out: np.ndarray) -> None:
    ring = np.zeros((delay_periods + 1, commands.shape[1]))
    head = 0
    for k in range(commands.shape[0]):
        head = delay_push(ring, head, commands[k], out[k])


def delayed(commands: np.ndarray, delay_periods: int) -> np.ndarray:
    """A whole run's commands ([periods] or [periods, joints]) as the plant applies them."""
    c = np.ascontiguousarray(commands, dtype=np.float64)
    rows = c.reshape(c.shape[0], -1)
    if delay_periods < 0:
        raise ValueError(f"delay_periods: {delay_periods}; allowed: 0 or more")
    out = np.empty_like(rows)
    _delayed_nb(rows, delay_periods, out)
    return out.reshape(c.shape)


def compile_delay_line() -> None:
    """Compile (or load from numba's cache) the delay line's kernels for the types the loops pass,
    before a run whose first period must not pay for it (the HIL's SYNC watchdog)."""
    DelayLine(1, 1).push(np.zeros(1))
    delayed(np.zeros((2, 1)), 1)
