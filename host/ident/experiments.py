"""The identification experiments, as a lab runs them on an elastic joint, through the project's
real path: the robot's bus of `make hil` (layout 2, each drive reading its encoder on its board
over the plant I/O link), the drivers in FF_ONLY commanding the excitation (CYCLE's tau_ff), the
plant simulator mounted in a test fixture. The fit reads what the control bus carries: each
drive's TRACE of every step (the count it read, the torque it commanded), asked for with the
parameter trace_period_periods, every frame in the log; never the harness.

1. "friction": the drive with the link taken off (fixture "decoupled"), a staircase of constant
   torques alternating in sign, each held 2 s: every level runs the motor up towards the speed
   where friction balances it (eq. 2 with tau = 0), so the levels sweep the friction curve of
   eq. (3) from just above the Coulomb level (~1 rad/s) to ~35 rad/s in both directions, and the
   run-ups carry the inertia J. 14-bit encoder (the drive's own).
2. "torsion": the link clamped (fixture "clamped"), torque sines of three amplitudes (80, 160,
   320 Nm at 1 Hz, two periods each: loops of three sizes of eqs. 14-16) and then torque steps
   (the clamped resonance, ~20 Hz, rings: the damping D). Run twice: with the drive's 14-bit
   encoder, and with a calibration encoder of 24 bit (2^24 counts/rev on the motor side, 2.1e-5
   deg per count), as labs fit one for calibration: the hysteresis loop spans ~0.01 deg, half a
   count of 14 bit (host/ident/REPORT.md shows what each sensor resolves).

Every experiment starts from rest at zero torsion. The plant applies the commanded torque plus
white Gaussian noise of `torque_noise_nm` per period (a drive's current-loop ripple), which the
fit does not know.
"""
from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Sequence

import numpy as np

from host.canbus import wire
from host.canbus.dbc import Mode
from host.control.feedforward import FeedForward
from host.hil.session import HilRunFailed, RigSession, quantized_setpoints
from host.ident.description import Description, ExperimentSegment, JointSignals
from host.paths import DBC
from host.loop.closed_loop import Setpoints
from host.loop.runs import StudySetup
from host.canbus.wire import DriverState, NmtCommand
from host.errors import RigError
from sim_plant.params import PlantParams
from sim_plant.paper_urdf import paper_robot
from sim_plant.plant import Plant

CALIBRATION_COUNTS_PER_REV = 1 << 24
# white, per period, on the torque the plant applies: a drive's current-loop noise (0.005 % of the
# 400 Nm range). At 0.1 Nm the 24-bit torsion fit spread to 5-10 % in K1, w and x_sat across noise
# seeds (README "Identification", measured): the shape of a 0.01 deg loop is then at the noise floor.
TORQUE_NOISE_NM = 0.02
# the driver limits of a test bench: the decoupled motor turns tens of radians at up to ~40 rad/s;
# a 28 s lockstep run inside UML can stall for over a second (the 1 s SYNC watchdog tripped once),
# and a bench run has no arm to protect: the SYNC watchdog at its 10 s maximum
BENCH_LIMITS = {"vel_max_rad_s": 100.0, "theta_min_rad": -120.0, "theta_max_rad": 120.0,
                "wd_sync_timeout_periods": 10000,
                # what the fit reads: each drive's TRACE of every step (count and command), which it
                # streams on request on the control bus (issue 20), not the plant's harness
                "trace_period_periods": 1}
FRICTION_LEVELS_NM = (12.0, 15.0, 18.0, 22.0, 28.0, 36.0, 48.0)
LEVEL_HOLD_S = 2.0
TORSION_AMPLITUDES_NM = (80.0, 160.0, 320.0)
TORSION_FREQ_HZ = 1.0
TORSION_STEPS_NM = (100.0, -100.0, 200.0, 0.0, -150.0, 50.0)
STEP_HOLD_S = 0.5


@dataclass(frozen=True)
class Experiment:
    name: str
    fixture: str                  # sim_plant Plant fixture: "decoupled" or "clamped"
    counts_per_rev: int
    tau_nm: np.ndarray            # [n] the torque streamed to every joint, Nm

    @property
    def kind(self) -> str:
        return self.fixture


def friction_profile(ts_s: float) -> np.ndarray:
    n = round(LEVEL_HOLD_S / ts_s)
    levels = [s * lv for lv in FRICTION_LEVELS_NM for s in (1.0, -1.0)]
    return np.concatenate([np.full(n, lv) for lv in levels] + [np.zeros(n // 4)])


def torsion_profile(ts_s: float) -> np.ndarray:
    per = round(2.0 / TORSION_FREQ_HZ / ts_s)
    t = np.arange(per) * ts_s
    sines = [a * np.sin(2 * np.pi * TORSION_FREQ_HZ * t) for a in TORSION_AMPLITUDES_NM]
    steps = [np.full(round(STEP_HOLD_S / ts_s), s) for s in TORSION_STEPS_NM]
    return np.concatenate(sines + steps)


def default_plan(ts_s: float, counts_per_rev: int) -> list[Experiment]:
    return [Experiment("friction", "decoupled", counts_per_rev, friction_profile(ts_s)),
            Experiment("torsion", "clamped", counts_per_rev, torsion_profile(ts_s)),
            Experiment("torsion_calibration", "clamped", CALIBRATION_COUNTS_PER_REV, torsion_profile(ts_s))]


class NoisyTorquePlant:
    """A Plant whose motors get the commanded torque plus seeded white noise per period."""

    def __init__(self, plant: Plant, sigma_nm: float, seed: int) -> None:
        self.plant, self.sigma = plant, sigma_nm
        self.rng = np.random.default_rng(seed)

    def advance(self, tau_motor_nm, duration_s: float) -> None:
        u = np.asarray(tau_motor_nm, dtype=np.float64)
        self.plant.advance(u + self.rng.normal(0.0, self.sigma, u.shape) if self.sigma > 0 else u, duration_s)

    def __getattr__(self, name: str):
        return getattr(self.plant, name)


def _reference(n: int, nj: int, ts_s: float) -> FeedForward:
    z = np.zeros((n, nj))
    return FeedForward(np.arange(n) * ts_s, z, z, z, z, z, z, z, z, z, z)


def _setpoints(tau: np.ndarray, nj: int) -> Setpoints:
    z = np.zeros((tau.size, nj))
    return quantized_setpoints(Setpoints(pos_ref_rad=z, vel_ref_rad_s=z, tau_ff_nm=np.repeat(tau[:, None], nj, 1),
                                         mode=Mode.FF_ONLY))


def joint_signals(nodes: Sequence[int]) -> tuple[JointSignals, ...]:
    """Where the fit reads each joint in the log: the drive's own TRACE, the count it read on its
    board and the torque it commanded, paired by the step index the frame carries."""
    return tuple(JointSignals(encoder_message="TRACE", encoder_frame_id=wire.can_id(wire.Trace, n),
                              encoder_signal="enc_count", torque_message="TRACE",
                              torque_frame_id=wire.can_id(wire.Trace, n), torque_signal="tau_cmd_nm",
                              index_signal="cycle_index_lo") for n in nodes)


Clock = Callable[[], float]
Progress = Callable[[str], None]


def run_plan(plan: Sequence[Experiment], true_plant: PlantParams, prior: StudySetup,
             make_session: Callable[[StudySetup], RigSession], log: Path, clock: Clock = time.time,
             noise_nm: float = TORQUE_NOISE_NM, seed: int = 0, progress: Progress = print,
             on_cycle: Callable[[int], None] | None = None) -> Description:
    """Run the experiments through drivers configured from `prior` (the parameters before
    identification: FF_ONLY does not use them, but a driver only starts on a valid block) on the
    plant `true_plant` in each experiment's fixture; the sessions come from `make_session` (one
    per encoder resolution, re-configured over CAN). Returns the description of the log segments;
    `clock` is the log's time base (the wall clock on a bus, the simulated one on a MemoryBus)."""
    ts = prior.ts_s
    nj = len(prior.joints)
    segments = []
    session: RigSession | None = None
    for i, ex in enumerate(plan):
        if session is None or session.setup.joints[0].counts_per_rev != ex.counts_per_rev:
            joints = [dataclasses.replace(jp, counts_per_rev=ex.counts_per_rev) for jp in prior.joints]
            session = make_session(dataclasses.replace(prior, joints=joints))
            session.configure()
        pp = true_plant.with_overrides(encoder={"counts_per_rev": ex.counts_per_rev})
        plant = NoisyTorquePlant(Plant(paper_robot(pp), q0_rad=np.zeros(2), fixture=ex.fixture), noise_nm, seed + i)
        n = ex.tau_nm.size
        session.nmt(NmtCommand.START, DriverState.OPERATIONAL)
        t0 = clock()
        t_wall = time.perf_counter()
        try:
            session.run(f"ident.{ex.name}", _reference(n, nj, ts), _setpoints(ex.tau_nm, nj), plant=plant,
                        on_cycle=on_cycle)
        except HilRunFailed as e:
            raise RigError(f"identification experiment {ex.name!r}: {e}") from e
        t1 = clock()
        faults = session.nmt(NmtCommand.STOP, DriverState.PRE_OPERATIONAL)
        if faults:
            raise RigError(f"identification experiment {ex.name!r}: driver fault(s) {faults}")
        progress(f"  experiment {ex.name:<20} {ex.fixture:<9} {ex.counts_per_rev:>8} counts/rev  "
                 f"{n * ts:5.1f} s simulated in {time.perf_counter() - t_wall:5.1f} s")
        segments.append(ExperimentSegment(name=ex.name, kind=ex.kind, t_start_s=t0, t_end_s=t1,
                                          counts_per_rev=ex.counts_per_rev, joints=tuple(range(nj)), samples=n))
    return Description(log=log, dbc=DBC, sample_period_s=ts,
                       actuation_delay_periods=prior.joints[0].actuation_delay_periods,
                       joints=joint_signals(session.nodes), experiments=tuple(segments),
                       torque_noise_nm=noise_nm)
