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
