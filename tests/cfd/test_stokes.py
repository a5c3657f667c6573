"""Stokes' second problem on a heaving, deforming grid (cfd.stokes): the moving-wall case with an
exact wall shear that found issue 17's friction excess (the lagged absolute flux)."""

import numpy as np
import pytest

from cfd.stokes import oscillating_plate, stokes_friction, stokes_velocity


def test_exact_solution_is_stokes():
    """u solves ∂u/∂t = ν ∂²u/∂ζ² and the friction is ν ∂u/∂|ζ| at the wall, both sides."""
    re, n, t, z = 1e4, 4.0, 0.13, np.linspace(0.0005, 0.01, 7)
    h = 1e-6
    ut = (stokes_velocity(z, t + h, re, n) - stokes_velocity(z, t - h, re, n)) / (2 * h)
    uzz = (stokes_velocity(z + h, t, re, n) - 2 * stokes_velocity(z, t, re, n)
           + stokes_velocity(z - h, t, re, n)) / h ** 2
    np.testing.assert_allclose(ut, uzz / re, rtol=1e-4, atol=1e-6)
    dudz = (stokes_velocity(h, t, re, n) - stokes_velocity(0.0, t, re, n)) / h
    assert stokes_friction(t, re, n, 2.0) == pytest.approx(2 * 2.0 * dudz / re, rel=1e-3)


def test_heaving_plate_matches_the_exact_shear_as_without_heave():
    """At the fin's Re 10⁴, n 4, tip heave 0.05 in a unit stream, 40 Euler steps a period: the
    heave and the grid's deformation add nothing to the error of the fixed plate (measured rms
    0.042 / 0.041 of the amplitude, mean 0.004); the lagged absolute flux of before issue 17
    misses it by 0.17 rms and a mean of 4 % (the spurious friction of the moving fin)."""
    moving = oscillating_plate()
    fixed = oscillating_plate(heave=0.0)
    old = oscillating_plate(convecting_flux="absolute", continuity_fix=False)
    assert moving.rms_error_over_amplitude < 0.06
    assert moving.rms_error_over_amplitude < 1.1 * fixed.rms_error_over_amplitude
    assert abs(moving.mean_over_amplitude) < 0.01
    assert abs(moving.amplitude_error_pct) < 2.0 and abs(moving.phase_error_deg) < 5.0
    assert old.rms_error_over_amplitude > 2.5 * moving.rms_error_over_amplitude
    assert abs(old.mean_over_amplitude) > 0.02


def test_outer_correctors_agree_and_the_error_is_eulers():
    """PIMPLE's outer passes (n_outer 3) give the same answer (the first pass's flux is now
    consistent), and 4x the steps cut the error about in half or more (Euler, first order)."""
    base = oscillating_plate()
    outer = oscillating_plate(n_outer=3)
    fine = oscillating_plate(steps_per_period=160)
    assert abs(outer.rms_error_over_amplitude - base.rms_error_over_amplitude) < 0.005
    assert fine.rms_error_over_amplitude < 0.6 * base.rms_error_over_amplitude


def test_bdf2_is_second_order_on_the_heaving_grid_and_euler_first():
    """Issue 17: BDF2 with the GCL grid flux (3/2 swept^{n+1} − 1/2 sweptⁿ)/Δt and one PIMPLE
    outer pass, 20/40/80 steps a period: measured order 2.05 (Euler 0.99 with the same outer
    pass, 1.26 without; BDF2 without the outer pass 1.75)."""
    from cfd.stokes import temporal_order

    bdf2 = temporal_order("bdf2", n_outer=2)
    euler = temporal_order("euler", n_outer=2)
    assert 1.8 < bdf2["order"] < 2.3, bdf2
    assert 0.8 < euler["order"] < 1.2, euler
    assert bdf2["rms_error_over_amplitude"][1] < 0.5 * euler["rms_error_over_amplitude"][1]


@pytest.mark.parametrize("scheme", ["euler", "bdf2"])
def test_free_stream_on_a_deforming_grid_is_kept_by_either_scheme(scheme):
    """The GCL: uniform flow stays uniform on the deforming box (validate's case) with BDF2's
    grid flux as with Euler's."""
    from cfd.grid import box_grid
    from cfd.metrics import Geometry
    from cfd.solver import Solver, flat_plate_bcs
    from cfd.validate import wavy_vertices

    g = box_grid((10, 3, 8), (2.0, 0.5, 1.5))
    s = Solver(Geometry.from_vertices(g.X), np.zeros((10, 3, 9), dtype=bool),
               flat_plate_bcs("symmetry"), re=100.0, dt=0.05, t_ramp=0.0, time_scheme=scheme)
    s.set_uniform(1.0)
    for k in range(1, 11):
        s.step(wavy_vertices(g.X, k * s.dt))
    inner = s.u[:, 1:-1, 1:-1, 1:-1]
    assert np.abs(inner[0] - 1.0).max() < 1e-10 and np.abs(inner[1:]).max() < 1e-10
