"""Plant simulator of the two-link flexible-joint arm (the paper's Sec. V example).

params      Table II parameters: load_plant_params(), PlantParams, ParameterError
rigid_body  H(q), C(q, dq), G(q) of eq. (1) (numpy for the host, numba for the kernel)
friction    f(dtheta), eqs. (3)-(4)
hysteresis  forward torsion model, eqs. (14)-(16) plus joint damping
plant       Plant (step-wise, zero-order-hold torque) and free_fall (Fig. 5), RK4 kernel
encoder     floor quantizer, 16384 counts/rev
bench       bench_plant(): wall time of the 900 s free fall; bench_arm_plant() for an n-joint arm
narm        n-joint arms from a URDF: load_robot("ur5"), ArmPlant, arm_free_fall (robots/NAME/)
"""
