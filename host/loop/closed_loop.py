"""The one closed loop: the plant, the drivers of its joints, and the timing of a control period.

Every run of the project steps through `run_loop`: the in-process study (float reference or the C
core through cffi), the lockstep and paced HIL rigs (host/hil/), the demo and the fault suite.
What differs is injected: the `Drivers` (in-process controllers, or the plant node's exchange with
drivers on a bus), the actuation delay the loop applies, and a `Pacer` (a wall clock, or none).

The timing is ARCHITECTURE.md's: at t_k the plant gives the encoder counts, the drivers return
u_k, and the plant integrates [t_k, t_k+1] with the torque applied in that period, u_(k-d). In
lockstep and in-process the loop applies the delay d; a paced rig has it from its own clocks
(delay 0 here, the last torque received holds).
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Callable, Protocol, Sequence

import numpy as np

from host.canbus.dbc import Mode
from host.control.feedforward import FeedForward
from host.control.jointfw import JointController, JointInputs, JointOutputs
from host.control.params import JointControlParams
from host.errors import ConfigError, LoopAborted, SimulationError
from host.loop.delay import DelayLine
from sim_plant.plant import Plant
from sim_plant.robot import Robot

CONFIGS: dict[str, tuple[str, Mode, str]] = {
    # name: (reference the PD sees, mode, feed-forward torque)
    "I.FF": ("theta_r", Mode.FF_ONLY, "u_r"),         # eq. (8) alone
    "I.FF+PD": ("q_r", Mode.PD, "u_r"),               # eq. (26) with theta_r = q_r
    "I.full": ("theta_r", Mode.PD, "u_r"),            # eq. (26)
    "II.FF": ("q_r", Mode.FF_ONLY, "u_tilde_r"),      # eq. (27) feed-forward alone
    "II.FF+PD": ("q_r", Mode.PD, "u_tilde_r"),        # rigid-manipulator control
    "II.FF+PD+VS": ("q_r", Mode.PD_VS, "u_tilde_r"),  # eq. (27), the virtual sensor on
    "III.DOB": ("q_r", Mode.PD_VS_DOB, "u_tilde_r"),  # (27) + the motor-side disturbance observer (issue 11)
}
MAIN_CONFIGS = ("I.full", "II.FF+PD+VS")
THIRD_CONFIG = "III.DOB"                               # not in the paper: issue 11's answer to both breaking down
PAPER_CONFIGS = tuple(c for c in CONFIGS if c != THIRD_CONFIG)


@dataclass(frozen=True)
class Setpoints:
    """What the host streams to each driver per sample: [N, joints] arrays and the mode."""
    pos_ref_rad: np.ndarray
    vel_ref_rad_s: np.ndarray
    tau_ff_nm: np.ndarray
    mode: Mode

    def first(self, n: int) -> "Setpoints":
        """The first n samples (a run truncated to n periods)."""
        return Setpoints(self.pos_ref_rad[:n], self.vel_ref_rad_s[:n], self.tau_ff_nm[:n], self.mode)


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
        # a run cut short (hil --cycles) has no final phase: NaN, not a mean of nothing
        final = np.abs(e[late]).mean(axis=0) if late.any() else np.full(e.shape[1], np.nan)
        return {"rms_deg": np.sqrt(np.mean(e**2, axis=0)).tolist(),
                "max_deg": np.abs(e).max(axis=0).tolist(),
                "final_deg": final.tolist()}


class Recorder:
    """The per-period record of a run, the same for the in-process loop and the HIL rig (so the
    two are compared on equal terms); `result(k)` is the RunResult of the first k periods."""

    def __init__(self, config: str, t_s: np.ndarray, q_ref_rad: np.ndarray, n: int, nj: int) -> None:
        self.config, self.t_s, self.q_ref_rad = config, t_s, q_ref_rad
        self.rec = {k: np.zeros((n, nj)) for k in ("q", "theta", "torsion", "tau_joint", "u", "r", "dtilde")}
        self.counts = np.zeros((n, nj), dtype=np.int64)

    def plant_state(self, k: int, plant) -> np.ndarray:
        counts = plant.encoder_counts()
        self.counts[k] = counts
        self.rec["q"][k], self.rec["theta"][k] = plant.q_rad, plant.theta_rad
        self.rec["torsion"][k], self.rec["tau_joint"][k] = plant.torsion_deg, plant.joint_torque_nm
        return counts

    def result(self, k: int, wall: float, extra: dict | None = None) -> RunResult:
        r = self.rec
        return RunResult(config=self.config, t_s=self.t_s[:k], q_ref_rad=self.q_ref_rad[:k], q_rad=r["q"][:k],
                         theta_rad=r["theta"][:k], torsion_deg=r["torsion"][:k], joint_torque_nm=r["tau_joint"][:k],
                         counts=self.counts[:k], tau_cmd_nm=r["u"][:k], tau_obs_nm=r["r"][:k],
                         torsion_est_deg=r["dtilde"][:k], wall_s=wall, extra=extra or {})


class PlantLike(Protocol):
    """What the loop reads of a plant and does with it (sim_plant.plant.Plant, or a rig's wrapper)."""

    @property
    def q_rad(self) -> np.ndarray: ...

    @property
    def theta_rad(self) -> np.ndarray: ...

    @property
    def torsion_deg(self) -> np.ndarray: ...

    @property
    def joint_torque_nm(self) -> np.ndarray: ...

    def encoder_counts(self) -> np.ndarray: ...

    def advance(self, tau_motor_nm, duration_s: float) -> None: ...


class Drivers(Protocol):
    """The drivers of every joint for one control period: encoder counts in; the commands u_k, and
    the observer's torque and the virtual sensor's torsion as telemetry, written into the rows
    given (Nm, Nm, deg). May raise LoopAborted (a driver lost): the loop keeps what it measured."""

    def period(self, k: int, counts: np.ndarray, u_nm: np.ndarray, tau_obs_nm: np.ndarray,
               torsion_est_deg: np.ndarray) -> None: ...


class Pacer(Protocol):
    """Holds the loop to a clock (a paced rig): `start()` before period 0, `wait(k)` after period
    k; `extra()` goes into the result."""

    def start(self) -> None: ...

    def wait(self, k: int) -> None: ...

    def extra(self) -> dict: ...


Progress = Callable[[int, int, float], None]     # (periods done, periods, wall s)


def run_loop(config: str, plant: PlantLike, drivers: Drivers, n: int, ts_s: float, delay_periods: int,
             t_s: np.ndarray, q_ref_rad: np.ndarray, *, pacer: Pacer | None = None,
             progress: Progress | None = None, progress_every: int = 500,
             on_cycle: Callable[[int], None] | None = None) -> RunResult:
    """n periods of the closed loop. `on_cycle(k)` runs before period k (fault injection).
    LoopAborted from the drivers is raised again with `.partial`, the RunResult until then."""
    nj = len(plant.q_rad)
    line = DelayLine(delay_periods, nj)
    rec = Recorder(config, t_s, q_ref_rad, n, nj)
    u_rows, r_rows, d_rows = rec.rec["u"], rec.rec["r"], rec.rec["dtilde"]
    t0 = time.perf_counter()
    if pacer is not None:
        pacer.start()
    k = 0
    try:
        for k in range(n):
            if on_cycle is not None:
                on_cycle(k)
            counts = rec.plant_state(k, plant)
            drivers.period(k, counts, u_rows[k], r_rows[k], d_rows[k])
            plant.advance(line.push(u_rows[k]), ts_s)
            if pacer is not None:
                pacer.wait(k)
            if progress is not None and ((k + 1) % progress_every == 0 or k + 1 == n):
                progress(k + 1, n, time.perf_counter() - t0)
    except LoopAborted as e:
        e.partial = rec.result(k, time.perf_counter() - t0, pacer.extra() if pacer else None)
        raise
    if not np.all(np.isfinite(rec.rec["q"])):
        raise SimulationError(f"{config}: the plant state became non-finite")
    return rec.result(n, time.perf_counter() - t0, pacer.extra() if pacer else None)


class StepController(Protocol):
    def step(self, inputs: JointInputs) -> JointOutputs: ...


ControllerFactory = Callable[[JointControlParams], StepController]


class InProcessDrivers:
    """One controller per joint in this process (the float reference or the C core through cffi),
    fed the setpoints as floats."""

    def __init__(self, controllers: Sequence[StepController], sp: Setpoints) -> None:
        self.ctrls, self.sp = list(controllers), sp

    def period(self, k, counts, u_nm, tau_obs_nm, torsion_est_deg) -> None:
        sp = self.sp
        for j, ctrl in enumerate(self.ctrls):
            out = ctrl.step(JointInputs(enc_count=int(counts[j]), pos_ref_rad=float(sp.pos_ref_rad[k, j]),
                                        vel_ref_rad_s=float(sp.vel_ref_rad_s[k, j]),
                                        tau_ff_nm=float(sp.tau_ff_nm[k, j]), mode=sp.mode))
            u_nm[j] = out.tau_cmd_nm
            tau_obs_nm[j] = out.tau_obs_nm
            torsion_est_deg[j] = out.torsion_est_deg


def check_common_timing(joints: Sequence[JointControlParams]) -> tuple[float, int]:
    """(Ts, d) shared by every joint: one plant steps them all."""
    ts, delay = joints[0].ts_s, joints[0].actuation_delay_periods
    if any(j.ts_s != ts or j.actuation_delay_periods != delay for j in joints):
        raise ConfigError("driver: all joints must share sample_period_s and actuation_delay_periods")
    return ts, delay


def run_closed_loop(config: str, ff: FeedForward, robot: Robot | None, joints: list[JointControlParams],
                    controller_factory: ControllerFactory = JointController,
                    setpoints: Setpoints | None = None, plant: PlantLike | None = None) -> RunResult:
    """Run one configuration of Table I's study in-process over the whole trajectory.

    setpoints: instead of the configuration's own (e.g. rounded to the wire's resolution, as the
    HIL rig does to compare bit for bit).
    plant: instead of the robot's Plant at rest at q_r(0), any plant of the same interface with
    one joint per driver block (robot may then be None)."""
    sp = setpoints if setpoints is not None else setpoints_for(config, ff)
    ts, delay = check_common_timing(joints)
    n = sp.pos_ref_rad.shape[0]
    if plant is None:
        if robot is None:
            raise ConfigError("run_closed_loop: give the robot or a plant")
        plant = Plant(robot, q0_rad=ff.q_r[0])
    if len(plant.q_rad) != len(joints):
        raise ConfigError(f"run_closed_loop: {len(joints)} driver blocks for a plant of {len(plant.q_rad)} joints")
    drivers = InProcessDrivers([controller_factory(jp) for jp in joints], sp)
    return run_loop(config, plant, drivers, n, ts, delay, ff.t_s, ff.q_r)
