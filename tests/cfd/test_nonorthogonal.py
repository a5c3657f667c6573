"""The explicit non-orthogonal part of the face pressure flux (Eq. 2.17's cross terms for the
pressure, ``Solver(nonorthogonal_correctors=K)``): numba equal to numpy, exact for a linear
pressure on a distorted grid, zero on an orthogonal one, and a lid-driven cavity on a strongly
skewed grid brought closer to Ghia's solution."""

import numpy as np

from cfd import operators as op
from cfd.grid import box_grid
from cfd.kernels import nonorthogonal_flux, nonorthogonal_flux_np
from cfd.metrics import Geometry
from cfd.validate import cavity_error_vs_ghia, lid_driven_cavity


def _distorted(n, seed=3, amp=0.03):
    rng = np.random.default_rng(seed)
    g = box_grid(n)
    return Geometry.from_vertices(g.X + amp * rng.standard_normal(g.X.shape))


def _masks(n, rng=None, p=0.0):
    ni, nj, nk = n
    shapes = ((ni + 1, nj, nk), (ni, nj + 1, nk), (ni, nj, nk + 1))
    if rng is None:
        return np.zeros(shapes[2], dtype=bool), [np.zeros(s, dtype=bool) for s in shapes]
    return rng.random(shapes[2]) < p, [rng.random(s) < p for s in shapes]


def test_nonorthogonal_flux_equals_numpy_reference():
    rng = np.random.default_rng(21)
    n = (6, 5, 7)
    G = _distorted(n)
    gradp = rng.standard_normal((3,) + n)
    rA = rng.random(tuple(m + 2 for m in n)) + 0.5
    blocked, closed = _masks(n, rng, 0.25)
    F = tuple(rng.standard_normal(s.shape[:3]) for s in G.S)
    ref = nonorthogonal_flux_np(F, gradp, G.C, G.S, G.g, rA, blocked, closed)
    out = tuple(f.copy() for f in F)
    nonorthogonal_flux(*out, gradp, G.C, *G.S, *G.g, rA, blocked, *closed)
    for a, b in zip(out, ref, strict=True):
        assert np.allclose(a, b, rtol=1e-13, atol=1e-14)
    # blocked and closed faces keep their flux
    assert np.array_equal(out[2][blocked], F[2][blocked])
    assert np.array_equal(out[0][closed[0]], F[0][closed[0]])


def test_compact_plus_nonorthogonal_part_is_the_exact_flux_of_a_linear_pressure():
    """For p = G0·x the implicit part J g^dd (p_N − p_P) plus the explicit part equals
    (V/a_P)_f G0·S on every interior face of a randomly distorted grid."""
    n = (6, 5, 7)
    G = _distorted(n)
    G0 = np.array([0.7, -1.3, 0.4])
    p = G.C @ G0
    gradp = np.broadcast_to(G0[:, None, None, None], (3,) + n).copy()
    rA = np.full(tuple(m + 2 for m in n), 0.37)
    blocked, closed = _masks(n)
    F = op.face_work(n)
    nonorthogonal_flux(*F, gradp, G.C, *G.S, *G.g, rA, blocked, *closed)
    for d in range(3):
        lo = [slice(1, m + 1) for m in n]
        hi = list(lo)
        lo[d], hi[d] = slice(0, n[d] + 1), slice(1, n[d] + 2)
        total = F[d] - 0.37 * G.g[d][..., d] * (p[tuple(hi)] - p[tuple(lo)])
        exact = -0.37 * (G.S[d] @ G0)
        inner = tuple(slice(1, n[d]) if m == d else slice(None) for m in range(3))
        assert np.abs(total[inner] - exact[inner]).max() < 1e-14
        assert np.abs(exact[inner]).max() > 1e-3


def test_nonorthogonal_part_vanishes_on_an_orthogonal_stretched_grid():
    x = np.cumsum(np.r_[0.0, 1.2 ** np.arange(6)])
    g = box_grid((6, 4, 5))
    X = g.X.copy()
    X[..., 0] = x[:, None, None] / x[-1]          # stretched in x, still orthogonal
    G = Geometry.from_vertices(X)
    n = G.shape
    gradp = np.random.default_rng(2).standard_normal((3,) + n)
    blocked, closed = _masks(n)
    F = op.face_work(n)
    nonorthogonal_flux(*F, gradp, G.C, *G.S, *G.g, np.ones(tuple(m + 2 for m in n)),
                       blocked, *closed)
    assert max(np.abs(f).max() for f in F) < 1e-14


def _skewed_cavity(K, amp, n=32, steps=900, dt=0.02):
    return cavity_error_vs_ghia(lid_driven_cavity(n, dt=dt, skew=amp,
                                                  nonorthogonal_correctors=K, steps=steps))


def test_cavity_on_a_skewed_grid_is_closer_to_ghia_with_the_correction():
    """Interior lines sheared by up to 53° from orthogonal (boundary fixed).  Measured, max
    |u − Ghia| over Ghia's points inside the cell centres: 16² cells 0.0147 without, 0.0083 with
    one non-orthogonal corrector; 32² 0.0032 without, 0.0026 with (Cartesian 32²: 0.0030).
    Error against Ghia is the discretisation error of either scheme, so the test asks for the
    improvement, not a bound from the Cartesian grid."""
    e16 = [_skewed_cavity(k, 0.08, n=16, steps=450, dt=0.04) for k in (0, 1)]
    e32 = [_skewed_cavity(k, 0.08) for k in (0, 1)]
    assert e16[1] < 0.7 * e16[0], e16
    assert e32[1] < e32[0] and e32[1] < 0.003, e32
