"""Encoder quantizer (sim_plant.encoder, ARCHITECTURE.md): 16384 counts/rev, floor, int64."""
from __future__ import annotations

import numpy as np
import pytest

from sim_plant.encoder import count_to_rad, rad_to_count, rad_to_count_nb
from sim_plant.params import load_plant_params
from sim_plant.paper_urdf import paper_robot
from sim_plant.plant import Plant

CPR = 16384
STEP_RAD = 2 * np.pi / CPR


def test_parameter_file_gives_14_bit_per_revolution():
    assert load_plant_params().encoder.counts_per_rev == CPR == 2**14


def test_one_revolution_is_16384_counts():
    assert rad_to_count(2 * np.pi + 0.5 * STEP_RAD, CPR) == CPR
    assert rad_to_count(-2 * np.pi + 0.5 * STEP_RAD, CPR) == -CPR


def test_quantizer_is_floor_not_round():
    assert rad_to_count(0.99 * STEP_RAD, CPR) == 0
    assert rad_to_count(1.01 * STEP_RAD, CPR) == 1
    assert rad_to_count(-1e-9, CPR) == -1  # floor goes to -inf, truncation would give 0
    assert rad_to_count(-1.01 * STEP_RAD, CPR) == -2


def test_counts_are_int64_multi_turn():
    c = rad_to_count(np.array([100.0, -100.0]), CPR)
    assert c.dtype == np.int64
    np.testing.assert_array_equal(c, np.floor(np.array([100.0, -100.0]) / (2 * np.pi) * CPR))
    assert abs(int(c[0])) > CPR  # many turns, no wrap


def test_segment_midpoints_round_trip_through_decode():
    k = np.arange(-3 * CPR, 3 * CPR)
    np.testing.assert_array_equal(rad_to_count(count_to_rad(k, CPR) + 0.5 * STEP_RAD, CPR), k)


def test_quantization_error_is_within_one_count_below():
    theta = np.random.default_rng(3).uniform(-20, 20, 10000)
    err = theta - count_to_rad(rad_to_count(theta, CPR), CPR)
    assert err.min() >= 0.0 and err.max() < STEP_RAD * (1 + 1e-9)


def test_numba_quantizer_equals_numpy_quantizer():
    theta = np.random.default_rng(4).uniform(-20, 20, 2000)
    np.testing.assert_array_equal([rad_to_count_nb(t, float(CPR)) for t in theta], rad_to_count(theta, CPR))


def test_plant_reports_the_floor_quantized_motor_angle():
    plant = Plant(paper_robot(load_plant_params()), q0_rad=[0.3, -1.2], theta0_rad=[0.3 + 1e-4, -1.2])
    counts = plant.encoder_counts()
    assert counts.dtype == np.int64 and counts.shape == (2,)
    np.testing.assert_array_equal(counts, np.floor(plant.theta_rad / (2 * np.pi) * CPR).astype(np.int64))
    assert count_to_rad(counts, CPR) == pytest.approx(plant.theta_rad, abs=STEP_RAD)
