"""Plant simulator of flexible-joint arms: the paper's two-link arm (Sec. V) and any serial arm
from a URDF, one plant for all of them.

params      plant.toml's sections: load_plant_params(), PlantParams, ParameterError (Table II)
robot       a robot from robots/NAME/robot.toml (URDF + drive per joint): load_robot("ur5")
paper_urdf  the paper's arm as a URDF and as a Robot of any plant.toml: paper_robot(params)
dynamics    eq. (1): RNEA/CRBA on the kinematic tree, the planar two-joint form, inverse dynamics
friction    f(dtheta), eqs. (3)-(4)
hysteresis  forward torsion model, eqs. (14)-(16) plus joint damping
plant       Plant (step-wise, zero-order-hold torque), free_fall (Fig. 5), open_loop_theta, RK4
encoder     floor quantizer, 16384 counts/rev
bench       bench_plant(): the free fall's wall time; compare_with_two_link()
reference   the former written-out 2-link plant: the tests' and the bench's reference only
robots/     one folder per robot: robot.toml, URDF (or its package), plant.toml, control.toml
"""
