"""Plant parameter file and its validation (sim_plant.params)."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from sim_plant.params import (DEFAULT_PARAMS_PATH, P_ETA, P_FC, P_J, P_K1, P_L, P_LC, P_M1, P_M2, PACKED_SIZE,
                              EncoderParams, JointParams, LinkParams, MotorParams, ParameterError, PlantParams,
                              load_plant_params, pack)

TOML = DEFAULT_PARAMS_PATH.read_text()


def write_variant(tmp_path, old: str, new: str):
    assert old in TOML, old
    path = tmp_path / "plant.toml"
    path.write_text(TOML.replace(old, new, 1))
    return path


def test_default_file_holds_table_ii():
    p = load_plant_params()
    assert (p.links.mass_kg, p.links.length_m, p.links.inertia_kgm2, p.links.gravity_m_s2) == (10.0, 0.5, 0.5, 9.8)
    assert p.links.com_m == 0.25 and p.links.mass_convention == "equal"
    np.testing.assert_array_equal(p.motor.inertia_kgm2, [1.0, 1.0])
    np.testing.assert_array_equal(p.motor.coulomb_nm, [10.0, 10.0])
    np.testing.assert_array_equal(p.motor.stribeck_nm, [5.0, 5.0])
    np.testing.assert_array_equal(p.motor.stribeck_shape, [-2.0, -2.0])
    np.testing.assert_array_equal(p.motor.sigmoid_gamma_s_per_rad, [500.0, 500.0])
    np.testing.assert_array_equal(p.joint.k1_nm_per_deg, [300.0, 300.0])
    np.testing.assert_array_equal(p.joint.k3_nm_per_deg3, [50000.0, 50000.0])
    np.testing.assert_array_equal(p.joint.weight, [0.4, 0.4])
    np.testing.assert_array_equal(p.joint.eta, [1.5, 1.5])
    assert p.encoder.counts_per_rev == 16384


def test_loading_an_explicit_path_equals_the_default(tmp_path):
    path = tmp_path / "copy.toml"
    path.write_text(TOML)
    assert load_plant_params(path) == load_plant_params() == load_plant_params(str(path))


def test_mass_conventions_give_the_link_masses():
    p = load_plant_params()
    assert p.links.masses_kg == (10.0, 10.0)
    assert p.with_overrides(links={"mass_convention": "half"}).links.masses_kg == (10.0, 5.0)


@pytest.mark.parametrize("old,new,field", [
    ("weight = [0.4, 0.4]", "weight = [0.4, 0.0]", "joint.weight[1]"),
    ("weight = [0.4, 0.4]", "weight = [1.4, 0.4]", "joint.weight[0]"),
    ("mass_kg = 10.0", "mass_kg = -1.0", "links.mass_kg"),
    ("mass_kg = 10.0", 'mass_kg = "ten"', "links.mass_kg"),
    ("eta = [1.5, 1.5]", "eta = [0.0, 1.5]", "joint.eta[0]"),
    ("eta = [1.5, 1.5]", "eta = [1.5, 1.5, 1.5]", "joint.eta"),
    ("eta = [1.5, 1.5]", "eta = 1.5", "joint.eta"),
    ('mass_convention = "equal"', 'mass_convention = "double"', "links.mass_convention"),
    ("stribeck_shape = [-2.0, -2.0]", "stribeck_shape = [0.0, -2.0]", "motor.stribeck_shape"),
    ("inertia_kgm2 = [1.0, 1.0]", "inertia_kgm2 = [1.0, 0.0]", "motor.inertia_kgm2[1]"),
    ("counts_per_rev = 16384", "counts_per_rev = 16384.5", "encoder.counts_per_rev"),
    ("k1_nm_per_deg = [300.0, 300.0]", "k1_nm_per_degree = [300.0, 300.0]", "joint.k1_nm_per_deg"),
])
def test_invalid_field_raises_parameter_error_naming_the_field(tmp_path, old, new, field):
    with pytest.raises(ParameterError) as exc:
        load_plant_params(write_variant(tmp_path, old, new))
    msg = str(exc.value)
    assert "\n" not in msg
    assert msg.startswith(field) or field in msg


def test_range_message_states_the_allowed_range():
    with pytest.raises(ParameterError, match=r"joint\.weight\[0\].*\(0, 1\]"):
        load_plant_params().with_overrides(joint={"weight": [0.0, 0.4]})


def test_parameter_error_is_a_value_error():
    assert issubclass(ParameterError, ValueError)


def test_missing_file_and_bad_toml_raise_parameter_error(tmp_path):
    with pytest.raises(ParameterError, match="not found"):
        load_plant_params(tmp_path / "nope.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("[links\nmass_kg = 1")
    with pytest.raises(ParameterError, match="not valid TOML"):
        load_plant_params(bad)


def test_overrides_are_validated_copies_and_leave_the_original_unchanged():
    p = load_plant_params()
    q = p.with_overrides(joint={"damping_nms_per_deg": [0.0, 0.0]})
    np.testing.assert_array_equal(q.joint.damping_nms_per_deg, [0.0, 0.0])
    np.testing.assert_array_equal(p.joint.damping_nms_per_deg, [1.0, 1.0])
    assert p != q
    with pytest.raises(ParameterError, match="joint.dampng"):
        p.with_overrides(joint={"dampng": [0.0, 0.0]})
    with pytest.raises(ParameterError):
        dataclasses.replace(p.links, mass_kg=0.0)  # replace() validates too


def test_parameters_are_immutable():
    p = load_plant_params()
    with pytest.raises(dataclasses.FrozenInstanceError):
        p.links.mass_kg = 1.0  # type: ignore[misc]
    with pytest.raises(ValueError):
        p.motor.coulomb_nm[0] = 0.0  # read-only array


def test_packed_array_layout():
    p = load_plant_params().with_overrides(links={"mass_convention": "half"},
                                           motor={"inertia_kgm2": [1.0, 2.0]}, joint={"eta": [1.5, 1.25]})
    a = pack(p)
    assert a.shape == (PACKED_SIZE,) and a.dtype == np.float64
    assert (a[P_M1], a[P_M2], a[P_L], a[P_LC]) == (10.0, 5.0, 0.5, 0.25)
    assert (a[P_J], a[P_J + 1]) == (1.0, 2.0)
    assert (a[P_FC], a[P_K1], a[P_ETA + 1]) == (10.0, 300.0, 1.25)


def test_as_dict_round_trips_through_the_constructor():
    p = load_plant_params()
    d = p.as_dict()
    rebuilt = PlantParams(links=LinkParams(**d["links"]), motor=MotorParams(**d["motor"]),
                          joint=JointParams(**d["joint"]), encoder=EncoderParams(**d["encoder"]))
    assert rebuilt == p
