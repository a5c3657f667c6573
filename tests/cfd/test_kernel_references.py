"""cfd.kernels' PISO pieces against their plain-numpy references (``*_np``), on random inputs.

Each reference does the kernel's floating-point operations in the same order (the same sums
left to right, the same products), only over whole arrays instead of cell by cell, so the two
are held equal bit for bit; where a reference is also checked against its equation (the
Gauss–Seidel sweep converging to the momentum solution, u = HbyA − rA ∇p), that check has a
round-off tolerance of its own.  Grids are a few cells (5 × 4 × 6), so this file costs well
under a second once the kernels are compiled."""

from __future__ import annotations

import numpy as np
import pytest

from cfd.kernels import (
    compute_hbya,
    compute_hbya_np,
    correct_flux,
    correct_flux_np,
    correct_velocity,
    correct_velocity_np,
    fill_ghosts,
    fill_ghosts_np,
    fix_boundary_flux,
    fix_boundary_flux_np,
    momentum_residual,
    momentum_residual_np,
    pressure_coefficients,
    pressure_coefficients_np,
    rb_gauss_seidel,
    rb_gauss_seidel_np,
    zero_blocked,
    zero_blocked_np,
)
from cfd.pressure import SIDES, PressureSolver

SHAPE = (5, 4, 6)


def _faces(shape=SHAPE):
    ni, nj, nk = shape
    return (ni + 1, nj, nk), (ni, nj + 1, nk), (ni, nj, nk + 1)


def _system(rng, shape=SHAPE):
    """A random momentum system on ``shape`` cells: u with ghosts, a_P (per component) larger
    than Σ|a_nb| (diagonally dominant, as V/Δt makes the solver's), b, ∇p, V."""
    ni, nj, nk = shape
    u = rng.standard_normal((3, ni + 2, nj + 2, nk + 2))
    anb = -rng.uniform(0.0, 1.0, (6, ni, nj, nk))
    aP = -anb.sum(axis=0) + rng.uniform(0.5, 1.5, (3, ni, nj, nk))
    b = rng.standard_normal((3, ni, nj, nk))
    gradp = rng.standard_normal((3, ni, nj, nk))
    V = rng.uniform(0.5, 2.0, (ni + 2, nj + 2, nk + 2))
    return u, aP, anb, b, gradp, V


def test_fill_ghosts_equals_its_reference():
    rng = np.random.default_rng(1)
    u = rng.standard_normal((3, SHAPE[0] + 2, SHAPE[1] + 2, SHAPE[2] + 2))
    kind = rng.random((6, 3)) < 0.5
    kind[0], kind[1] = True, False              # both kinds on both x sides, for sure
    val = rng.standard_normal((6, 3))
    ref = fill_ghosts_np(u, kind, val)
    fill_ghosts(u, kind, val)
    assert np.array_equal(u, ref)
    assert np.array_equal(ref[:, 0, 1:-1, 1:-1], 2 * val[0][:, None, None] - ref[:, 1, 1:-1, 1:-1])
    assert np.array_equal(ref[:, -1], ref[:, -2])


@pytest.mark.parametrize("colour", [0, 1])
def test_one_colour_of_red_black_gauss_seidel_equals_its_reference(colour):
    rng = np.random.default_rng(2 + colour)
    u, aP, anb, b, gradp, V = _system(rng)
    ref = rb_gauss_seidel_np(u, aP, anb, b, gradp, V, colour)
    before = u.copy()
    rb_gauss_seidel(u, aP, anb, b, gradp, V, colour)
    assert np.array_equal(u, ref)
    changed = (u != before).any(axis=0)[1:-1, 1:-1, 1:-1]
    i, j, k = np.indices(SHAPE)
    assert np.array_equal(changed, (i + j + k + colour) % 2 == 0)   # that colour, and only it


def test_red_black_sweeps_converge_to_the_momentum_solution():
    """The reference itself against its equation: red then black, repeated, solves
    a_P u + Σ a_nb u_nb = b − V ∇p (diagonally dominant: a contraction; 40 sweeps bring the
    residual from O(1) to ~1e-14, measured, of a system whose terms are O(10))."""
    rng = np.random.default_rng(4)
    u, aP, anb, b, gradp, V = _system(rng)
    kernel_u = u.copy()
    for _ in range(40):
        u = rb_gauss_seidel_np(rb_gauss_seidel_np(u, aP, anb, b, gradp, V, 0),
                               aP, anb, b, gradp, V, 1)
        rb_gauss_seidel(kernel_u, aP, anb, b, gradp, V, 0)
        rb_gauss_seidel(kernel_u, aP, anb, b, gradp, V, 1)
    assert np.array_equal(kernel_u, u)
    assert np.abs(momentum_residual_np(u, aP, anb, b, gradp, V)).max() < 1e-12


def test_momentum_residual_equals_its_reference():
    u, aP, anb, b, gradp, V = _system(np.random.default_rng(5))
    out = np.empty_like(b)
    momentum_residual(u, aP, anb, b, gradp, V, out)
    assert np.array_equal(out, momentum_residual_np(u, aP, anb, b, gradp, V))


def test_compute_hbya_equals_its_reference_and_recovers_the_momentum_solution():
    rng = np.random.default_rng(6)
    u, aP, anb, b, gradp, V = _system(rng)
    hbya = np.full_like(u, 7.0)
    rA = np.full(V.shape, 7.0)
    compute_hbya(u, aP, anb, b, V, hbya, rA)
    h_ref, rA_ref = compute_hbya_np(u, aP, anb, b, V)
    assert np.array_equal(hbya[:, 1:-1, 1:-1, 1:-1], h_ref)
    assert np.array_equal(rA[1:-1, 1:-1, 1:-1], rA_ref)
    ghost = np.ones(V.shape, dtype=bool)
    ghost[1:-1, 1:-1, 1:-1] = False
    assert np.all(hbya[:, ghost] == 7.0) and np.all(rA[ghost] == 7.0)   # ghosts not written
    # the equation behind it: where u solves the momentum rows (b := A u + V ∇p), HbyA − rA ∇p
    # is u again (round-off of a few terms of size ~10 against |u| ~ 1)
    b_exact = b - momentum_residual_np(u, aP, anb, b, gradp, V)
    h, r = compute_hbya_np(u, aP, anb, b_exact, V)
    np.testing.assert_allclose(h - r * gradp, u[:, 1:-1, 1:-1, 1:-1], rtol=0, atol=1e-13)


def test_pressure_coefficients_equal_their_reference():
    rng = np.random.default_rng(7)
    ni, nj, nk = SHAPE
    rA = rng.uniform(0.5, 2.0, (ni + 2, nj + 2, nk + 2))
    fi, fj, fk = _faces()
    g = tuple(rng.uniform(0.5, 2.0, f + (3,)) for f in (fi, fj, fk))
    walls = tuple(rng.random(f) < 0.2 for f in (fi, fj, fk))
    blocked = rng.random(fk) < 0.2
    eps = 1e-9
    out = tuple(np.full(f, np.nan) for f in (fi, fj, fk))
    pressure_coefficients(rA, *g, blocked, *walls, eps, *out)
    ref = pressure_coefficients_np(rA, g, blocked, walls, eps)
    for a, r in zip(out, ref, strict=True):
        assert np.array_equal(a, r)
    assert np.all(ref[2][blocked] == 0.0)


def test_fix_boundary_flux_equals_its_reference():
    rng = np.random.default_rng(8)
    ni, nj, nk = SHAPE
    faces = _faces()
    F = tuple(rng.standard_normal(f) for f in faces)
    closed = tuple(rng.random(f) < 0.3 for f in faces)
    blocked = rng.random(faces[2]) < 0.3
    wall_flux = rng.standard_normal(faces[2])
    u = rng.standard_normal((3, ni + 2, nj + 2, nk + 2))   # read by neither: a hook, see kernel
    S = tuple(rng.standard_normal(f + (3,)) for f in faces)
    kind = np.ones((6, 3), dtype=np.bool_)
    ref = fix_boundary_flux_np(F, blocked, wall_flux, closed)
    fix_boundary_flux(*F, u, *S, kind, blocked, wall_flux, *closed)
    for a, r in zip(F, ref, strict=True):
        assert np.array_equal(a, r)


@pytest.mark.parametrize("pdir", [[False, True, False, False, True, False],
                                  [True, False, True, True, False, True]])
def test_correct_flux_equals_its_reference(pdir):
    rng = np.random.default_rng(9)
    ni, nj, nk = SHAPE
    faces = _faces()
    F = tuple(rng.standard_normal(f) for f in faces)
    c = tuple(rng.uniform(0.5, 2.0, f) for f in faces)
    p = rng.standard_normal((ni + 2, nj + 2, nk + 2))
    pdir = np.array(pdir, dtype=np.bool_)
    before = tuple(f.copy() for f in F)
    ref = correct_flux_np(F, p, c, pdir)
    correct_flux(*F, p, *c, pdir, ~pdir)
    for d, (a, r, b0) in enumerate(zip(F, ref, before, strict=True)):
        assert np.array_equal(a, r)
        kept = np.moveaxis(a == b0, d, 0).all(axis=(1, 2))   # faces left as they were
        assert list(kept[[0, -1]]) == [not pdir[2 * d], not pdir[2 * d + 1]]
        assert not kept[1:-1].any()


def test_correct_velocity_equals_its_reference():
    rng = np.random.default_rng(10)
    ni, nj, nk = SHAPE
    hbya = rng.standard_normal((3, ni + 2, nj + 2, nk + 2))
    rA = rng.uniform(0.5, 2.0, (ni + 2, nj + 2, nk + 2))
    gradp = rng.standard_normal((3, ni, nj, nk))
    u = np.full_like(hbya, 7.0)
    correct_velocity(u, hbya, rA, gradp)
    assert np.array_equal(u[:, 1:-1, 1:-1, 1:-1], correct_velocity_np(hbya, rA, gradp))
    assert np.all(u[:, 0] == 7.0) and np.all(u[:, :, :, -1] == 7.0)


def test_zero_blocked_equals_its_reference():
    rng = np.random.default_rng(11)
    Dk = rng.standard_normal(_faces()[2])
    blocked = rng.random(Dk.shape) < 0.3
    ref = zero_blocked_np(Dk, blocked)
    zero_blocked(Dk, blocked)
    assert np.array_equal(Dk, ref) and np.all(Dk[blocked] == 0.0) and np.any(Dk != 0.0)


def _pressure_matrix_np(ci, cj, ck, pdir, diag_extra):
    """Plain-numpy reference of ``cfd.pressure._assemble``: the 7-point matrix of
    −Σ_f c_f (p_N − p_P) (docs/cfd.md), dense.  Row P: −c_f towards each neighbour N inside the
    domain, and a diagonal of ``diag_extra`` + Σ c_f over those faces + 2 c_f over the domain
    faces of the sides where p is prescribed (the ghost p_G = 2 p_b − p_P), the six sides in
    ``SIDES`` order (the kernel's order of summation)."""
    shape = ck.shape[:2] + (ci.shape[2],)
    idx = np.arange(np.prod(shape)).reshape(shape)
    A = np.zeros((idx.size, idx.size))
    diag = diag_extra.reshape(shape).copy()
    faces = (ci, ci, cj, cj, ck, ck)
    for side in range(6):
        d, high = divmod(side, 2)
        n = shape[d]
        own = [slice(None)] * 3
        own[d] = slice(1, n + 1) if high else slice(0, n)   # the face on that side of each cell
        c = faces[side][tuple(own)]
        inside = np.zeros(shape, dtype=bool)
        beyond = [slice(None)] * 3
        beyond[d] = slice(0, n - 1) if high else slice(1, n)
        inside[tuple(beyond)] = True
        neighbour = np.roll(idx, -1 if high else 1, axis=d)
        A[idx[inside], neighbour[inside]] = -c[inside]
        diag = np.where(inside, diag + c, np.where(pdir[side], diag + 2.0 * c, diag))
    A[idx.ravel(), idx.ravel()] = diag.ravel()
    return A


@pytest.mark.parametrize("dirichlet", [(0, 1, 0, 0, 0, 0), (1, 0, 0, 1, 1, 0), (0,) * 6])
def test_pressure_assembly_equals_its_reference(dirichlet):
    """``PressureSolver.assemble`` (the numba ``_assemble``) writes exactly the reference matrix
    into its CSR pattern and stencil form, bit for bit (the same sums in the same order),
    with a blocked face (c = 0) and, with no Dirichlet side, the pinned cell 0."""
    rng = np.random.default_rng(12)
    ni, nj, nk = SHAPE
    ci, cj, ck = (rng.uniform(0.1, 2.0, f) for f in _faces())
    ck[1, 1, 2] = 0.0
    ps = PressureSolver(SHAPE, dict(zip(SIDES, dirichlet, strict=True)), method="direct")
    ps.assemble(ci, cj, ck)
    ref = _pressure_matrix_np(ci, cj, ck, np.array(dirichlet, dtype=bool), ps.diag_extra)
    assert np.array_equal(ps.A.toarray(), ref)
    assert np.array_equal(ps.st[0], np.diag(ref))
    idx = np.arange(ni * nj * nk).reshape(SHAPE)
    for d, step in enumerate((nj * nk, nk, 1)):          # couplings to the i-, j-, k- cells
        low = np.take(idx, np.arange(1, SHAPE[d]), axis=d).ravel()
        coupling = np.zeros(idx.size)
        coupling[low] = -ref[low, low - step]
        assert np.array_equal(ps.st[1 + d], coupling)
    assert (ps.diag_extra[0] > 0) == (not any(dirichlet))
