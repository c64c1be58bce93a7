"""Fig. 2: the characteristic polynomial derived from (18)-(22) equals the closed loop's eigenvalues."""
import numpy as np
import pytest

from host.study import rootlocus
from host.control.params import load_joint_params
from sim_plant.robot import load_robot


@pytest.fixture(scope="module")
def lin():
    return rootlocus.linear_joint(load_joint_params()[0], load_robot("paper2link"))


def closed_loop_eigenvalues(lin: dict, kp: float) -> np.ndarray:
    """State space of the linear joint with u = Kp tau~/K, tau~' = L (K(theta - q) - tau~)."""
    K, H, J, B, L = (lin[k] for k in ("K_nm_per_rad", "H_kgm2", "J_kgm2", "B_nms_per_rad", "L_per_s"))
    # x = [q, dq, theta, dtheta, tau~]
    A = np.array([
        [0, 1, 0, 0, 0],
        [-K / H, 0, K / H, 0, 0],                       # H ddq = K (theta - q), eq. (18)
        [0, 0, 0, 1, 0],
        [K / J, 0, -K / J, -B / J, kp / (K * J)],        # J ddtheta = u - B dtheta - K (theta - q), eq. (19)
        [-L * K, 0, L * K, 0, -L],                      # eq. (12) on tau = K (theta - q)
    ])
    return np.sort_complex(np.linalg.eigvals(A))


@pytest.mark.parametrize("kp", [1.3, 74.5, 1e3, 1e4])
def test_derived_polynomial_roots_are_the_closed_loop_eigenvalues(lin, kp):
    rl = rootlocus.root_locus(load_joint_params()[0], load_robot("paper2link"), kp_range=(kp, kp), n=1)
    roots = rl["derived"]["roots"][0]
    eig = closed_loop_eigenvalues(lin, kp)
    np.testing.assert_allclose(np.sort_complex(roots), eig, rtol=1e-6, atol=1e-6)


def test_nominal_plant_zeros_are_the_link_resonance(lin):
    rl = rootlocus.root_locus(load_joint_params()[0], load_robot("paper2link"), n=2)
    w = np.sqrt(lin["K_nm_per_rad"] / lin["H_kgm2"])
    np.testing.assert_allclose(np.sort(np.abs(rl["nominal_zeros"].imag)), [w, w], rtol=1e-9)
    assert np.all(np.abs(rl["nominal_zeros"].real) < 1e-9 * w)
