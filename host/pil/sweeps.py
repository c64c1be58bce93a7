"""Input signals of the block sweeps, one copy for the cffi block tests (tests/test_fw_blocks.py)
and the PIL's block vectors (host/pil/record.py), so the two run the core on the same inputs."""
from __future__ import annotations

import numpy as np


def omega_grid() -> np.ndarray:
    """Motor velocities, Q22: dense near 0 (the sigmoid's width is ~2/gamma = 4e-3 rad/s) and +-20 rad/s."""
    near = np.linspace(-0.03, 0.03, 6001)
    far = np.linspace(-20, 20, 8001)
    return np.unique(np.round(np.concatenate([near, far, [0.0]]) * 2**22).astype(np.int64))


def torque_history(seed: int, n: int, amp: float) -> np.ndarray:
    """n samples (1 ms) of four seeded sines, peak `amp` Nm: the virtual sensor's input torque."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) * 1e-3
    tau = np.zeros(n)
    for f in (0.3, 0.7, 1.9, 4.1):
        tau += rng.normal() * np.sin(2 * np.pi * f * t + rng.uniform(0, 6.3))
    return amp * tau / np.max(np.abs(tau))


# the 64-by-32 long division's corners (core/qmath.h q_udiv_u64_u32_soft): quotients at the ends of
# its two 16-bit digits, where the digit estimates need their corrections
DIVISION_QUOTIENTS = (0, 1, 0xFFFF, 0x10000, 0x10001, 0xFFFF0000, 0xFFFEFFFF, 0xFFFFFFFF)


def divisors(rng: np.random.Generator, n: int) -> list[int]:
    """32-bit divisors: the ends of the 16-bit digits and of 32 bits, then n of every bit length
    (log-uniform)."""
    edges = [1, 2, 3, 0xFFFF, 0x10000, 0x10001, 0x7FFFFFFF, 0x80000000, 0x80000001, 0xFFFFFFFE, 0xFFFFFFFF]
    return edges + [int(rng.integers(1 << (b - 1), (1 << b) - 1, endpoint=True)) for b in rng.integers(1, 33, n)]
