"""The C^4 link reference trajectory of Fig. 6.

Section V describes it only in words: q_r(0) = [-90, 0] deg, [0, 90] deg held from t = 1.1 s to
1.6 s, back to [-90, 0] deg at t = 3.2 s, both joints with the same shape. The figure is not
available, so the segment timing is a parameter (sim_plant/robots/paper2link/control.toml, [trajectory]).

Each transition uses the degree-9 polynomial s(u) whose first four derivatives vanish at u = 0
and u = 1, so q_r is C^4 at the junctions, as eq. (7) needs q_r^(4).
"""
from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from host.errors import ConfigError
from host.paths import CONTROL_TOML


# s(u) = 126u^5 - 420u^6 + 540u^7 - 315u^8 + 70u^9: the unique degree-9 rise from 0 to 1 with
# zero derivatives of order 1..4 at both ends.
_S = np.polynomial.Polynomial([0, 0, 0, 0, 0, 126, -420, 540, -315, 70])
_S_DERIVS = [_S.deriv(k) for k in range(5)]


@dataclass(frozen=True)
class TrajectoryParams:
    start_deg: tuple[float, ...] = (-90.0, 0.0)
    via_deg: tuple[float, ...] = (0.0, 90.0)
    t_rise_start_s: float = 0.0
    t_rise_end_s: float = 1.1
    t_hold_end_s: float = 1.6
    t_return_end_s: float = 3.2
    t_end_s: float = 5.0

    def __post_init__(self) -> None:
        times = [self.t_rise_start_s, self.t_rise_end_s, self.t_hold_end_s, self.t_return_end_s]
        if not all(a < b for a, b in zip(times, times[1:])) or self.t_rise_start_s < 0:
            raise ConfigError(
                "trajectory: need 0 <= t_rise_start_s < t_rise_end_s < t_hold_end_s < t_return_end_s"
                f" (got {times})")
        if len(self.start_deg) != len(self.via_deg) or not self.start_deg:
            raise ConfigError(f"trajectory: start_deg and via_deg need one number per joint each "
                              f"(got {len(self.start_deg)} and {len(self.via_deg)})")
        if self.t_end_s < self.t_return_end_s:
            raise ConfigError(f"trajectory.t_end_s: {self.t_end_s} is outside the allowed range "
                              f">= t_return_end_s = {self.t_return_end_s}")


def _number(key: str, v: object) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(float(v)):
        raise ConfigError(f"trajectory.{key}: expected a number, got {v!r}")
    return float(v)


def load_trajectory_params(path: str | Path | None = None, n_joints: int = 2) -> TrajectoryParams:
    """[trajectory] of control.toml (n_joints numbers in start_deg, via_deg: the Fig. 6 shape per
    joint); ConfigError in one line naming the key for anything off."""
    path = Path(path or CONTROL_TOML)
    try:
        with open(path, "rb") as fh:
            section = tomllib.load(fh).get("trajectory", {})
    except (OSError, tomllib.TOMLDecodeError) as e:
        raise ConfigError(f"{path}: {e}") from None
    fields = TrajectoryParams.__dataclass_fields__
    unknown = set(section) - set(fields)
    if unknown:
        raise ConfigError(f"trajectory: unknown field(s) {sorted(unknown)}; allowed: {sorted(fields)}")
    kw: dict[str, object] = {}
    for key, v in section.items():
        if key in ("start_deg", "via_deg"):
            if not isinstance(v, list) or len(v) != n_joints:
                what = "[joint 1, joint 2]" if n_joints == 2 else "one per joint"
                raise ConfigError(f"trajectory.{key}: expected {n_joints} numbers {what}, got {v!r}")
            kw[key] = tuple(_number(f"{key}[{i}]", x) for i, x in enumerate(v))
        else:
            kw[key] = _number(key, v)
    if n_joints != 2 and not {"start_deg", "via_deg"} <= set(kw):
        raise ConfigError("trajectory: start_deg and via_deg are required for a robot other than the paper's arm")
    return TrajectoryParams(**kw)  # type: ignore[arg-type]


class Trajectory:
    """q_r(t) and its derivatives up to order 4, in rad, for every joint (as many as start_deg)."""

    def __init__(self, params: TrajectoryParams | None = None) -> None:
        self.p = params or TrajectoryParams()
        self._q0 = np.radians(np.asarray(self.p.start_deg, dtype=float))
        self._q1 = np.radians(np.asarray(self.p.via_deg, dtype=float))

    @property
    def t_end_s(self) -> float:
        return self.p.t_end_s

    def derivatives(self, t_s: np.ndarray | float, order: int = 4) -> np.ndarray:
        """Array [order+1, len(t), joints]: q_r, dq_r, ..., q_r^(order) in rad, rad/s, ..."""
        t = np.atleast_1d(np.asarray(t_s, dtype=float))
        out = np.zeros((order + 1, t.size, self._q0.size))
        p = self.p
        rise_T = p.t_rise_end_s - p.t_rise_start_s
        ret_T = p.t_return_end_s - p.t_hold_end_s
        span = self._q1 - self._q0
        out[0] = self._q0
        up = (t >= p.t_rise_start_s) & (t < p.t_rise_end_s)
        hold = (t >= p.t_rise_end_s) & (t < p.t_hold_end_s)
        down = (t >= p.t_hold_end_s) & (t < p.t_return_end_s)
        out[0][hold] = self._q1
        for mask, t0, T, sign, base in ((up, p.t_rise_start_s, rise_T, 1.0, self._q0),
                                        (down, p.t_hold_end_s, ret_T, -1.0, self._q1)):
            if not mask.any():
                continue
            u = (t[mask] - t0) / T
            for k in range(order + 1):
                dk = _S_DERIVS[k](u) / T**k
                out[k][mask] = (base if k == 0 else 0.0) + sign * np.outer(dk, span)
        return out

    def sample(self, ts_s: float) -> tuple[np.ndarray, np.ndarray]:
        """Sample times t_k = k*Ts over [0, t_end] and the derivatives at them."""
        n = int(round(self.p.t_end_s / ts_s)) + 1
        t = np.arange(n) * ts_s
        return t, self.derivatives(t)


@dataclass(frozen=True)
class SineParams:
    """q_r = start + amplitude (1 - cos(2 pi f t)) / 2 per joint over `periods` whole periods."""
    start_deg: tuple[float, ...]
    amplitude_deg: float = 10.0
    frequency_hz: float = 0.5
    periods: int = 2

    def __post_init__(self) -> None:
        if not (self.frequency_hz > 0 and self.periods >= 1 and math.isfinite(self.amplitude_deg)):
            raise ConfigError(f"sine trajectory: need frequency_hz > 0, periods >= 1, a finite amplitude (got {self})")

    @property
    def t_end_s(self) -> float:
        return self.periods / self.frequency_hz


class SineTrajectory:
    """A raised cosine about the start pose: at rest at t = 0 and at every whole period, so run in a
    loop it is smooth from one pass to the next (C^inf); only the first start from rest steps the
    acceleration, by amplitude (2 pi f)^2 / 2 (0.86 rad/s^2 at the defaults). The interface of
    Trajectory (p.start_deg, t_end_s, derivatives, sample): what compute_feedforward needs."""

    def __init__(self, params: SineParams) -> None:
        self.p = params
        self._q0 = np.radians(np.asarray(params.start_deg, dtype=float))

    @property
    def t_end_s(self) -> float:
        return self.p.t_end_s

    def derivatives(self, t_s: np.ndarray | float, order: int = 4) -> np.ndarray:
        t = np.atleast_1d(np.asarray(t_s, dtype=float))
        w = 2.0 * math.pi * self.p.frequency_hz
        a = math.radians(self.p.amplitude_deg) / 2.0
        out = np.zeros((order + 1, t.size, self._q0.size))
        out[0] = self._q0 + a
        for k in range(order + 1):
            # d^k/dt^k of -a cos(w t) = -a w^k cos(w t + k pi / 2)
            out[k] += (-a * w**k * np.cos(w * t + k * math.pi / 2))[:, None]
        return out

    def sample(self, ts_s: float) -> tuple[np.ndarray, np.ndarray]:
        n = int(round(self.t_end_s / ts_s)) + 1
        t = np.arange(n) * ts_s
        return t, self.derivatives(t)


def step_params(start_deg: tuple[float, ...], step_deg: float = 10.0) -> TrajectoryParams:
    """A step of `step_deg` on every joint from the start pose and back: Fig. 6's C^4 shape with a
    0.4 s rise, held 1.1 s, 0.4 s back, 1.1 s at rest (3 s). A 0.2 s rise needs 448 N m of
    feed-forward on the paper arm's joint 1, beyond the wire's 400 (SETPOINT.tau_ff_nm); 0.4 s, 122."""
    return TrajectoryParams(start_deg=tuple(start_deg), via_deg=tuple(v + step_deg for v in start_deg),
                            t_rise_start_s=0.0, t_rise_end_s=0.4, t_hold_end_s=1.5, t_return_end_s=1.9,
                            t_end_s=3.0)


def cartesian_xz(q_rad: np.ndarray, link_length_m: float) -> tuple[np.ndarray, np.ndarray]:
    """End-effector position, eqs. (28)-(29)."""
    q1, q2 = q_rad[..., 0], q_rad[..., 1]
    x = link_length_m * (np.cos(q1) + np.cos(q1 + q2))
    z = link_length_m * (np.sin(q1) + np.sin(q1 + q2))
    return x, z


def peak_rates(traj: Trajectory, ts_s: float = 1e-3) -> dict[str, float]:
    """Worst-case |dq|, |ddq| over the run: the ranges the wire and the fixed-point formats must hold."""
    _, d = traj.sample(ts_s)
    return {"vel_rad_s": float(np.abs(d[1]).max()), "acc_rad_s2": float(np.abs(d[2]).max()),
            "pos_rad": float(np.abs(d[0]).max())}
