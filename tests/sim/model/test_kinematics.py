"""Ray angles against values computed by hand from Eqs. 3.1, 3.2, 4.20 and 2.3."""

import math

import numpy as np
import pytest

from sim.core.errors import InputError
from sim.model.kinematics import check_servo_range, ray_amplitudes_deg, ray_angles_deg, start_ramp

# Θ at the fin ends (s = 0 and s = fL): asin[(1 − 0.905·0.25)·sin 45°] = asin(0.547124) = 33.170°
END_AMPLITUDE_45 = 33.1703


def test_amplitude_envelope_ends_and_middle():
    theta = ray_amplitudes_deg(45.0)
    assert theta.shape == (17,)
    assert theta[0] == pytest.approx(END_AMPLITUDE_45, abs=1e-3)
    assert theta[-1] == pytest.approx(END_AMPLITUDE_45, abs=1e-3)
    assert theta[8] == pytest.approx(45.0, abs=1e-12)  # mid-fin ray carries θmax
    assert np.all(np.diff(theta[:9]) > 0) and np.allclose(theta, theta[::-1])


def test_forward_wave_quarter_period():
    # t = 0.25 s at N = 1 Hz: phase 2π(i−1)/16 − π/2
    theta = ray_angles_deg(0.25, 1.0, 45.0)
    assert theta[0] == pytest.approx(-END_AMPLITUDE_45, abs=1e-3)  # sin(−π/2) = −1
    assert theta[8] == pytest.approx(45.0, abs=1e-9)  # sin(π − π/2) = +1
    assert theta[16] == pytest.approx(-END_AMPLITUDE_45, abs=1e-3)
    assert theta[4] == pytest.approx(0.0, abs=1e-9)  # sin(π/2 − π/2) = 0
    # ray 3: s = fL/8, Θ = asin[(1 − 0.905·0.140625)·sin45°], phase π/4 − π/2
    expected = math.degrees(math.asin((1 - 0.905 * 0.375**2) * math.sin(math.radians(45))))
    assert theta[2] == pytest.approx(expected * math.sin(-math.pi / 4), abs=1e-9)


def test_reversed_wave_and_wave_direction():
    forward = ray_angles_deg(0.25, 1.0, 45.0)
    reverse = ray_angles_deg(0.25, -1.0, 45.0)
    assert reverse[0] == pytest.approx(END_AMPLITUDE_45, abs=1e-3)
    assert reverse[8] == pytest.approx(-45.0, abs=1e-9)
    # The crest moves towards the tail (higher ray index) for N > 0 and towards the head for N < 0.
    t = np.array([0.0, 0.05])
    crest_fwd = np.argmax(ray_angles_deg(t, 1.0, 30.0), axis=1)
    crest_rev = np.argmax(ray_angles_deg(t, -1.0, 30.0), axis=1)
    assert crest_fwd[1] > crest_fwd[0]
    assert crest_rev[1] < crest_rev[0]
    assert not np.allclose(forward, reverse)


def test_zero_frequency_is_a_flat_fin_at_the_centre():
    theta = ray_angles_deg(np.array([0.0, 0.3, 1.7]), 0.0, 45.0, center_deg=12.5)
    assert theta.shape == (3, 17)
    assert np.all(theta == 12.5)


def test_center_of_oscillation_shifts_every_ray():
    base = ray_angles_deg(0.1, 1.0, 30.0)
    shifted = ray_angles_deg(0.1, 1.0, 30.0, center_deg=-15.0)
    assert np.allclose(shifted - base, -15.0)


def test_vectorised_over_time_and_periodic():
    t = np.linspace(0.0, 2.0, 41)
    theta = ray_angles_deg(t, 1.0, 45.0)
    assert theta.shape == (41, 17)
    assert np.allclose(theta[0], theta[20], atol=1e-9)  # period 1 s
    assert np.allclose(theta[5], ray_angles_deg(t[5], 1.0, 45.0))


def test_start_ramp_eq_2_3():
    ramp = start_ramp(np.array([0.0, 0.5, 1.0, 3.0]), 1.0)
    assert ramp == pytest.approx([0.0, 0.5, 1.0, 1.0])
    theta = ray_angles_deg(np.array([0.0, 0.5, 2.0]), 1.0, 45.0, ramp_s=1.0)
    assert np.allclose(theta[0], 0.0)
    assert np.allclose(theta[1], 0.5 * ray_angles_deg(0.5, 1.0, 45.0))


def test_servo_range_is_an_error_not_a_clip():
    check_servo_range(45.0, 30.0, 75.0)
    with pytest.raises(InputError, match="servo range"):
        check_servo_range(45.0, 31.0, 75.0)
    with pytest.raises(InputError, match="servo range"):
        check_servo_range(60.0, -20.0, 75.0)
    with pytest.raises(InputError):
        check_servo_range(-5.0, 0.0, 75.0)
