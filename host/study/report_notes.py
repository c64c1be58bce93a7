"""The explanations under REPORT.md's claims: why a result differs from the paper.

Reasons, formatted from the metrics and the parameters: every number in them is measured (in
metrics.json) or follows from a parameter file, none is typed here.
"""
from __future__ import annotations

import math

DEG_PER_RAD = 180.0 / math.pi


def notes(m: dict, setup) -> list[str]:
    j = setup.joints[0]
    fric_slope = 0.5 * j.gamma_s_per_rad * j.fc_nm       # d f / d omega of eqs. (3)-(4) at rest
    kp_rad = j.kp_nm_per_rad
    ff = m["free_fall"]
    variants = m.get("variants", {})
    settle = {v: vm["free_fall"]["settle_time_s"] for v, vm in variants.items() if "free_fall" in vm}
    settle_txt = ", ".join(f"{t:.0f} s ({v.split(',')[0]})" for v, t in sorted(settle.items()))
    tr = m.get("I.full_torsion_vs_transform_rms_deg", [float("nan")] * 2)
    d = j.actuation_delay_periods
    return [
        "- **The figures of the paper are not available** (the source has empty image slots), so only "
        "the claims made in its text can be compared, not curves or magnitudes read off plots.",
        "- **FF-only runs are open loop on a plant with a continuum of equilibria**: with u = tau_ff "
        "nothing but friction holds the position, so any torque mismatch integrates into a drift. The "
        "mismatches are the ones eq. (8) itself makes: f(dq_r) stands in for f(dtheta), and the "
        f"sigmoid of eq. (4) has a slope gamma Fc / 2 = {fric_slope:,.0f} Nm s/rad at rest, so the small "
        "difference between dtheta_r and dq_r at every start and stop is worth several Nm; and the "
        "joint damping D of the plant (Sec. V) is not in chi.",
        "- **Why Control I is not the most accurate here**: its transformation is right (in I.full "
        f"the plant torsion follows chi^-1(tau_r) to {tr[0]:.3g} / {tr[1]:.3g} deg RMS), but its link "
        "error is the motor's tracking error theta_r - theta, and the soft PD does not hold the motor "
        "on theta_r against that friction mismatch; near rest the sigmoid friction is a steep damper, "
        "so the error creeps away slowly instead of being corrected. Control II's reduced FF splits "
        "the same mismatch between link and motor by their inertias and loses less.",
        f"- **The PD of Table I is very soft if read in Nm/rad** (Kp = {kp_rad:g} Nm/rad against "
        f"{j.fc_nm:g} Nm of Coulomb friction): the feedback changes the FF result little, so orderings "
        f"between FF, FF+PD and FF+PD+VS are decided by small differences. Read in Nm/deg "
        f"({kp_rad * DEG_PER_RAD:.1f} Nm/rad, if the default reads rad) the feedback matters; the "
        "sensitivity table shows both.",
        f"- **Feed-forward timing**: the drivers apply a command {d} period(s) after computing it, held "
        f"for one period (ARCHITECTURE.md), so the streamed FF torques are evaluated {d + 0.5:g} periods "
        "ahead (host/control/feedforward.py, align_to_actuation). The paper's continuous-time simulation has "
        "no such delay.",
        "- **The free fall** depends only on the plant (Table II) and the mass convention, not on the "
        f"controllers. The 2nd motor's whole excursion is {ff['excursion_deg'][1]:.3g} deg: its motor "
        "inertia adds to the elbow's and the Coulomb friction holds it, so there is no large joint-2 "
        "displacement and no creep of it to compare. The 1st joint's creep is the interplay of the "
        "hysteresis restoring torque and the friction sigmoid, which has no stiction (as the paper "
        f"notes); the motors stay within one encoder count of their final values after {settle_txt}.",
    ]
