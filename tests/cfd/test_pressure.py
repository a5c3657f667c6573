"""Pressure solver: analytic Poisson solution on a stretched grid, order and scaling."""

import numpy as np

from cfd.grid import fit_vinokur, tensor_grid
from cfd.metrics import Geometry
from cfd.pressure import PressureSolver

ALL_D = dict(xmin=1, xmax=1, ymin=1, ymax=1, zmin=1, zmax=1)


def exact(x, y, z):
    return np.cos(x) * np.exp(y) * np.sin(z)     # ∇²p = −p


def _solve(n):
    s = fit_vinokur(n + 1, 1.0, 0.3 / n, None)   # wall-clustered like the flow grids
    G = Geometry.from_vertices(tensor_grid(s, np.linspace(0, 1, n + 1), s))
    ps = PressureSolver(G.shape, ALL_D, method="amg")
    ci, cj, ck = (np.ascontiguousarray(G.g[d][..., d]) for d in range(3))
    ps.assemble(ci, cj, ck)
    C = G.C[1:-1, 1:-1, 1:-1]
    V = G.interior_V
    # −Σ c (p_N − p_P) = −V ∇²p = V p, plus the boundary values (ghost p_G = 2 p_b − p_P)
    b = V * exact(C[..., 0], C[..., 1], C[..., 2])
    for d, c in enumerate((ci, cj, ck)):
        cf = G.Cf[d]
        pb = exact(cf[..., 0], cf[..., 1], cf[..., 2])
        lo = [slice(None)] * 3
        hi = [slice(None)] * 3
        lo[d], hi[d] = 0, -1
        blo = [slice(None)] * 3
        bhi = [slice(None)] * 3
        blo[d], bhi[d] = 0, -1
        b[tuple(blo)] += 2 * c[tuple(lo)] * pb[tuple(lo)]
        b[tuple(bhi)] += 2 * c[tuple(hi)] * pb[tuple(hi)]
    x = np.zeros(ps.n)
    ps.solve(b.ravel(), x, rtol=1e-10)
    err = np.abs(x.reshape(G.shape) - exact(C[..., 0], C[..., 1], C[..., 2])).max()
    return err, ps.last_iterations, ps.last_residual


def test_pressure_solver_matches_analytic_solution_and_scales():
    e1, it1, r1 = _solve(16)
    e2, it2, r2 = _solve(32)
    assert r1 < 1e-10 and r2 < 1e-10
    # second order, approached from below on this wall-stretched grid (1.70 at 8->16, 1.78 at
    # 16->32: the half-cell Dirichlet closure is first order locally, second order globally)
    assert np.log2(e1 / e2) > 1.7, (e1, e2)
    # multigrid preconditioning: 8x the cells costs less than 2x the iterations
    assert it2 < 2 * it1, (it1, it2)


def test_pure_neumann_problem_is_pinned_and_solvable():
    n = 8
    G = Geometry.from_vertices(tensor_grid(*(np.linspace(0, 1, n + 1),) * 3))
    ps = PressureSolver(G.shape, dict.fromkeys(ALL_D, 0), method="amg")
    ps.assemble(*(np.ascontiguousarray(G.g[d][..., d]) for d in range(3)))
    rng = np.random.default_rng(0)
    b = rng.standard_normal(ps.n)
    b -= b.mean()                                    # compatible right-hand side
    x = np.zeros(ps.n)
    ps.solve(b, x, rtol=1e-10)
    assert ps.last_residual < 1e-10


# -- numba kernels against their plain numpy/scipy references (random inputs) ------------------

import scipy.sparse as sp  # noqa: E402
import scipy.sparse.linalg as spla  # noqa: E402

from cfd import pressure as P  # noqa: E402


def _random_7point(shape, seed=1):
    """A random symmetric diagonally dominant 7-point matrix via the solver's own assembly."""
    rng = np.random.default_rng(seed)
    ni, nj, nk = shape
    ci = rng.uniform(0.1, 2.0, (ni + 1, nj, nk))
    cj = rng.uniform(0.1, 2.0, (ni, nj + 1, nk))
    ck = rng.uniform(0.1, 2.0, (ni, nj, nk + 1))
    ck[1, 1, 2] = 0.0                          # a blocked face
    ps = PressureSolver(shape, dict(xmin=0, xmax=1, ymin=0, ymax=0, zmin=1, zmax=0), method="amg")
    ps.assemble(ci, cj, ck)
    return ps


def test_assembly_writes_the_same_matrix_in_stencil_form():
    ps = _random_7point((5, 4, 6))
    st = P.stencil_from_csr(ps.A, ps.shape)
    assert np.array_equal(st[:4], ps.st)
    assert np.allclose(st[4] * st[0], 1.0)


def test_stencil_kernels_equal_their_references():
    shape = (5, 4, 6)
    ps = _random_7point(shape)
    A = ps.A.tocsr()
    n = A.shape[0]
    st = P.stencil_from_csr(A, shape)
    rng = np.random.default_rng(2)
    x, b = rng.standard_normal(n), rng.standard_normal(n)
    agg = rng.integers(0, 7, n)
    y = np.empty(n)
    t = P._st_matvec_dot(st, *shape, x, y)
    assert np.allclose(y, A @ x, rtol=0, atol=1e-13) and np.isclose(t, x @ (A @ x))
    # forward GS from zero and its residual restricted to the aggregates
    xg, rc = np.full(n, np.nan), np.full(7, np.nan)
    xg[:] = 7.0                                 # ignored: the sweep starts from zero
    P._st_gs_forward_zero_restrict(st, *shape, agg, b, xg, rc)
    xr = spla.spsolve_triangular(sp.tril(A, 0, format="csr"), b, lower=True)
    assert np.allclose(xg, xr, rtol=0, atol=1e-12)
    assert np.allclose(rc, np.bincount(agg, b - A @ xr, minlength=7), rtol=0, atol=1e-12)
    # backward GS in place
    xb = x.copy()
    P._st_gs_backward(st, *shape, b, xb)
    ref = spla.spsolve_triangular(sp.triu(A, 0, format="csr"), b - sp.tril(A, -1) @ x, lower=False)
    assert np.allclose(xb, ref, rtol=0, atol=1e-12)


def test_csr_and_vector_kernels_equal_their_references():
    rng = np.random.default_rng(3)
    n = 60
    R = sp.random(n, n, density=0.1, random_state=4, format="csr")
    S = -(R + R.T)
    S.data = -np.abs(S.data)
    A = (S + sp.diags(1.0 - np.asarray(S.sum(axis=1)).ravel())).tocsr()   # SPD M-matrix
    A.sort_indices()
    dinv = 1.0 / A.diagonal()
    x, b = rng.standard_normal(n), rng.standard_normal(n)
    agg = rng.integers(0, 9, n)
    xg, rc = np.full(n, 5.0), np.empty(9)
    Lo = sp.tril(A, -1, format="csr")
    Lo.sort_indices()
    P._csr_gs_forward_zero_restrict(Lo.indptr.astype(np.uint32), Lo.indices.astype(np.uint32),
                                    Lo.data, dinv, agg, b, xg, rc)
    xr = spla.spsolve_triangular(sp.tril(A, 0, format="csr"), b, lower=True)
    assert np.allclose(xg, xr, rtol=0, atol=1e-12)
    assert np.allclose(rc, np.bincount(agg, b - A @ xr, minlength=9), rtol=0, atol=1e-12)
    xb = x.copy()
    Off = (A - sp.diags(A.diagonal())).tocsr()
    Off.eliminate_zeros()
    Off.sort_indices()
    P._csr_gs_backward(Off.indptr.astype(np.uint32), Off.indices.astype(np.uint32), Off.data,
                       dinv, b, xb)
    ref = spla.spsolve_triangular(sp.triu(A, 0, format="csr"), b - sp.tril(A, -1) @ x, lower=False)
    assert np.allclose(xb, ref, rtol=0, atol=1e-12)
    # prolongation, dense coarse product, CG vector updates
    xc = rng.standard_normal(9)
    xp = x.copy()
    P._prolong_add(agg, xc, xp)
    assert np.allclose(xp, x + xc[agg], rtol=0, atol=1e-15)
    D = rng.standard_normal((9, 9))
    out = np.empty(9)
    P._dense_matvec(D, xc, out)
    assert np.allclose(out, D @ xc)
    S = D @ D.T + 9 * np.eye(9)
    assert np.allclose(P._spd_inverse(S), np.linalg.inv(S), rtol=0, atol=1e-13)
    d, q = rng.standard_normal(n), rng.standard_normal(n)
    xx, rr = x.copy(), b.copy()
    rr2 = P._cg_update(xx, rr, d, q, 0.3)
    assert np.allclose(xx, x + 0.3 * d) and np.allclose(rr, b - 0.3 * q)
    assert np.isclose(rr2, rr @ rr)
    dd = d.copy()
    P._cg_direction(dd, q, 0.7)
    assert np.allclose(dd, q + 0.7 * d)
    assert np.isclose(P._dot(x, b), x @ b)


def test_vcycle_equals_its_scipy_reference_and_is_symmetric():
    shape = (12, 10, 14)
    ps = _random_7point(shape, seed=5)
    M = P.AMGPreconditioner(ps.A, shape=shape, coarse_size=50)
    assert len(M.levels) >= 2 and M._lv[0][0] == "st" and M._lv[1][0] == "csr"
    rng = np.random.default_rng(6)
    u, v = rng.standard_normal(ps.n), rng.standard_normal(ps.n)
    Mu = M.apply(u, np.empty(ps.n))
    assert np.allclose(Mu, M.reference(u), rtol=0, atol=1e-12 * np.abs(Mu).max())
    Mv = M(v)
    # a CG preconditioner must be symmetric positive definite
    assert np.isclose(v @ Mu, u @ Mv, rtol=1e-12)
    assert u @ Mu > 0 and v @ Mv > 0
    # and CG with it converges to the direct solution
    x = np.zeros(ps.n)
    ps.solve(u, x, rtol=1e-10)
    assert ps.last_residual < 1e-10
    assert np.allclose(x, spla.spsolve(ps.A.tocsc(), u), rtol=0, atol=1e-8 * np.abs(x).max())


def test_reused_hierarchy_still_converges_and_asks_for_a_rebuild_when_it_degrades():
    shape = (12, 10, 14)
    ps = _random_7point(shape, seed=7)
    assert ps.needs_rebuild() is False and ps.rebuilds == 1      # assemble built it
    rng = np.random.default_rng(8)
    b = rng.standard_normal(ps.n)
    x = np.zeros(ps.n)
    ps.solve(b, x, rtol=1e-8)
    it0 = ps.last_iterations
    assert not ps.needs_rebuild()
    # a strongly changed matrix (as after a large grid motion): the old hierarchy is still a
    # valid SPD preconditioner, CG converges, but it needs more iterations: rebuild requested
    rngc = np.random.default_rng(9)
    ci = rngc.uniform(0.1, 2.0, (13, 10, 14)) * np.exp(rngc.uniform(-4, 4, (13, 10, 14)))
    cj = rngc.uniform(0.1, 2.0, (12, 11, 14))
    ck = rngc.uniform(0.1, 2.0, (12, 10, 15)) * 1e3
    ps.assemble(ci, cj, ck)
    x[:] = 0.0
    ps.solve(b, x, rtol=1e-8)
    assert ps.last_residual < 1e-8 and ps.last_iterations > 1.25 * it0
    assert ps.needs_rebuild()
    ps.rebuild()
    assert not ps.needs_rebuild() and ps.rebuilds == 2
    x[:] = 0.0
    ps.solve(b, x, rtol=1e-8)
    assert ps.last_residual < 1e-8
