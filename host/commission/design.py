"""The gains of a commissioned joint, computed from the identified model alone (README
"Commissioning", "How the gains are designed"). Nothing here sees the true plant: the inputs are the
identified drive (J, K1 of eq. 14), the robot's rigid-body model (the link inertia each motor sees),
the sample period, the actuation delay and the firmware's ranges.

The rules, per joint:
- PLL velocity estimator: bw_v = 1/(5 Ts). Its gain 2 bw_v Ts = 0.4 is well inside the stable < 2;
  its lag 2/bw_v = 10 Ts is the order of the momentum observer's 1/L below (Table I's pair at 1 kHz).
- Momentum observer (10)-(12): L = 1/(10 Ts); the explicit Euler pole 1 - L Ts = 0.9.
- Motor loop (eq. 26's PD on the motor inertia J): a double pole at -w_n, Kp = J w_n^2, Kd = 2 J w_n
  (critically damped), with w_n the smallest of
  * the first joint mode over a margin: w_r / RESONANCE_MARGIN, w_r = sqrt(K (1/J + 1/I_L)) with
    K = K1 * 180/pi the torsion stiffness at zero torsion (eqs. 14-15: alpha'(0) = beta'(0) = K1, per
    deg) and I_L the largest link inertia the motor sees along the trajectory (the mass matrix's
    diagonal, the robot's model at the reference's samples);
  * the delay's bound: a phase loss of at most DELAY_PHASE_RAD at w_n from the loop's dead time
    T = (d + 1/2) Ts + 1/bw_v (d periods of actuation delay, half a period of the zero-order hold,
    the PLL's first-order lag);
  * the firmware's range: J w_n^2 <= FW_GAIN_MAX.
- III.DOB's disturbance observer: the step adds J w_c^2 and 2 J w_c to Kp and Kd (ARCHITECTURE
  "The joint step" 3b), so its gains are Kp = Kd = 0 beside w_c = w_n / DOB_WN_DIVISOR (a double
  pole at -w_c), and the observer as fast as its explicit Euler allows with margin, L_d = DOB_L_TS / Ts
  (the pole 1 - L_d Ts = 0.7). The observer closes a second loop around J whose lag the PD's margin
  to the joint mode has to carry too: at w_c = w_n (a third of the mode) the model with the rated
  payload rings (README "Commissioning" has the numbers), at half of it it does not.
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from host.control.params import FW_GAIN_MAX, JointControlParams
from host.errors import ConfigError
from sim_plant.dynamics import mass_matrix
from sim_plant.robot import Robot

RESONANCE_MARGIN = 3.0          # w_n at most a third of the first joint mode
DELAY_PHASE_RAD = math.pi / 6   # at most 30 deg of phase lost to the dead time at w_n
PLL_BW_TS = 0.2                 # bw_v Ts
OBSERVER_L_TS = 0.1             # L Ts
DOB_WN_DIVISOR = 2.0            # w_c = w_n / 2
DOB_L_TS = 0.3                  # L_d Ts
APPROACHES = ("I.full", "II.FF+PD+VS", "III.DOB")


@dataclass(frozen=True)
class JointDesign:
    """One joint's designed gains, and the numbers they came from (units in the names)."""
    joint: int
    j_kgm2: float
    k_nm_per_rad: float
    link_inertia_max_kgm2: float
    mode_rad_s: float               # w_r, the first joint mode
    dead_time_s: float              # T of the delay bound
    wn_resonance_rad_s: float
    wn_delay_rad_s: float
    wn_firmware_rad_s: float
    wn_rad_s: float                 # the smallest: the design
    bound: str                      # which bound set w_n
    kp_nm_per_rad: float
    kd_nms_per_rad: float
    observer_l_per_s: float
    vel_bw_rad_s: float
    dob_bw_rad_s: float
    dob_l_per_s: float

    def derivation(self) -> list[str]:
        """The design's steps with this joint's numbers, for the report."""
        return [
            f"joint {self.joint + 1}: J = {self.j_kgm2:.4g} kg m^2, K = K1 * 180/pi = {self.k_nm_per_rad:.5g} Nm/rad, "
            f"largest link inertia seen I_L = {self.link_inertia_max_kgm2:.4g} kg m^2",
            f"  first joint mode w_r = sqrt(K (1/J + 1/I_L)) = {self.mode_rad_s:.1f} rad/s "
            f"-> w_r / {RESONANCE_MARGIN:g} = {self.wn_resonance_rad_s:.1f} rad/s",
            f"  dead time T = (d + 1/2) Ts + 1/bw_v = {1e3 * self.dead_time_s:.2f} ms "
            f"-> {math.degrees(DELAY_PHASE_RAD):.0f} deg / T = {self.wn_delay_rad_s:.1f} rad/s",
            f"  firmware sqrt({FW_GAIN_MAX:g} / J) = {self.wn_firmware_rad_s:.1f} rad/s",
            f"  w_n = {self.wn_rad_s:.2f} rad/s (set by {self.bound}): Kp = J w_n^2 = {self.kp_nm_per_rad:.4g} Nm/rad, "
            f"Kd = 2 J w_n = {self.kd_nms_per_rad:.4g} Nm s/rad",
            f"  L = {self.observer_l_per_s:.4g} 1/s, bw_v = {self.vel_bw_rad_s:.4g} rad/s; III.DOB: w_c = "
            f"{self.dob_bw_rad_s:.4g} rad/s, L_d = {self.dob_l_per_s:.4g} 1/s"]


def link_inertia_max(robot: Robot, q_samples_rad: np.ndarray) -> np.ndarray:
    """Per joint the largest diagonal entry of eq. (1)'s mass matrix over the samples: the most
    link inertia each motor's spring carries along the trajectory."""
    step = max(1, q_samples_rad.shape[0] // 200)
    diag = np.array([np.diag(mass_matrix(robot.tree, q)) for q in q_samples_rad[::step]])
    return diag.max(axis=0)


def design_joint(joint: int, j_kgm2: float, k1_nm_per_deg: float, link_inertia_kgm2: float, ts_s: float,
                 delay_periods: int) -> JointDesign:
    vel_bw = PLL_BW_TS / ts_s
    k = k1_nm_per_deg * 180.0 / math.pi
    w_r = math.sqrt(k * (1.0 / j_kgm2 + 1.0 / link_inertia_kgm2))
    dead = (delay_periods + 0.5) * ts_s + 1.0 / vel_bw
    bounds = {"the joint mode": w_r / RESONANCE_MARGIN, "the dead time": DELAY_PHASE_RAD / dead,
              "the firmware's gain range": math.sqrt(FW_GAIN_MAX / j_kgm2)}
    bound = min(bounds, key=bounds.get)
    wn = bounds[bound]
    # the gains are rounded down to the firmware's micro-units, so J w_n^2 at the range stays inside it
    kp = math.floor(j_kgm2 * wn * wn * 1e6) / 1e6
    kd = math.floor(2.0 * j_kgm2 * wn * 1e6) / 1e6
    return JointDesign(
        joint=joint, j_kgm2=j_kgm2, k_nm_per_rad=k, link_inertia_max_kgm2=link_inertia_kgm2, mode_rad_s=w_r,
        dead_time_s=dead, wn_resonance_rad_s=bounds["the joint mode"], wn_delay_rad_s=bounds["the dead time"],
        wn_firmware_rad_s=bounds["the firmware's gain range"], wn_rad_s=wn, bound=bound, kp_nm_per_rad=kp,
        kd_nms_per_rad=kd, observer_l_per_s=OBSERVER_L_TS / ts_s, vel_bw_rad_s=vel_bw,
        dob_bw_rad_s=math.floor(wn / DOB_WN_DIVISOR * 1e6) / 1e6, dob_l_per_s=DOB_L_TS / ts_s)


def design(robot: Robot, joints: list[JointControlParams], q_samples_rad: np.ndarray) -> list[JointDesign]:
    """Every joint's design from the model `robot` (its rigid body) and `joints` (the identified
    J and K1, the sample period, the delay)."""
    il = link_inertia_max(robot, q_samples_rad)
    return [design_joint(i, jp.j_kgm2, jp.k1_nm_per_deg, float(il[i]), jp.ts_s, jp.actuation_delay_periods)
            for i, jp in enumerate(joints)]


def designed_joints(joints: list[JointControlParams], designs: list[JointDesign], approach: str
                    ) -> list[JointControlParams]:
    """The drivers' blocks with the designed gains of `approach` (III.DOB: the PD's gains are the
    observer's, Kp = Kd = 0 beside w_c; the other approaches do not run the DOB: w_c = 0 keeps
    their Kp + J w_c^2 inside the firmware's derived check)."""
    if approach not in APPROACHES:
        raise ConfigError(f"approach {approach!r}: one of {', '.join(APPROACHES)}")
    out = []
    for jp, d in zip(joints, designs):
        dob = approach == "III.DOB"
        out.append(dataclasses.replace(
            jp, kp_nm_per_rad=0.0 if dob else d.kp_nm_per_rad, kd_nms_per_rad=0.0 if dob else d.kd_nms_per_rad,
            l_per_s=d.observer_l_per_s, vel_bw_rad_s=d.vel_bw_rad_s, dob_bw_rad_s=d.dob_bw_rad_s if dob else 0.0,
            dob_l_per_s=d.dob_l_per_s))
    return out
