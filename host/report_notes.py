"""Explanations printed under REPORT.md's claims table: why a result differs from the paper.

These are reasons, not results: every number in the report comes from metrics.json.
"""
NOTES: list[str] = [
    "- **The figures of the paper are not available** (the source has empty image slots), so only "
    "the claims made in its text can be compared, not curves or magnitudes read off plots.",
    "- **FF-only runs are open loop on a plant with a continuum of equilibria**: with u = tau_ff the "
    "position is not held by anything but friction, so any torque mismatch integrates into a drift. "
    "The mismatches here are the ones eq. (8) itself makes: f(dq_r) stands in for f(dtheta) "
    "(the sigmoid of eq. (4) has a slope of about 2,500 Nm s/rad at rest, so the small difference "
    "between dtheta_r and dq_r at the start and end of every motion is worth several Nm), and the "
    "joint damping D that the plant has (Sec. V) is not in chi. Control I's FF is more sensitive to "
    "that than Control II's because it moves the motor through the torsion as well.",
    "- **The PD of Table I is very soft if read in Nm/rad** (Kp = 1.3 Nm/rad against ~100 Nm of "
    "gravity torque and 10 Nm of Coulomb friction): the feedback barely changes the FF result, so "
    "orderings between FF, FF+PD and FF+PD+VS are decided by small differences. Read in Nm/deg "
    "(74.5 Nm/rad) the feedback matters; the sensitivity table shows both.",
    "- **Feed-forward timing**: the drivers apply a command one period after computing it (zero-order "
    "hold, ARCHITECTURE.md), so the streamed FF torques are evaluated 1.5 periods ahead "
    "(host/feedforward.py, align_to_actuation). The paper's continuous-time simulation has no such delay.",
    "- **Why Control I is not the most accurate here**: its transformation itself is right (in "
    "I.full the plant torsion follows chi^-1(tau_r) to 0.005 deg RMS), but its link error is the "
    "motor's tracking error theta_r - theta, and a PD that soft does not hold the motor on theta_r "
    "against the friction model's mismatch at every start and stop of the motion (f(dq_r) for "
    "f(dtheta), eq. (8)); near rest the sigmoid friction is a 2,500 Nm s/rad damper, so the error "
    "creeps away slowly instead of being corrected. Control II's reduced FF splits the same "
    "mismatch between link and motor by their inertias and loses less.",
    "- **The free fall** depends only on the plant (Table II) and the mass convention, not on the "
    "controllers. With m1 = m2 = m the 2nd joint hardly moves at all: its motor inertia (1 kg m^2) "
    "adds to h22 and the initial relative acceleration of the elbow is only about 0.5 rad/s^2, "
    "which 10 Nm of Coulomb friction then holds; so there is no ~9 deg creep of joint 2 to see, and "
    "the 'stops earlier' claim cannot be judged. The 1st joint's creep is the interplay of the "
    "hysteresis restoring torque and the friction sigmoid, which has no stiction (as the paper "
    "notes); it settles within one encoder count after about 320 s (680 s with m2 = m/2), not 900 s.",
]
