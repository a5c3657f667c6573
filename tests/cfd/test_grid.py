"""Grid generation: presets of Table 2.2, wall spacing, elliptic smoother (TTM)."""

import numpy as np
import pytest

from cfd.grid import PRESETS, EllipticSmoother, elliptic_residual_np, fit_vinokur, flat_plate_grid
from cfd.metrics import Geometry
from sim.core.errors import InputError


def test_thesis_preset_matches_table_2_2():
    g = flat_plate_grid("thesis", full_span=False)
    assert g.shape_points == (90, 40, 51)
    X = g.X
    assert X[0, 0, 0] == pytest.approx([-1.0, 0.0, -3.0])
    assert X[-1, -1, -1] == pytest.approx([4.0, 3.0, 3.0])
    i0, i1 = g.plate_i
    j0, j1 = g.plate_j
    assert i1 - i0 + 1 == 41 and j1 - j0 + 1 == 16        # body on 41 x 16 points
    assert X[i0, 0, 0, 0] == pytest.approx(0.0) and X[i1, 0, 0, 0] == pytest.approx(1.0)
    assert X[0, 0, g.plate_k, 2] == pytest.approx(0.0, abs=1e-15)
    dz = np.diff(X[0, 0, :, 2])
    dy = np.diff(X[0, :, 0, 1])
    assert dz.min() == pytest.approx(0.0015, rel=1e-4)    # minimum spacing 0.0015 in y and z
    assert dy.min() == pytest.approx(0.0015, rel=1e-4)
    assert g.blocked_k().sum() == 40 * 15


@pytest.mark.parametrize("preset", list(PRESETS))
def test_presets_are_valid(preset):
    g = flat_plate_grid(preset)
    G = Geometry.from_vertices(g.X)
    assert G.interior_V.min() > 0.0
    assert G.interior_V.sum() == pytest.approx(5.0 * 3.0 * 6.0, rel=1e-12)


def test_stretching_meets_spacing_and_is_smooth():
    x = fit_vinokur(40, 2.0, 0.001, 0.05)
    d = np.diff(x)
    assert d[0] == pytest.approx(0.001, rel=1e-5) and d[-1] == pytest.approx(0.05, rel=1e-5)
    ratio = d[1:] / d[:-1]
    # tanh stretching: the growth ratio itself varies smoothly (no kinks in the spacing)
    assert ratio.max() < 1.4 and np.abs(np.diff(ratio)).max() < 0.05


def test_unknown_preset_is_input_error():
    with pytest.raises(InputError):
        flat_plate_grid("huge")


def _bumped(g, amp):
    """Move the plate vertices up by a smooth bump (as the fins will), keep the rest."""
    X = g.X.copy()
    i0, i1 = g.plate_i
    j0, j1 = g.plate_j
    x = X[i0:i1 + 1, j0:j1 + 1, g.plate_k, 0]
    X[i0:i1 + 1, j0:j1 + 1, g.plate_k, 2] += amp * np.sin(np.pi * x) ** 2
    return X


def test_elliptic_smoother_keeps_algebraic_grid_and_wall_spacing():
    g = flat_plate_grid("small3d", full_span=False)
    sm = EllipticSmoother(g)
    # the algebraic grid is an exact solution with its own control functions
    Xm = np.concatenate([g.X[:, 1:2] * [1, -1, 1], g.X], axis=1)   # with the y=0 mirror image
    assert np.abs(elliptic_residual_np(Xm, sm.P)).max() < 1e-12
    X = g.X.copy()
    sm.smooth(X, tol=1e-13, max_sweeps=10)
    assert np.abs(X - g.X).max() < 1e-10
    # deform the plate: the smoother moves the interior, keeps cells valid and the wall spacing
    Xb = _bumped(g, 0.02)
    first = sm.smooth(Xb, tol=1e-7, max_sweeps=3000, block=20)
    assert Geometry.from_vertices(Xb).interior_V.min() > 0.0
    k = g.plate_k
    i0, i1 = g.plate_i
    mid = (i0 + i1) // 2
    dz_wall = Xb[mid, 3, k + 1, 2] - Xb[mid, 3, k, 2]
    assert dz_wall == pytest.approx(0.005, rel=0.2)
    # near-wall lines stay close to normal to the (bumped, locally tilted by < 4 deg) plate
    t = Xb[i0 + 3, 3, k + 1] - Xb[i0 + 3, 3, k]
    assert np.degrees(np.arctan2(abs(t[0]), t[2])) < 10.0
    # warm start: the next step's grid from this one converges in fewer sweeps
    Xc = Xb.copy()
    i0, i1 = g.plate_i
    Xc[i0:i1 + 1, :g.plate_j[1] + 1, k, 2] = _bumped(g, 0.021)[i0:i1 + 1, :g.plate_j[1] + 1, k, 2]
    second = sm.smooth(Xc, tol=1e-7, max_sweeps=3000, block=20)
    assert second < first


def test_numba_smoother_solves_the_numpy_reference_equations():
    """After the numba SOR converges on a deformed grid, the numpy TTM residual vanishes."""
    g = flat_plate_grid("small3d", full_span=False)
    sm = EllipticSmoother(g)
    X = _bumped(g, 0.01)
    sm.smooth(X, tol=1e-13, max_sweeps=6000, block=50)
    Xm = np.concatenate([X[:, 1:2] * [1, -1, 1], X], axis=1)
    res = elliptic_residual_np(Xm, sm.P)
    free = ~sm.fixed[1:-1, 1:-1, 1:-1]
    assert np.abs(res[free]).max() < 1e-9
    # and the deformation did something: the residual of the undeformed interior is not zero
    X0 = _bumped(g, 0.01)
    X0m = np.concatenate([X0[:, 1:2] * [1, -1, 1], X0], axis=1)
    assert np.abs(elliptic_residual_np(X0m, sm.P)[free]).max() > 1e-5
