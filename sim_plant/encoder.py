"""Motor encoder: a floor quantizer, count = floor(theta_rad / (2 pi) * counts_per_rev)
(ARCHITECTURE.md; 14 bit per revolution = 16384 counts/rev, multi-turn signed count).

floor (not round) because that is what an incremental/absolute encoder reports: the index of the
code segment the shaft is in. So the count is biased by -1/2 count on average, and a controller
decoding count * 2 pi / counts_per_rev sees the lower edge of the segment.

The formula is evaluated exactly as written above (divide by 2 pi, then scale), the contract the
firmware tests rely on. In floating point, re-quantizing a decoded lower edge can land one count
low (fl(k * 2 pi / N) / (2 pi) * N may be k - ulp): never feed decoded angles back through
rad_to_count; the segment midpoints (k + 1/2) 2 pi / N round-trip exactly.
"""
from __future__ import annotations

import numpy as np
from numba import njit

TWO_PI = 2.0 * np.pi


def rad_to_count(theta_rad: np.ndarray | float, counts_per_rev: int) -> np.ndarray:
    """Quantize a motor angle to encoder counts (int64)."""
    return np.floor(np.asarray(theta_rad, dtype=np.float64) / TWO_PI * counts_per_rev).astype(np.int64)


def count_to_rad(counts: np.ndarray | int, counts_per_rev: int) -> np.ndarray:
    """Decode counts to the angle of the segment's lower edge, rad (the driver's step 1)."""
    return np.asarray(counts, dtype=np.float64) * (TWO_PI / counts_per_rev)


@njit(cache=True)
def rad_to_count_nb(theta_rad: float, counts_per_rev: float) -> np.int64:
    return np.int64(np.floor(theta_rad / TWO_PI * counts_per_rev))
