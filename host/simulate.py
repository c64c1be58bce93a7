"""In-process closed loop: the plant, one joint controller per joint, the host's setpoints.

The timing is the one in ARCHITECTURE.md, which the HIL reproduces over the bus: at t_k the plant
gives the encoder counts, each driver step returns u_k, and the plant integrates [t_k, t_k+1]
with the torque applied in that period, u_(k-d).
"""
from __future__ import annotations

import collections
import time
from dataclasses import dataclass, field
from typing import Callable, Iterable, Protocol

import numpy as np

from host.errors import ConfigError, SimulationError
from host.feedforward import FeedForward
from host.reference_controller import JointController, JointControlParams, JointInputs, JointOutputs, Mode
from sim_plant.params import PlantParams
from sim_plant.plant import Plant

CONFIGS: dict[str, tuple[str, Mode, str]] = {
    # name: (reference the PD sees, mode, feed-forward torque)
    "I.FF": ("theta_r", Mode.FF_ONLY, "u_r"),         # eq. (8) alone
    "I.FF+PD": ("q_r", Mode.PD, "u_r"),               # eq. (26) with theta_r = q_r
    "I.full": ("theta_r", Mode.PD, "u_r"),            # eq. (26)
    "II.FF": ("q_r", Mode.FF_ONLY, "u_tilde_r"),      # eq. (27) feed-forward alone
    "II.FF+PD": ("q_r", Mode.PD, "u_tilde_r"),        # rigid-manipulator control
    "II.FF+PD+VS": ("q_r", Mode.PD_VS, "u_tilde_r"),  # eq. (27), the virtual sensor on
}
MAIN_CONFIGS = ("I.full", "II.FF+PD+VS")


class StepController(Protocol):
    def step(self, inputs: JointInputs) -> JointOutputs: ...


@dataclass(frozen=True)
class Setpoints:
    """What the host streams to each driver per sample: [N, joints] arrays and the mode."""
    pos_ref_rad: np.ndarray
    vel_ref_rad_s: np.ndarray
    tau_ff_nm: np.ndarray
    mode: Mode


def setpoints_for(config: str, ff: FeedForward) -> Setpoints:
    if config not in CONFIGS:
        raise ConfigError(f"config: unknown '{config}'; allowed: {', '.join(CONFIGS)}")
    ref, mode, tff = CONFIGS[config]
    pos, vel = (ff.theta_r, ff.dtheta_r) if ref == "theta_r" else (ff.q_r, ff.dq_r)
    tau = ff.u_r_nm if tff == "u_r" else ff.u_tilde_r_nm
    return Setpoints(pos_ref_rad=pos, vel_ref_rad_s=vel, tau_ff_nm=tau, mode=mode)


@dataclass
class RunResult:
    config: str
    t_s: np.ndarray
    q_ref_rad: np.ndarray
    q_rad: np.ndarray
    theta_rad: np.ndarray
    torsion_deg: np.ndarray
    joint_torque_nm: np.ndarray
    counts: np.ndarray
    tau_cmd_nm: np.ndarray
    tau_obs_nm: np.ndarray
    torsion_est_deg: np.ndarray
    wall_s: float = 0.0
    extra: dict = field(default_factory=dict)

    @property
    def link_error_deg(self) -> np.ndarray:
        """q_r - q in deg, the quantity of Figs. 7 and 9."""
        return np.degrees(self.q_ref_rad - self.q_rad)

    def metrics(self, t_final_s: float) -> dict[str, list[float]]:
        e = self.link_error_deg
        late = self.t_s > t_final_s
        return {"rms_deg": np.sqrt(np.mean(e**2, axis=0)).tolist(),
                "max_deg": np.abs(e).max(axis=0).tolist(),
                "final_deg": np.abs(e[late]).mean(axis=0).tolist()}


class Recorder:
    """The per-period record of a run, the same for the in-process loop and the HIL rig (so the
    two are compared on equal terms); `result(k)` is the RunResult of the first k periods."""

    def __init__(self, config: str, ff: FeedForward, n: int, nj: int) -> None:
        self.config, self.ff = config, ff
        self.rec = {k: np.zeros((n, nj)) for k in ("q", "theta", "torsion", "tau_joint", "u", "r", "dtilde")}
        self.counts = np.zeros((n, nj), dtype=np.int64)

    def plant_state(self, k: int, plant) -> np.ndarray:
        counts = plant.encoder_counts()
        self.counts[k] = counts
        self.rec["q"][k], self.rec["theta"][k] = plant.q_rad, plant.theta_rad
        self.rec["torsion"][k], self.rec["tau_joint"][k] = plant.torsion_deg, plant.joint_torque_nm
        return counts

    def result(self, k: int, wall: float, extra: dict | None = None) -> RunResult:
        r, ff = self.rec, self.ff
        return RunResult(config=self.config, t_s=ff.t_s[:k], q_ref_rad=ff.q_r[:k], q_rad=r["q"][:k],
                         theta_rad=r["theta"][:k], torsion_deg=r["torsion"][:k], joint_torque_nm=r["tau_joint"][:k],
                         counts=self.counts[:k], tau_cmd_nm=r["u"][:k], tau_obs_nm=r["r"][:k],
                         torsion_est_deg=r["dtilde"][:k], wall_s=wall, extra=extra or {})


ControllerFactory = Callable[[JointControlParams], StepController]


def run_closed_loop(config: str, ff: FeedForward, plant_params: PlantParams,
                    joints: list[JointControlParams],
                    controller_factory: ControllerFactory = JointController,
                    progress: Callable[[int, int], None] | None = None,
                    setpoints: Setpoints | None = None) -> RunResult:
    """Run one configuration of Table I's study over the whole trajectory.

    setpoints: instead of the configuration's own (e.g. rounded to the wire's resolution, as the
    HIL rig does to compare bit for bit)."""
    sp = setpoints if setpoints is not None else setpoints_for(config, ff)
    ts = joints[0].ts_s
    delay = joints[0].actuation_delay_periods
    if any(j.ts_s != ts or j.actuation_delay_periods != delay for j in joints):
        raise ConfigError("driver: all joints must share sample_period_s and actuation_delay_periods")
    n, nj = sp.pos_ref_rad.shape
    plant = Plant(plant_params, q0_rad=ff.q_r[0])
    ctrls = [controller_factory(jp) for jp in joints]
    pending: collections.deque[np.ndarray] = collections.deque([np.zeros(nj)] * delay)

    rec = Recorder(config, ff, n, nj)
    t0 = time.perf_counter()
    for k in range(n):
        counts = rec.plant_state(k, plant)
        u = rec.rec["u"][k]
        for j, ctrl in enumerate(ctrls):
            out = ctrl.step(JointInputs(enc_count=int(counts[j]), pos_ref_rad=float(sp.pos_ref_rad[k, j]),
                                        vel_ref_rad_s=float(sp.vel_ref_rad_s[k, j]),
                                        tau_ff_nm=float(sp.tau_ff_nm[k, j]), mode=sp.mode))
            u[j] = out.tau_cmd_nm
            rec.rec["r"][k, j] = out.tau_obs_nm
            rec.rec["dtilde"][k, j] = out.torsion_est_deg
        pending.append(u.copy())
        plant.advance(pending.popleft(), ts)
        if progress is not None and k % 500 == 0:
            progress(k, n)
    if not np.all(np.isfinite(rec.rec["q"])):
        raise SimulationError(f"{config}: the plant state became non-finite")
    return rec.result(n, time.perf_counter() - t0)


def run_all(configs: Iterable[str], ff: FeedForward, plant_params: PlantParams,
            joints: list[JointControlParams], **kw) -> dict[str, RunResult]:
    return {c: run_closed_loop(c, ff, plant_params, joints, **kw) for c in configs}
