"""Energy balance of the full plant (eqs. 1-2 with 14-16) in free motion from the horizontal pose.

With the hysteresis reduced to its elastic part (w = 1) the joint is a spring with the energy
(pi/180) (k1 D^2/2 + k3 D^4/4), D in deg: tau in Nm times dD in deg needs pi/180 to be work in J.
Total energy = links' kinetic 1/2 dq^T H dq + motors' 1/2 J dtheta^2 + gravity P(q) + spring.
"""
from __future__ import annotations

import numpy as np

from sim_plant.friction import motor_friction_nm
from sim_plant.params import load_plant_params
from sim_plant.paper_urdf import paper_robot
from sim_plant.plant import free_fall

DEG = np.pi / 180.0
T_END_S = 3.0
# Energy exchanged in the swing: the potential drops by ~98 J in the first half second.
CONSERVATION_TOL_J = 1e-8          # measured 4.3e-10 J at dt = 1e-4 s
BALANCE_REL_TOL = 1e-3             # of the dissipated energy; measured 1.3e-5 (trapezoid at 1e-4 s)

ELASTIC_LOSSLESS = load_plant_params().with_overrides(
    motor={"coulomb_nm": [0.0, 0.0], "stribeck_nm": [0.0, 0.0], "viscous_nms_per_rad": [0.0, 0.0]},
    joint={"weight": [1.0, 1.0], "damping_nms_per_deg": [0.0, 0.0]})


def total_energy_j(params, r) -> np.ndarray:
    """Per recorded row, J (vectorised H, P of sim_plant.reference.rigid_body's formulas, rewritten here
    so the test does not lean on the module it checks more than needed)."""
    m1, m2 = params.links.masses_kg
    l, lc, inertia, g = params.links.length_m, params.links.com_m, params.links.inertia_kgm2, params.links.gravity_m_s2
    q1, q2 = r.q_rad[:, 0], r.q_rad[:, 1]
    dq1, dq2 = r.dq_rad_s[:, 0], r.dq_rad_s[:, 1]
    h11 = m1 * lc**2 + m2 * (l**2 + lc**2 + 2 * l * lc * np.cos(q2)) + 2 * inertia
    h12 = m2 * (lc**2 + l * lc * np.cos(q2)) + inertia
    h22 = m2 * lc**2 + inertia
    links = 0.5 * (h11 * dq1**2 + 2 * h12 * dq1 * dq2 + h22 * dq2**2)
    motors = 0.5 * np.sum(params.motor.inertia_kgm2 * r.dtheta_rad_s**2, axis=1)
    gravity = m1 * g * lc * np.sin(q1) + m2 * g * (l * np.sin(q1) + lc * np.sin(q1 + q2))
    d = r.torsion_deg
    spring = DEG * np.sum(params.joint.k1_nm_per_deg * d**2 / 2 + params.joint.k3_nm_per_deg3 * d**4 / 4, axis=1)
    return links + motors + gravity + spring


def dissipated_j(params, r) -> np.ndarray:
    """Cumulative work of the joint damping and the motor friction (trapezoid on the records)."""
    dd_deg_s = (r.dtheta_rad_s - r.dq_rad_s) / DEG
    power_w = np.sum(params.joint.damping_nms_per_deg * dd_deg_s**2 * DEG, axis=1)
    power_w += np.sum(motor_friction_nm(params, r.dtheta_rad_s) * r.dtheta_rad_s, axis=1)
    dt = np.diff(r.t_s)
    return np.concatenate([[0.0], np.cumsum(0.5 * (power_w[1:] + power_w[:-1]) * dt)])


def test_energy_is_conserved_without_friction_damping_and_plastic_hysteresis():
    r = free_fall(paper_robot(ELASTIC_LOSSLESS), t_end_s=T_END_S, record_dt_s=1e-3)
    e = total_energy_j(ELASTIC_LOSSLESS, r)
    # the test means something only if energy is exchanged: the links' kinetic energy peaks near 100 J
    assert np.ptp(np.degrees(r.q_rad[:, 0])) > 60.0
    assert np.abs(e - e[0]).max() < CONSERVATION_TOL_J


def test_joint_damping_never_increases_energy_and_dissipates_its_work():
    params = ELASTIC_LOSSLESS.with_overrides(joint={"damping_nms_per_deg": [1.0, 1.0]})
    r = free_fall(paper_robot(params), t_end_s=T_END_S, record_dt_s=1e-4)
    e = total_energy_j(params, r)
    lost = dissipated_j(params, r)
    assert lost[-1] > 1e-3  # the damper does work (6 mJ)
    assert np.diff(e).max() <= 1e-9
    assert np.abs(e + lost - e[0]).max() < BALANCE_REL_TOL * lost[-1]


def test_friction_and_damping_never_increase_energy_and_dissipate_their_work():
    params = load_plant_params().with_overrides(joint={"weight": [1.0, 1.0]})
    r = free_fall(paper_robot(params), t_end_s=T_END_S, record_dt_s=1e-4)
    e = total_energy_j(params, r)
    lost = dissipated_j(params, r)
    assert lost[-1] > 10.0  # friction takes most of the ~98 J swing
    assert np.diff(e).max() <= 1e-9
    assert np.abs(e + lost - e[0]).max() < BALANCE_REL_TOL * lost[-1]
